"""Scene priors for the baselines: where was the goal image taken? (BEINGS, Sec. V-A)

Each prior turns the goal image into a score over candidate poses, and so
into a best guess `estimate()` -> (x, y, z, yaw) and a probability map over
the belief's x-y cells `cell_probabilities(belief)` for the exploring
strategies.

- `VPRPrior`: a database of posed images taken along a capture walk through
  free space (`capture_walk`: hand-held height, the walk's heading with some
  jitter, ~0.3 m apart; the paper's 534), drawn per trial, rendered through a
  camera of its own field of view and size and described like the goal image;
  the goal's best match is the estimate.
- `SemanticPrior`: MOPA-style, on the 0.2 m top-down semantic grid map
  (GroundTruth.semantic_map, standing in for the paper's hand-annotated map),
  from the labels a segmenter finds in the goal image and their pixel
  fractions; it is never given the goal pose. A candidate pose scores the
  histogram intersection of those labels with the ones its top-down view cone
  meets on the map.
- `SplatPrior`: the 3DGS itself: D of views rendered at every cell and
  heading (the navigator's similarity prior); the best one is the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from beings_warp.checks import check_int, check_number
from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.motion import wrap_angle
from beings_warp.navigation.similarity import describe_poses_cached, dissimilarity
from beings_warp.scene.occupancy import BlockedError


def _free_poses(occupancy, lo, hi, n: int, rng: np.random.Generator, heights=(0.9, 1.6)) -> np.ndarray:
    """n poses in free space, drawn like a hand-held capture: uniform positions at head height, any heading."""
    out = []
    rounds = 0
    while len(out) < n:
        if not out and rounds == 100:  # 100 draws of 4n positions, none free: there is no free space to draw from
            raise BlockedError(f"search box: no free position at heights {heights[0]:g}..{heights[1]:g} m in {400 * n} draws. "
                               f"{occupancy.rule() if hasattr(occupancy, 'rule') else ''}")
        rounds += 1
        m = 4 * (n - len(out))
        p = np.stack([rng.uniform(lo[0], hi[0], m), rng.uniform(lo[1], hi[1], m), rng.uniform(heights[0], heights[1], m)], 1)
        p = p[~occupancy.occupied(p)]
        out.extend(np.concatenate([p, rng.uniform(-np.pi, np.pi, (len(p), 1))], 1))
    return np.asarray(out[:n])


def _cell_scores_to_probabilities(belief: GridBelief, positions: np.ndarray, scores: np.ndarray, temperature: float) -> np.ndarray:
    """Best score per x-y cell -> P ~ exp((score - max) / temperature), normalised; cells without poses get 0."""
    idx = belief.cell_index(positions[:, : belief.dims] if belief.dims == 2 else positions[:, :3])
    best = np.full(belief.masses.size, -np.inf)
    np.maximum.at(best, idx, scores)
    if not np.isfinite(best).any():  # every cell impossible (occupied): p / p.sum() would be NaN
        raise BlockedError(f"search box: none of the belief's {belief.masses.size} cells holds a free candidate pose; the prior has "
                           "no cell to put mass in (the planner's occupancy marks them all)")
    p = np.where(np.isfinite(best), np.exp((best - best[np.isfinite(best)].max()) / temperature), 0.0)
    return (p / p.sum()).reshape(belief.shape)


@dataclass
class PriorEstimate:
    pose: np.ndarray  # (4,) best guess of the goal pose
    poses: np.ndarray  # (P, 4) the candidates scored
    scores: np.ndarray  # (P,) higher = more likely the goal


def cell_heading_poses(belief: GridBelief, search_lo, search_hi, yaws: int) -> np.ndarray:
    """Every belief cell centre (at mid height for an x-y belief) at `yaws` headings: (M * yaws, 4), cell-major."""
    centres = belief.cell_centres()
    if centres.shape[1] == 2:
        centres = np.concatenate([centres, np.full((len(centres), 1), 0.5 * (search_lo[2] + search_hi[2]))], axis=1)
    heads = np.linspace(-np.pi, np.pi, yaws, endpoint=False)
    return np.concatenate([np.repeat(centres, yaws, 0), np.tile(heads, len(centres))[:, None]], 1)


class ScoredPoses:
    """A prior as scores over candidate poses (-inf: impossible); subclasses fill `poses` and `scores`."""

    poses: np.ndarray
    scores: np.ndarray

    def estimate(self) -> PriorEstimate:
        """The best-scored pose."""
        return PriorEstimate(self.poses[int(np.argmax(self.scores))].copy(), self.poses, self.scores)

    def cell_probabilities(self, belief: GridBelief, temperature: float = 0.05) -> np.ndarray:
        """P over the belief's cells ~ exp((best score in the cell - best) / temperature)."""
        ok = np.isfinite(self.scores)
        return _cell_scores_to_probabilities(belief, self.poses[ok], self.scores[ok], temperature)


def capture_walk(occupancy, search_lo, search_hi, n: int, rng: np.random.Generator, spacing: float = 0.3, heights=(1.2, 1.6),
                 turn_sigma: float = 0.35, yaw_jitter: float = 0.35, tries: int = 24) -> np.ndarray:
    """n poses (x, y, z, yaw) along a random walk through free space, as a hand-held capture is taken.

    p_0: a free position drawn uniformly in the search box (z uniform in `heights`), walking heading h_0 uniform.
    Step k: h' = h_{k-1} + N(0, turn_sigma^2) (after a refused try: h' uniform), z' = clip(z_{k-1} + N(0, 0.05^2),
    heights), p' = p_{k-1} + spacing (cos h', sin h', 0) with z'; the first try whose position lies in the search box
    and whose segment from p_{k-1} is free (5 points on it) is p_k; if none of `tries` is, the walk steps back to
    p_{k-2} (free: it came from there). The camera looks along the walk: yaw_k = h_k + N(0, yaw_jitter^2).
    """
    lo, hi = np.asarray(search_lo, float), np.asarray(search_hi, float)
    z_lo, z_hi = float(heights[0]), float(heights[1])
    p = _free_poses(occupancy, np.r_[lo[:2], z_lo], np.r_[hi[:2], z_hi], 1, rng, heights)[0, :3]
    h = rng.uniform(-np.pi, np.pi)
    pos, heads = [p], [h]
    ts = np.linspace(0.0, 1.0, 5)[1:]
    for _ in range(n - 1):
        hs = np.r_[h + rng.normal(0.0, turn_sigma), rng.uniform(-np.pi, np.pi, tries - 1)]
        zs = np.clip(p[2] + rng.normal(0.0, 0.05, tries), z_lo, z_hi)
        cand = np.stack([p[0] + spacing * np.cos(hs), p[1] + spacing * np.sin(hs), zs], 1)
        inside = (cand[:, :2] >= lo[:2]).all(1) & (cand[:, :2] <= hi[:2]).all(1)
        seg = p[None, None] + ts[None, :, None] * (cand - p)[:, None]
        ok = inside & ~occupancy.occupied(seg.reshape(-1, 3)).reshape(tries, len(ts)).any(1)
        if ok.any():
            k = int(np.argmax(ok))
            p, h = cand[k], float(hs[k])
        else:  # boxed in: back along the way it came
            back = pos[-2] if len(pos) > 1 else p
            h = float(np.arctan2(back[1] - p[1], back[0] - p[0])) if len(pos) > 1 else h + np.pi
            p = back.copy()
        pos.append(p)
        heads.append(h)
    yaws = wrap_angle(np.asarray(heads) + rng.normal(0.0, yaw_jitter, n))
    return np.concatenate([np.asarray(pos), yaws[:, None]], 1)


class VPRPrior(ScoredPoses):
    """Visual place recognition over a capture walk's posed images (the paper: 534 photos): the database's poses
    come from `capture_walk` (seeded per trial), its images from `capture_renderer` (a camera of its own field of
    view and size), described by `describe` like the goal image; score = -D(I_g, I_k), the estimate the best match."""

    name = "VPR"

    def __init__(self, capture_renderer, describe, occupancy, search_lo, search_hi, goal_descriptor, size: int = 534, seed: int = 0,
                 spacing: float = 0.3, heights: tuple[float, float] = (1.2, 1.6), batch: int = 32):
        check_int("VPRPrior", "size", size, 1)
        check_int("VPRPrior", "batch", batch, 1)
        check_number("VPRPrior", "spacing", spacing, 0.0, open_low=True)
        if not heights[0] <= heights[1]:
            raise ValueError(f"VPRPrior.heights must be (low, high) with low <= high, got {heights!r}")
        self.poses = capture_walk(occupancy, search_lo, search_hi, size, np.random.default_rng(seed), spacing, heights)
        desc = []
        for k in range(0, size, batch):
            rgb = capture_renderer.render(self.poses[k:k + batch]).rgb.numpy()
            desc.append(describe(rgb).numpy())
        dev = goal_descriptor.device
        self.scores = -dissimilarity(goal_descriptor, wp.array(np.concatenate(desc), dtype=float, device=dev)).numpy().astype(np.float64)


class SplatPrior(ScoredPoses):
    """The 3DGS as prior: D of views rendered at every belief cell centre and `yaws` headings (mid height)."""

    name = "3DGS"

    def __init__(self, renderer, extractor, occupancy, search_lo, search_hi, goal_descriptor, belief: GridBelief, yaws: int = 8):
        self.poses = cell_heading_poses(belief, search_lo, search_hi, yaws)
        pos = self.poses[:, :3]
        desc = describe_poses_cached(renderer, extractor, self.poses)
        d = dissimilarity(goal_descriptor, wp.array(desc, dtype=float, device=renderer.device)).numpy().astype(np.float64)
        d[np.repeat(occupancy.occupied(pos[::yaws]), yaws)] = np.inf
        self.scores = -d


GENERIC_LABELS = ("floor", "ceiling")  # every view has them; the top-down map has no ceiling and floor is "nothing here"


def goal_label_shares(goal_fractions: dict[str, float], names: tuple[str, ...]) -> np.ndarray:
    """g'(l) = g(l) / sum of g over the labels not in GENERIC_LABELS (0 for those), from a segmenter's pixel
    fractions g of the goal image, as an array over the map's label names."""
    g = np.zeros(len(names))
    for label, share in goal_fractions.items():
        if label not in names:
            raise ValueError(f"SemanticPrior goal_fractions: label {label!r} is not one of the semantic map's ({', '.join(names)})")
        if not (isinstance(share, (int, float, np.floating, np.integer)) and 0.0 <= float(share) <= 1.0):
            raise ValueError(f"SemanticPrior goal_fractions: {label!r} must be a fraction of pixels in [0, 1], got {share!r}")
        g[names.index(label)] = float(share)
    if g.sum() > 1.0 + 1e-6:
        raise ValueError(f"SemanticPrior goal_fractions: the fractions sum to {g.sum():.4f} > 1 (shares of one image's pixels)")
    g[[i for i, n in enumerate(names) if n in GENERIC_LABELS]] = 0.0
    return g / g.sum() if g.sum() > 0 else g


def view_cone_labels(semantic_map, poses: np.ndarray, fov: float, view_range: float, rays: int) -> np.ndarray:
    """(P, rays) label each ray of a pose's top-down view cone meets first: rays at yaw + fov (k + 1/2 - rays/2) / rays,
    marched over the map's cells in steps of cell / 2 up to view_range; the first cell not labelled floor, -1 where
    none is (or the ray leaves the map)."""
    labels = semantic_map.labels
    floor = semantic_map.names.index("floor") if "floor" in semantic_map.names else -1
    cell = semantic_map.cell
    angles = poses[:, 3:4] + fov * ((np.arange(rays) + 0.5) / rays - 0.5)  # (P, R)
    s = np.arange(0.5 * cell, view_range + 1e-9, 0.5 * cell)  # (S,)
    x = poses[:, None, None, 0] + s * np.cos(angles)[..., None]
    y = poses[:, None, None, 1] + s * np.sin(angles)[..., None]
    i = np.floor((x - semantic_map.origin[0]) / cell).astype(np.int64)
    j = np.floor((y - semantic_map.origin[1]) / cell).astype(np.int64)
    on = (i >= 0) & (i < labels.shape[0]) & (j >= 0) & (j < labels.shape[1])
    lab = np.where(on, labels[np.clip(i, 0, labels.shape[0] - 1), np.clip(j, 0, labels.shape[1] - 1)], -1)
    met = on & (lab != floor)
    first = np.argmax(met, axis=-1)
    out = np.take_along_axis(lab, first[..., None], -1)[..., 0]
    return np.where(met.any(-1), out, -1)


def semantic_score(goal_shares: np.ndarray, cone: np.ndarray) -> np.ndarray:
    """score(s) = sum over labels l of min(g'(l), h_s(l)), h_s(l) = share of the pose's cone rays whose first label is l."""
    num = len(goal_shares)
    h = np.stack([np.bincount(row[row >= 0], minlength=num)[:num] for row in cone]).astype(np.float64) / cone.shape[1]
    return np.minimum(goal_shares[None], h).sum(1)


class SemanticPrior(ScoredPoses):
    """MOPA-style prior on the 0.2 m top-down semantic grid map, from what a segmenter sees in the goal image.

    Its inputs are the goal image's label fractions g (label -> share of its pixels) and the map (labels per cell);
    it is never given the goal pose. Candidates: every free belief cell centre at `yaws` headings. From each, the
    top-down view cone (the camera's `fov`, `view_range` metres) is cast as `rays` rays over the map
    (`view_cone_labels`), h_s(l) the share of rays meeting label l first, and

        score(s) = sum_l min(g'(l), h_s(l)),   g'(l) = g(l) / sum_{l' not floor, ceiling} g(l')

    (histogram intersection of the goal's visible labels with the cone's, floor and ceiling left out).
    """

    name = "Semantic"

    def __init__(self, goal_fractions: dict[str, float], semantic_map, occupancy, search_lo, search_hi, belief: GridBelief, yaws: int = 8,
                 fov: float = np.radians(90.0), view_range: float = 3.0, rays: int = 32):
        check_int("SemanticPrior", "yaws", yaws, 1)
        check_int("SemanticPrior", "rays", rays, 1)
        check_number("SemanticPrior", "view_range", view_range, 0.0, open_low=True)
        check_number("SemanticPrior", "fov", fov, 0.0, np.pi, open_low=True)
        names = tuple(semantic_map.names)
        self.goal_shares = goal_label_shares(goal_fractions, names)
        self.goal_labels = [names[i] for i in np.flatnonzero(self.goal_shares)]
        self.poses = cell_heading_poses(belief, search_lo, search_hi, yaws)
        free = ~np.repeat(occupancy.occupied(self.poses[::yaws, :3]), yaws)
        self.scores = np.full(len(self.poses), -np.inf)
        if free.any():
            cone = view_cone_labels(semantic_map, self.poses[free], fov, view_range, rays)
            self.scores[free] = semantic_score(self.goal_shares, cone)
