"""Scene priors for the baselines: where was the goal image taken? (BEINGS, Sec. V-A)

Each prior turns the goal image into a score over candidate poses, and so
into a best guess `estimate()` -> (x, y, z, yaw) and a probability map over
the belief's x-y cells `cell_probabilities(belief)` for the exploring
strategies.

- `VPRPrior`: a database of posed images rendered from the scene at poses
  spread over free space like a hand-held capture (the paper used 534), each
  described with the same VLAD; the goal's best match is the estimate.
- `SemanticPrior`: MOPA-style, from the scene's ground-truth labels (standing in
  for the paper's hand-annotated map): the goal image's visible labels (its
  ground-truth semantic render) are looked for from every free belief cell and
  heading (ground-truth semantic renders there): the score is the share of the
  goal's label histogram seen. It does not walk the 0.2 m top-down label grid
  (GroundTruth.semantic_map), which sees no heights or occlusion.
- `SplatPrior`: the 3DGS itself: D of views rendered at every cell and
  heading (the navigator's similarity prior); the best one is the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from beings_warp.navigation.belief import GridBelief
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


class VPRPrior(ScoredPoses):
    """Visual place recognition over a database of rendered, posed images (VLAD, the same descriptor as BEINGS)."""

    name = "VPR"

    def __init__(self, renderer, extractor, occupancy, search_lo, search_hi, goal_descriptor, size: int = 534, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.poses = _free_poses(occupancy, search_lo, search_hi, size, rng)
        desc = describe_poses_cached(renderer, extractor, self.poses)
        dev = renderer.device
        d = dissimilarity(goal_descriptor, wp.array(desc, dtype=float, device=dev)).numpy().astype(np.float64)
        self.scores = -d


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


class SemanticPrior(ScoredPoses):
    """MOPA-style semantic prior from ground-truth labels: where would the goal image's labels be in view?

    Score of a pose = sum over labels l of min(h_goal(l), h_pose(l)), where h are the label
    histograms (shares of pixels) of the ground-truth semantic renders at low resolution;
    floor, ceiling and walls without pictures are ignored (every view has them).
    """

    name = "Semantic"

    def __init__(self, truth, occupancy, search_lo, search_hi, goal_pose, belief: GridBelief, yaws: int = 8, size: tuple[int, int] = (32, 24)):
        names = truth.names
        generic = {i for i, n in enumerate(names) if n in ("floor", "ceiling") or n.startswith("wall")}
        self.num_labels = len(names)

        def hist(pose) -> np.ndarray:
            lab = truth.semantic_render(pose, *size).reshape(-1)
            lab = lab[(lab >= 0) & ~np.isin(lab, list(generic))]
            h = np.bincount(lab, minlength=self.num_labels).astype(np.float64)
            return h / (size[0] * size[1])

        goal_h = hist(np.asarray(goal_pose, float))
        if goal_h.sum() == 0:
            goal_h = np.ones(self.num_labels) / self.num_labels
        self.goal_labels = [names[i] for i in np.flatnonzero(goal_h)]
        self.poses = cell_heading_poses(belief, search_lo, search_hi, yaws)
        pos = self.poses[:, :3]
        free = ~np.repeat(occupancy.occupied(pos[::yaws]), yaws)
        self.scores = np.full(len(self.poses), -np.inf)
        for i in np.flatnonzero(free):
            self.scores[i] = np.minimum(goal_h, hist(self.poses[i])).sum()
