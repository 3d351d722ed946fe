"""Occupancy of the scene for the planner, built from the splats (not from ground truth).

A voxel is occupied when the robot (a ball of radius r) centred there would
touch an obstacle splat: within r + k sigma_max of its mean (k = `sigmas`, 2),
by the Warp kernel kernels/mpc.py `splat_occupancy`. Anything outside the grid
counts as occupied.

Which splats are obstacles (`obstacle_splats`, thresholds in `OccupancyConfig`,
a manifest's `[occupancy]` table): opacity >= `min_opacity` (0.5); sigma_max <=
`max_sigma` (a trained capture's oversized splats, sky, background, blur, are
no obstacles; 0.25 m, and `beings scene import` writes `relative_max_sigma`,
max(0.25 m, 3 x the median sigma_max of the opaque splats), so a capture whose
surfaces are large splats keeps them); and not isolated (`isolated_splats`: a floater has fewer than
`min_neighbours` other candidates within `isolation_sigmas` sigma_max +
`isolation_distance` of its mean).

What bounds the unknown space (free unless a splat marks it): the room box
(`bound = "room"`: outside it is occupied) or the splats' box grown by `margin`
(`bound = "splats"`). With capture cameras (`camera_centres`) the grid also
covers the cameras (and `margin` around them), and a voxel outside the bound is
free where a camera saw through it: on the ray from a camera's centre toward an
obstacle splat, before the first splat core it meets (kernels/occupancy.py
`carve_rays`; a core is a voxel within k sigma_max of an obstacle's mean, or
the one holding it). Carving never frees a voxel a splat marks.

How much room the map leaves (`free_share`, `Occupancy.free_share`): the share
of free voxels among those whose centres lie over a box's x-y extent, in the
layer holding height z. `beings scene import` measures it on one layer of the
grid it is about to write (`OccupancyLayer`: the same voxels, obstacles and
kernel, the obstacles found once) and lowers [occupancy] sigmas through
`FreeSpaceRule.steps` until `min_free` is met (`lower_sigmas`): large splats
mark r + k sigma_max around them, which at k = 2 can fill a shop's aisle.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
import warp as wp

from beings_warp.checks import check_box, check_int, check_number
from beings_warp.device import resolve_device
from beings_warp.kernels import mpc as mk
from beings_warp.kernels import occupancy as occupancy_kernels
from beings_warp.scene.gaussians import GaussianScene

BOUNDS = ("auto", "room", "splats")  # what bounds the unknown space; auto: the room box where one is given


class BlockedError(ValueError):
    """A pose or a search box in the planner's occupied space; the message names the pose, the voxel and the
    occupancy's thresholds (`Occupancy.rule`)."""

    def __init__(self, message: str, point=None, voxel: tuple[int, int, int] | None = None) -> None:
        super().__init__(message)
        self.point = None if point is None else np.asarray(point, dtype=np.float64)
        self.voxel = voxel


@dataclass(frozen=True)
class OccupancyConfig:
    """Which splats are obstacles and what bounds the unknown space (a manifest's `[occupancy]` table).

    The defaults suit trained captures and leave the test field's grid as it was (every one of its splats is
    opaque, at most 0.18 m in sigma at the coarsest test spacing, with 4 neighbours well within its reach);
    `exact()` is the rule without the capture filters, which a built room's manifest uses."""

    min_opacity: float = 0.5  # splats below are no obstacles
    sigmas: float = 2.0  # an obstacle marks every voxel centre within r + sigmas * sigma_max of its mean
    max_sigma: float = 0.25  # metres; splats with a larger sigma_max are no obstacles (math.inf: none dropped)
    min_neighbours: int = 4  # fewer other candidates within the isolation reach: a floater (0: no filter)
    isolation_sigmas: float = 3.0  # isolation reach = isolation_sigmas * sigma_max + isolation_distance
    isolation_distance: float = 0.05
    margin: float = 0.5  # metres the splats' box is grown by (bound "splats"; and around capture cameras)
    bound: str = "auto"  # "room", "splats", or "auto": the room box where one is given, else the splats'
    carve_rays: int = 2048  # rays per capture camera, toward that many obstacle splats

    def __post_init__(self) -> None:
        check_number("OccupancyConfig", "min_opacity", self.min_opacity, 0.0, 1.0)
        check_number("OccupancyConfig", "sigmas", self.sigmas, 0.0)
        if not (isinstance(self.max_sigma, (int, float)) and not isinstance(self.max_sigma, bool) and self.max_sigma > 0):
            raise ValueError(f"OccupancyConfig.max_sigma must be a number > 0 (inf: no limit), got {self.max_sigma!r}")
        check_int("OccupancyConfig", "min_neighbours", self.min_neighbours, 0)
        check_number("OccupancyConfig", "isolation_sigmas", self.isolation_sigmas, 0.0)
        check_number("OccupancyConfig", "isolation_distance", self.isolation_distance, 0.0)
        check_number("OccupancyConfig", "margin", self.margin, 0.0)
        check_int("OccupancyConfig", "carve_rays", self.carve_rays, 1)
        if self.bound not in BOUNDS:
            raise ValueError(f"OccupancyConfig.bound must be one of {list(BOUNDS)}, got {self.bound!r}")

    @classmethod
    def exact(cls, **overrides) -> OccupancyConfig:
        """Every splat of opacity >= 0.5 an obstacle (no size limit, no floater filter), the splats' box + 0.5 m:
        the rule for a built room, whose splats are its surfaces."""
        return replace(cls(max_sigma=math.inf, min_neighbours=0, bound="splats"), **overrides)


@dataclass(frozen=True)
class RelativeSigma:
    """`beings scene import`'s rule for a capture's [occupancy] max_sigma, relative to its own splats (issue 39):

        max_sigma = max(floor, factor * P_percentile{sigma_max_i : opacity_i >= min_opacity}),

    so a capture whose surfaces are large splats keeps them as obstacles, while splats `factor` times larger than its
    typical opaque one (the median by default: robust to up to half the opaque splats being oversized) are dropped.
    The defaults: factor 3 over the median keeps 97 % of the opaque splats of a log-normal capture of spread 0.6
    (`synthetic.big_splat_room`) and drops the room fixture's oversized splats (25..50 times its median)."""

    floor: float = OccupancyConfig.max_sigma  # metres; never below the absolute default
    factor: float = 3.0
    percentile: float = 50.0  # of the opaque splats' sigma_max
    min_opacity: float = OccupancyConfig.min_opacity  # the splats the statistic is taken over

    def __post_init__(self) -> None:
        check_number("RelativeSigma", "floor", self.floor, 0.0, open_low=True)
        check_number("RelativeSigma", "factor", self.factor, 0.0, open_low=True)
        check_number("RelativeSigma", "percentile", self.percentile, 0.0, 100.0)
        check_number("RelativeSigma", "min_opacity", self.min_opacity, 0.0, 1.0)

    def statistic(self) -> str:
        """The percentile's name: "median" or "90th percentile"."""
        return "median" if self.percentile == 50 else f"{self.percentile:g}th percentile"

    def text(self) -> str:
        """The rule in words, for messages."""
        return f"max({self.floor:g} m, {self.factor:g} x the {self.statistic()} sigma_max of the splats of opacity >= {self.min_opacity:g})"


def _sigma_arrays(sigmas, opacities) -> tuple[np.ndarray, np.ndarray]:
    s, o = np.asarray(sigmas, dtype=np.float64), np.asarray(opacities, dtype=np.float64)
    if s.ndim != 1 or s.shape != o.shape:
        raise ValueError(f"relative_max_sigma: sigmas and opacities must be two 1-D arrays of one length, got shapes {s.shape} and {o.shape}")
    if not (np.all(np.isfinite(s)) and np.all(s >= 0) and np.all(np.isfinite(o))):
        raise ValueError("relative_max_sigma: sigmas must be finite numbers >= 0 and opacities finite numbers")
    return s, o


def opaque_sigma_percentile(sigmas, opacities, config: RelativeSigma = RelativeSigma()) -> tuple[float, int]:
    """P_percentile of sigma_max over the splats of opacity >= min_opacity (linear interpolation between order
    statistics, NumPy's default), and how many such splats there are; (nan, 0) where there are none."""
    s, o = _sigma_arrays(sigmas, opacities)
    opaque = s[o >= config.min_opacity]
    return (float(np.percentile(opaque, config.percentile)) if len(opaque) else math.nan), len(opaque)


def relative_max_sigma(sigmas, opacities, config: RelativeSigma = RelativeSigma()) -> float:
    """max(floor, factor * P_percentile of the opaque splats' sigma_max) (`RelativeSigma`); sigmas (G,) the splats'
    largest scales in the world frame, opacities (G,); the floor where no splat is opaque."""
    p, n = opaque_sigma_percentile(sigmas, opacities, config)
    return float(config.floor) if n == 0 else max(float(config.floor), config.factor * p)


def splat_reach(sigma_max: np.ndarray, radius: float, sigmas: float) -> np.ndarray:
    """How far an obstacle splat marks voxel centres: r + k sigma_max."""
    return radius + sigmas * np.asarray(sigma_max, dtype=np.float64)


def isolation_reach(sigma_max: np.ndarray, sigmas: float, distance: float) -> np.ndarray:
    """The ball a splat's neighbours are counted in: k_iso sigma_max + d_iso."""
    return sigmas * np.asarray(sigma_max, dtype=np.float64) + distance


def isolated_splats(
    means: np.ndarray, sigma_max: np.ndarray, min_neighbours: int, sigmas: float, distance: float, tested: np.ndarray | None = None
) -> np.ndarray:
    """Floaters: splats with fewer than `min_neighbours` other splats (of these) within `isolation_reach` of the
    mean, (G,) bool; the n-th nearest other splat by a k-d tree. `tested` (G,) bool: only those are tested (all
    still count as neighbours), the others come back False."""
    g = len(means)
    out = np.zeros(g, dtype=bool)
    which = np.arange(g) if tested is None else np.flatnonzero(tested)
    if min_neighbours <= 0 or g == 0 or len(which) == 0:
        return out
    from scipy.spatial import cKDTree

    pts = np.asarray(means, dtype=np.float64)
    dist, _ = cKDTree(pts).query(pts[which], k=min(min_neighbours + 1, g), workers=-1)  # column 0: the splat itself
    nth = dist[:, -1] if g > min_neighbours else np.full(len(which), np.inf)
    out[which] = nth > isolation_reach(np.asarray(sigma_max)[which], sigmas, distance)
    return out


def obstacle_splats(scene: GaussianScene, config: OccupancyConfig) -> tuple[np.ndarray, dict[str, int]]:
    """The obstacle mask (G,) and how many splats each filter dropped: opacity >= min_opacity, sigma_max <=
    max_sigma, then not `isolated_splats` among those."""
    opacity, sigma = scene.opacities, scene.scales.max(axis=1)
    opaque = opacity >= config.min_opacity
    sized = opaque & (sigma <= config.max_sigma)
    keep = sized.copy()
    idx = np.flatnonzero(sized)
    keep[idx[isolated_splats(scene.means[idx], sigma[idx], config.min_neighbours, config.isolation_sigmas, config.isolation_distance)]] = False
    counts = {
        "splats": scene.num_gaussians,
        "obstacles": int(keep.sum()),
        "transparent": int((~opaque).sum()),
        "oversized": int((opaque & ~sized).sum()),
        "isolated": int((sized & ~keep).sum()),
    }
    return keep, counts


def camera_rays(cameras) -> tuple[np.ndarray, np.ndarray]:
    """Capture cameras as (centres (C, 3), forward axes (C, 3)) from positions (C, 3) (forward 0: every
    direction), poses (C, 4) x y z yaw (forward (cos yaw, sin yaw, 0)) or world-from-camera matrices (C, 4, 4),
    OpenCV axes (forward: the z column)."""
    c = np.asarray(cameras, dtype=np.float64)
    if c.ndim == 3 and c.shape[1:] == (4, 4):
        centres, forwards = c[:, :3, 3], c[:, :3, 2]
    elif c.ndim == 2 and c.shape[1] == 4:
        centres, forwards = c[:, :3], np.stack([np.cos(c[:, 3]), np.sin(c[:, 3]), np.zeros(len(c))], axis=1)
    elif c.ndim == 2 and c.shape[1] == 3:
        centres, forwards = c, np.zeros_like(c)
    else:
        raise ValueError(f"camera_centres: expected positions (C, 3), poses (C, 4) or world-from-camera matrices (C, 4, 4), got shape {c.shape}")
    if len(c) == 0 or not np.isfinite(c).all():
        raise ValueError(f"camera_centres: expected at least one camera of finite numbers, got {len(c)} cameras")
    return centres, forwards


def _point_text(p) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in np.ravel(p)) + ")"


def _box_text(lo, hi) -> str:
    return ", ".join(f"{a} {lo_:.2f}..{hi_:.2f}" for a, lo_, hi_ in zip("xyz", lo, hi))


@dataclass(frozen=True, eq=False)
class GridFrame:
    """Where `Occupancy.from_splats` lays its voxels: corner `origin` of voxel (0, 0, 0), `shape` voxels of side
    `voxel`, and the unknown space's box [unknown_lo, unknown_hi] (free unless a splat marks it), `text` naming it."""

    origin: np.ndarray
    shape: tuple[int, int, int]
    voxel: float
    unknown_lo: np.ndarray
    unknown_hi: np.ndarray
    text: str


def grid_frame(scene: GaussianScene, voxel: float, config: OccupancyConfig, room=None, camera_centres: np.ndarray | None = None) -> GridFrame:
    """The grid of `Occupancy.from_splats`: the room box (bound "room", or "auto" where room = (lo, hi) is given) or
    the splats' box + margin, grown to hold every capture camera (camera_centres (C, 3)) and its margin."""
    cfg = config
    bound = cfg.bound if cfg.bound != "auto" else ("room" if room is not None else "splats")
    if bound == "room":
        if room is None:
            raise ValueError("Occupancy.from_splats: bound 'room' needs the room box (room=(lo, hi))")
        lo, hi = check_box("occupancy", room[0], room[1], names=("room min", "room max"))
        origin, unknown_lo, unknown_hi = lo.copy(), lo, hi
        shape = tuple(int(n) for n in np.ceil((hi - origin) / voxel))
        text = f"the room box ({_box_text(lo, hi)})"
    else:
        lo, hi = scene.bounds()
        origin = np.asarray(lo, dtype=np.float64) - cfg.margin
        shape = tuple(int(n) for n in np.ceil((np.asarray(hi) + cfg.margin - origin) / voxel))
        unknown_lo, unknown_hi = origin.copy(), origin + np.array(shape) * voxel
        text = f"the splats' box + {cfg.margin:g} m ({_box_text(unknown_lo, unknown_hi)})"
    if camera_centres is not None:  # the grid grows to hold every camera and its margin
        top = origin + np.array(shape) * voxel
        low, high = np.minimum(origin, camera_centres.min(axis=0) - cfg.margin), np.maximum(top, camera_centres.max(axis=0) + cfg.margin)
        if np.any(low < origin) or np.any(high > top):
            origin, shape = low, tuple(int(n) for n in np.ceil((high - low) / voxel))
    return GridFrame(origin, shape, float(voxel), unknown_lo, unknown_hi, text)


def reach_scales(scales: np.ndarray, sigmas: float) -> np.ndarray:
    """The scales `splat_occupancy` reads, whose reach is r + 2 max(scale): scales x sigmas / 2, so that it marks
    r + sigmas sigma_max (x 1 for the default 2 sigma)."""
    return scales * np.float32(sigmas / 2.0)


def centre_range(origin: np.ndarray, voxel: float, shape, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Index ranges [a, b) (3,) of the voxels whose centres origin + (i + 1/2) voxel lie in the box [lo, hi] (clipped
    to the grid of `shape`): a = ceil((lo - origin) / voxel - 1/2), b = floor((hi - origin) / voxel - 1/2) + 1."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    a = np.clip(np.ceil((lo - origin) / voxel - 0.5).astype(int), 0, shape)
    b = np.clip(np.floor((hi - origin) / voxel - 0.5).astype(int) + 1, 0, shape)
    return a, b


def layer_range(origin: np.ndarray, voxel: float, shape, lo, hi, z: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The voxels of the layer at height z over the box's columns, as index ranges [a, b) (3,): in x and y those
    whose centres lie in [lo, hi] (`centre_range`; where none does, the one holding the box's middle), in z the
    voxel holding z, k = floor((z - origin_z) / voxel); None where that voxel lies outside the grid (occupied)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    a, b = centre_range(origin, voxel, shape, lo, hi)
    mid = np.floor(((lo + hi) / 2 - origin) / voxel).astype(int)
    for axis in (0, 1):
        if b[axis] <= a[axis]:
            if not 0 <= mid[axis] < shape[axis]:
                return None
            a[axis], b[axis] = mid[axis], mid[axis] + 1
    k = int(np.floor((float(z) - origin[2]) / voxel))
    if not 0 <= k < shape[2]:
        return None
    a[2], b[2] = k, k + 1
    return a, b


def free_in_box(points, occupied, lo, hi) -> np.ndarray:
    """(N,) bool: each point (N, >= 3) lies inside the box [lo, hi] and `occupied(points)` says it is free (only the
    points inside are looked up)."""
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))[:, :3]
    out = np.all((p >= np.asarray(lo, dtype=np.float64)) & (p <= np.asarray(hi, dtype=np.float64)), axis=1)
    if out.any():
        out[out] = ~np.asarray(occupied(p[out]), dtype=bool)
    return out


def free_share(occupied: np.ndarray) -> float:
    """The share of free voxels of a block (any shape, nonzero = occupied): |{free}| / |block|; 0 for an empty
    block (nothing free to stand in)."""
    block = np.asarray(occupied)
    return float(np.mean(block == 0)) if block.size else 0.0


@dataclass(frozen=True, eq=False)
class OccupancyLayer:
    """One layer of the grid `Occupancy.from_splats` builds (the same voxels, obstacles and kernel), over a box's
    columns at height z: what `beings scene import` measures its free space on for several [occupancy] sigmas
    without building the whole grid each time (the obstacles are found once; `free_share(sigmas)` marks only the
    layer's voxels). Camera carving is left out: a voxel outside the unknown space's bound counts as occupied (the
    whole grid frees those a capture camera saw through); inside it, the two agree."""

    means: np.ndarray  # (O, 3) the obstacle splats
    scales: np.ndarray  # (O, 3)
    opacities: np.ndarray  # (O,)
    config: OccupancyConfig
    radius: float
    origin: np.ndarray  # corner of the layer's first voxel
    shape: tuple[int, int, int]  # (nx, ny, 1), or (0, 0, 0) where z lies outside the grid
    voxel: float
    z: float
    device: str
    reach_sigmas: float  # the largest sigmas `grid` marks under (the obstacles out of its reach are left out)
    outside: np.ndarray  # (nx, ny, 1) bool: outside the unknown space's bound (occupied)

    @classmethod
    def from_splats(
        cls, scene: GaussianScene, radius: float, lo, hi, z: float, voxel: float = 0.1, device: str | None = "cpu",
        config: OccupancyConfig | None = None, room=None, camera_centres=None, reach_sigmas: float | None = None,
    ) -> OccupancyLayer:  # fmt: skip
        """The layer at height z over the box [lo, hi]'s columns (`layer_range`) of Occupancy.from_splats(scene,
        radius, voxel, device, config, room, camera_centres) for any [occupancy] sigmas up to `reach_sigmas` (default
        config.sigmas): the obstacles of `obstacle_splats`, of which only those within r + reach_sigmas sigma_max
        (+ a voxel) of the layer can mark it and are kept (and tested for isolation, among all candidates)."""
        cfg = config or OccupancyConfig()
        k_max = cfg.sigmas if reach_sigmas is None else reach_sigmas
        check_number("OccupancyLayer", "reach_sigmas", k_max, 0.0)
        cams = None if camera_centres is None else camera_rays(camera_centres)[0]
        frame = grid_frame(scene, voxel, cfg, room, cams)
        cells = layer_range(frame.origin, voxel, frame.shape, lo, hi, z)
        origin, shape = (frame.origin, (0, 0, 0)) if cells is None else (frame.origin + cells[0] * voxel, tuple(int(n) for n in cells[1] - cells[0]))
        opacity, sigma = scene.opacities, scene.scales.max(axis=1)
        sized = np.flatnonzero((opacity >= cfg.min_opacity) & (sigma <= cfg.max_sigma))  # obstacle_splats' candidates
        means = scene.means[sized].astype(np.float64)
        pad = (splat_reach(sigma[sized], radius, k_max) + voxel)[:, None]
        near = np.all((means >= origin - pad) & (means <= origin + np.array(shape) * voxel + pad), axis=1) & bool(all(shape))
        isolated = isolated_splats(means, sigma[sized], cfg.min_neighbours, cfg.isolation_sigmas, cfg.isolation_distance, tested=near)
        keep = sized[near & ~isolated]
        outside = np.zeros(shape, dtype=bool)
        if cells is not None:  # the unknown box's voxels as `Occupancy._carve` counts them
            ua = np.floor((frame.unknown_lo - frame.origin) / voxel + 1e-9).astype(int)
            ub = np.ceil((frame.unknown_hi - frame.origin) / voxel - 1e-9).astype(int)
            inside = [(cells[0][a] + np.arange(shape[a]) >= ua[a]) & (cells[0][a] + np.arange(shape[a]) < ub[a]) for a in range(3)]
            outside = ~(inside[0][:, None, None] & inside[1][None, :, None] & inside[2][None, None, :])
        d = str(resolve_device(device))
        return cls(scene.means[keep], scene.scales[keep], scene.opacities[keep], cfg, float(radius), origin, shape, float(voxel), float(z), d,
                   float(k_max), outside)  # fmt: skip

    def grid(self, sigmas: float) -> np.ndarray:
        """The layer's voxels (nx, ny, 1) uint8 under [occupancy] sigmas = `sigmas` (1: occupied), at most
        reach_sigmas."""
        check_number("OccupancyLayer", "sigmas", sigmas, 0.0, self.reach_sigmas)
        if not all(self.shape):
            return np.ones((0, 0, 0), dtype=np.uint8)
        scaled = reach_scales(self.scales, sigmas)
        d = resolve_device(self.device)
        marked = Occupancy._mark(self.means, scaled, self.opacities, self.config.min_opacity, self.radius, self.origin, self.voxel, self.shape, d).numpy()
        return marked | self.outside.astype(np.uint8)

    def free_share(self, sigmas: float) -> float:
        """`free_share` of the layer under [occupancy] sigmas = `sigmas` (0 where z lies outside the grid)."""
        return free_share(self.grid(sigmas))


@dataclass(frozen=True)
class FreeSpaceRule:
    """`beings scene import`'s check that the planner's map leaves the robot room (issue 39): large splats mark
    r + sigmas sigma_max around them, and where they fill the search box a run stops at once (BlockedError). The
    share of free voxels in the search box's layer at camera height (`OccupancyLayer.free_share`) must reach
    `min_free`; where it does not at steps[0] (the default [occupancy] sigmas), sigmas is lowered through `steps`
    until it does (`lower_sigmas`). On issue 39's shop aisle (tests/fixtures_capture.py `big_splat_capture`, seeds
    0..11: opaque splats of median sigma 0.44 m, shelves over a third of the search box) the shares at 2, 1.5, 1,
    0.75, 0.5 are 0, 0, 3..7, 9..18 and 30..39 %: 0.5 is written, the aisle free, the shelves and walls occupied;
    captures of small splats (the room and object fixtures, 82 % and more) keep 2."""

    min_free: float = 0.2
    steps: tuple[float, ...] = (2.0, 1.5, 1.0, 0.75, 0.5)
    voxel: float = 0.1  # the planner's voxel (NavigatorConfig.occupancy_voxel)

    def __post_init__(self) -> None:
        check_number("FreeSpaceRule", "min_free", self.min_free, 0.0, 1.0)
        check_number("FreeSpaceRule", "voxel", self.voxel, 0.0, open_low=True)
        steps = tuple(self.steps)
        if not steps or not all(isinstance(k, (int, float)) and not isinstance(k, bool) and math.isfinite(k) and k >= 0 for k in steps):
            raise ValueError(f"FreeSpaceRule.steps must be one or more finite numbers >= 0 (sigmas to try), got {self.steps!r}")
        if any(b >= a for a, b in itertools.pairwise(steps)):
            raise ValueError(f"FreeSpaceRule.steps must decrease (each sigmas tried is smaller than the last), got {self.steps!r}")


def lower_sigmas(share, rule: FreeSpaceRule = FreeSpaceRule()) -> tuple[float, tuple[tuple[float, float], ...], bool]:
    """The [occupancy] sigmas to write: the first of rule.steps whose free share share(sigmas) >= min_free; where
    none is, the first of the largest share (the last step, a share not rising with sigmas) if it is > 0, else
    steps[0] (no step frees a voxel: lowering sigmas does not help). Returns (sigmas, the (sigmas, share) pairs
    tried, in order, whether min_free was met)."""
    tried: list[tuple[float, float]] = []
    for k in rule.steps:
        tried.append((float(k), float(share(k))))
        if tried[-1][1] >= rule.min_free:
            return tried[-1][0], tuple(tried), True
    best = max(tried, key=lambda t: t[1])
    return (best[0] if best[1] > 0 else tried[0][0]), tuple(tried), False


@dataclass
class Occupancy:
    grid: wp.array  # (nx, ny, nz) uint8
    origin: np.ndarray  # (3,) corner of voxel (0, 0, 0)
    voxel: float
    radius: float
    config: OccupancyConfig | None = None  # how it was built (None: a grid given as is)
    unknown_lo: np.ndarray | None = None  # the unknown space's box (free unless a splat marks it)
    unknown_hi: np.ndarray | None = None
    bound_text: str = ""  # what that box is, for messages
    obstacle_means: np.ndarray | None = field(default=None, repr=False)  # (O, 3) the obstacle splats
    obstacle_sigma: np.ndarray | None = field(default=None, repr=False)  # (O,) their sigma_max
    counts: dict = field(default_factory=dict)  # obstacle_splats' counts
    cameras: int = 0  # capture cameras that carved free space
    obstacle_reach: np.ndarray | None = field(default=None, repr=False)  # (O, 3) their scales times `sigmas` (`reach_scales`)
    obstacle_opacity: np.ndarray | None = field(default=None, repr=False)  # (O,) their opacities
    obstacle_scales: np.ndarray | None = field(default=None, repr=False)  # (O, 3) their scales (sigma per axis)
    obstacle_quats: np.ndarray | None = field(default=None, repr=False)  # (O, 4) their rotations, w x y z
    bound_grid: np.ndarray | None = field(default=None, repr=False)  # the voxels the bound alone occupies (`_bound`)
    dropped: int = 0  # obstacle splats left out since it was built (`without`)

    @classmethod
    def from_splats(
        cls,
        scene: GaussianScene,
        radius: float,
        voxel: float = 0.1,
        device: str | None = None,
        config: OccupancyConfig | None = None,
        room=None,
        camera_centres=None,
    ) -> Occupancy:
        """The planner's grid of `scene`: obstacles and their reach by `config` (default `OccupancyConfig()`);
        room = (lo, hi), the room box (bound "room", or "auto" where given); camera_centres: the capture's
        cameras (`camera_rays`' layouts), which carve free space outside the unknown space's bound, the room box
        or the splats' box (the hook for a capture reader: a manifest's [ply] cameras, `FieldScene.capture_cameras`)."""
        cfg = config or OccupancyConfig()
        d = resolve_device(device)
        keep, counts = obstacle_splats(scene, cfg)
        scales = scene.scales[keep]
        means, sigma = scene.means[keep], scales.max(axis=1)
        cams = None if camera_centres is None else camera_rays(camera_centres)
        frame = grid_frame(scene, voxel, cfg, room, None if cams is None else cams[0])
        origin, shape, unknown_lo, unknown_hi, text = frame.origin, frame.shape, frame.unknown_lo, frame.unknown_hi, frame.text
        scaled = reach_scales(scales, cfg.sigmas)
        grid = cls._mark(means, scaled, scene.opacities[keep], cfg.min_opacity, radius, origin, voxel, shape, d)
        bound = None
        if cams is not None:
            grid, bound = cls._carve(grid, means, scaled, scene.opacities[keep], cfg, cams, origin, voxel, unknown_lo, unknown_hi, d)
        return cls(grid, origin, float(voxel), float(radius), cfg, unknown_lo, unknown_hi, text, means, sigma, counts, 0 if cams is None else len(cams[0]),
                   scaled, scene.opacities[keep].copy(), scales.copy(), scene.quats[keep].astype(np.float64), bound)

    def without(self, drop: np.ndarray) -> Occupancy:
        """This grid less the marks of the obstacle splats where `drop` (O,) is True (a new Occupancy; this one is
        unchanged): occupied' = marks(kept splats) | bound, the bound the voxels outside the unknown space that no
        capture camera carved (`_bound`)."""
        drop = np.asarray(drop, dtype=bool)
        if self.obstacle_reach is None or drop.shape != (len(self.obstacle_means),):
            raise ValueError(f"Occupancy.without: needs a grid built from splats and a mask of its {0 if self.obstacle_means is None else len(self.obstacle_means)} obstacle splats, got shape {drop.shape}")
        cfg, shape, d = self.config, tuple(self.grid.shape), self.grid.device
        bound = self._bound()
        keep = ~drop
        kept = self._mark(self.obstacle_means[keep], self.obstacle_reach[keep], self.obstacle_opacity[keep], cfg.min_opacity, self.radius, self.origin, self.voxel,
                          shape, d).numpy() > 0
        counts = {**self.counts, "obstacles": int(keep.sum())}
        return replace(self, grid=wp.array((kept | bound).astype(np.uint8), dtype=wp.uint8, device=d), obstacle_means=self.obstacle_means[keep],
                       obstacle_sigma=self.obstacle_sigma[keep], obstacle_reach=self.obstacle_reach[keep], obstacle_opacity=self.obstacle_opacity[keep],
                       obstacle_scales=self.obstacle_scales[keep], obstacle_quats=self.obstacle_quats[keep], bound_grid=bound, counts=counts,
                       dropped=self.dropped + int(drop.sum()))

    def _bound(self) -> np.ndarray:
        """The voxels the bound occupies: `bound_grid`, else (a grid of marks alone) occupied & ~marks(all splats),
        computed once."""
        if self.bound_grid is None:
            every = self._mark(self.obstacle_means, self.obstacle_reach, self.obstacle_opacity, self.config.min_opacity, self.radius, self.origin, self.voxel,
                               tuple(self.grid.shape), self.grid.device).numpy() > 0
            self.bound_grid = (self.host_grid() > 0) & ~every
        return self.bound_grid

    @staticmethod
    def _mark(means, scales, opacities, min_opacity, radius, origin, voxel, shape, device) -> wp.array:
        """Every voxel centre within radius + 2 * scale_max of a splat's mean (`splat_occupancy`)."""
        grid = wp.zeros(shape, dtype=wp.uint8, device=device)
        if len(means):
            wp.launch(
                mk.splat_occupancy,
                dim=len(means),
                inputs=[
                    wp.array(means, dtype=wp.vec3, device=device),
                    wp.array(scales, dtype=wp.vec3, device=device),
                    wp.array(opacities, dtype=float, device=device),
                    float(min_opacity),
                    float(radius),
                    wp.vec3(*origin),
                    float(voxel),
                    *shape,
                ],
                outputs=[grid],
                device=device,
            )
        return grid

    @classmethod
    def _carve(cls, grid, means, scales, opacities, cfg, cams, origin, voxel, unknown_lo, unknown_hi, device) -> tuple[wp.array, np.ndarray]:
        """(occupied, bound): occupied = marked by a splat, or in the bound: outside the unknown box and on no camera
        ray before its first core."""
        shape = grid.shape
        carved = wp.zeros(shape, dtype=wp.uint8, device=device)
        if len(means):
            # cores: within k sigma_max of a mean, or the voxel holding it (a radius of half the voxel's diagonal)
            cores = cls._mark(means, scales, opacities, cfg.min_opacity, 0.5 * math.sqrt(3.0) * voxel, origin, voxel, shape, device)
            rng = np.random.default_rng(0)
            pick = rng.choice(len(means), size=min(cfg.carve_rays, len(means)), replace=False)
            centres, forwards = cams
            wp.launch(
                occupancy_kernels.carve_rays,
                dim=(len(centres), len(pick)),
                inputs=[
                    wp.array(centres, dtype=wp.vec3, device=device),
                    wp.array(forwards, dtype=wp.vec3, device=device),
                    wp.array(means[np.sort(pick)], dtype=wp.vec3, device=device),
                    cores,
                    wp.vec3(*origin),
                    float(voxel),
                ],
                outputs=[carved],
                device=device,
            )
        seen = carved.numpy() > 0
        at = np.floor((cams[0] - origin) / voxel).astype(int)  # each camera's own voxel (the host's lookup rule): it stood there
        at = at[np.all((at >= 0) & (at < np.array(shape)), axis=1)]
        seen[tuple(at.T)] = True
        unknown = np.zeros(shape, dtype=bool)
        a = np.clip(np.floor((unknown_lo - origin) / voxel + 1e-9).astype(int), 0, shape)
        b = np.clip(np.ceil((unknown_hi - origin) / voxel - 1e-9).astype(int), 0, shape)
        unknown[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = True
        bound = ~unknown & ~seen
        occupied = (grid.numpy() > 0) | bound
        return wp.array(occupied.astype(np.uint8), dtype=wp.uint8, device=device), bound

    def host_grid(self) -> np.ndarray:
        """The grid on the host, copied from the device once (the grid does not change after it is built)."""
        if getattr(self, "_host", None) is None:
            self._host = self.grid.numpy()
        return self._host

    def occupied(self, points) -> np.ndarray:
        """Host-side lookup for points (N, 3)."""
        occ = self.host_grid()
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        ijk = np.floor((p - self.origin) / self.voxel).astype(int)
        inside = np.all((ijk >= 0) & (ijk < np.array(occ.shape)), axis=1)
        out = np.ones(len(p), dtype=bool)
        out[inside] = occ[tuple(ijk[inside].T)] > 0
        return out

    def free_share(self, lo, hi, z: float) -> float:
        """`free_share` of the grid's layer at height z over the box [lo, hi]'s columns (`layer_range`): the share of
        those voxels a robot centred there would find free; 0 where z lies outside the grid."""
        occ = self.host_grid()
        cells = layer_range(self.origin, self.voxel, occ.shape, lo, hi, z)
        if cells is None:
            return 0.0
        a, b = cells
        return free_share(occ[a[0] : b[0], a[1] : b[1], a[2] : b[2]])

    # ------------------------------------------------------------ messages
    def rule(self) -> str:
        """The thresholds the grid was built with, in one sentence (for errors)."""
        if self.config is None:
            return f"occupancy: a grid given as is (voxel {self.voxel:g} m, robot radius {self.radius:g} m)"
        c, n = self.config, self.counts
        size = "any sigma_max" if math.isinf(c.max_sigma) else f"sigma_max <= {c.max_sigma:g} m"
        iso = f", with >= {c.min_neighbours} neighbours within {c.isolation_sigmas:g} sigma_max + {c.isolation_distance:g} m" if c.min_neighbours else ""
        carve = f"; {self.cameras} capture cameras carve free space outside it" if self.cameras else ""
        return (
            f"occupancy: obstacles are the splats of opacity >= {c.min_opacity:g}, {size}{iso} ({n.get('obstacles', 0)} of "
            f"{n.get('splats', 0)}: {n.get('transparent', 0)} below the opacity, {n.get('oversized', 0)} oversized, "
            f"{n.get('isolated', 0)} isolated), each marking the voxels within r + {c.sigmas:g} sigma_max of its mean "
            f"(r = {self.radius:g} m, voxel {self.voxel:g} m); the unknown space is {self.bound_text}{carve}. A scene "
            "manifest's [occupancy] table sets min_opacity, max_sigma, sigmas, min_neighbours, margin and bound"
        )

    def voxel_index(self, point) -> tuple[int, int, int]:
        """(i, j, k) of the voxel holding a point (possibly outside the grid)."""
        ijk = np.floor((np.asarray(point, dtype=np.float64)[:3] - self.origin) / self.voxel).astype(int)
        return int(ijk[0]), int(ijk[1]), int(ijk[2])

    def explain(self, point) -> str:
        """Why the voxel holding `point` is occupied (or that it is free)."""
        ijk = self.voxel_index(point)
        occ = self.host_grid()
        centre = self.origin + (np.array(ijk) + 0.5) * self.voxel
        where = f"voxel {ijk} (centre {_point_text(centre)})"
        if any(i < 0 or i >= n for i, n in zip(ijk, occ.shape)):
            grid = f"the occupancy grid ({_box_text(self.origin, self.origin + np.array(occ.shape) * self.voxel)})"
            if not self.bound_text:
                return f"{where} lies outside {grid}"
            return f"{where} lies outside {self.bound_text}" + (f" and the capture cameras' surroundings ({grid})" if self.cameras else "")
        if not occ[ijk]:
            return f"{where} is free"
        if self.obstacle_means is not None and len(self.obstacle_means) and self.config is not None:
            dist = np.linalg.norm(self.obstacle_means.astype(np.float64) - centre, axis=1)
            near = dist <= splat_reach(self.obstacle_sigma, self.radius, self.config.sigmas) + 1e-6
            if near.any():
                i = int(np.flatnonzero(near)[np.argmin(dist[near])])
                return (
                    f"{where} is within r + {self.config.sigmas:g} sigma_max of {int(near.sum())} obstacle splat(s) (the "
                    f"nearest: mean {_point_text(self.obstacle_means[i])}, sigma_max {self.obstacle_sigma[i]:.3f} m, "
                    f"{dist[i]:.2f} m away)"
                )
        if self.unknown_lo is not None and (np.any(centre < self.unknown_lo) or np.any(centre > self.unknown_hi)):
            seen = " and on no capture camera's ray" if self.cameras else ""
            return f"{where} lies outside {self.bound_text}{seen}"
        return f"{where} is occupied"

    def check_free(self, pose, what: str = "pose") -> None:
        """Raise BlockedError where the position of `pose` (x, y, z[, yaw]) lies in an occupied voxel."""
        p = np.asarray(pose, dtype=np.float64).ravel()
        if not self.occupied(p[None, :3])[0]:
            return
        raise BlockedError(f"{what} {_point_text(p)} is in the planner's occupied space: {self.explain(p)}. {self.rule()}", point=p, voxel=self.voxel_index(p))

    def check_free_space(self, lo, hi, what: str = "search box") -> None:
        """Raise BlockedError where no voxel centre inside the box [lo, hi] is free."""
        occ = self.host_grid()
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        a, b = centre_range(self.origin, self.voxel, occ.shape, lo, hi)
        block = occ[a[0] : b[0], a[1] : b[1], a[2] : b[2]]
        if block.size == 0:  # a box between voxel centres: its centre's voxel
            block = self.occupied([(lo + hi) / 2])
        if not block.all():
            return
        raise BlockedError(
            f"{what} ({_box_text(lo, hi)}) has no free voxel: all {block.size} voxel centres in it are occupied "
            f"(the centre's {self.explain((lo + hi) / 2)}). {self.rule()}",
            point=(lo + hi) / 2,
        )
