"""Occupancy of the scene for the planner, built from the splats (not from ground truth).

A voxel is occupied when the robot (a ball of radius r) centred there would
touch an obstacle splat: within r + k sigma_max of its mean (k = `sigmas`, 2),
by the Warp kernel kernels/mpc.py `splat_occupancy`. Anything outside the grid
counts as occupied.

Which splats are obstacles (`obstacle_splats`, thresholds in `OccupancyConfig`,
a manifest's `[occupancy]` table): opacity >= `min_opacity` (0.5); sigma_max <=
`max_sigma` (a trained capture's oversized splats, sky, background, blur, are
no obstacles); and not isolated (`isolated_splats`: a floater has fewer than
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
"""

from __future__ import annotations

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


def splat_reach(sigma_max: np.ndarray, radius: float, sigmas: float) -> np.ndarray:
    """How far an obstacle splat marks voxel centres: r + k sigma_max."""
    return radius + sigmas * np.asarray(sigma_max, dtype=np.float64)


def isolation_reach(sigma_max: np.ndarray, sigmas: float, distance: float) -> np.ndarray:
    """The ball a splat's neighbours are counted in: k_iso sigma_max + d_iso."""
    return sigmas * np.asarray(sigma_max, dtype=np.float64) + distance


def isolated_splats(means: np.ndarray, sigma_max: np.ndarray, min_neighbours: int, sigmas: float, distance: float) -> np.ndarray:
    """Floaters: splats with fewer than `min_neighbours` other splats (of these) within `isolation_reach` of the
    mean, (G,) bool; the n-th nearest other splat by a k-d tree."""
    g = len(means)
    if min_neighbours <= 0 or g == 0:
        return np.zeros(g, dtype=bool)
    from scipy.spatial import cKDTree

    pts = np.asarray(means, dtype=np.float64)
    dist, _ = cKDTree(pts).query(pts, k=min(min_neighbours + 1, g))  # column 0: the splat itself
    nth = dist[:, -1] if g > min_neighbours else np.full(g, np.inf)
    return nth > isolation_reach(sigma_max, sigmas, distance)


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
        bound = cfg.bound if cfg.bound != "auto" else ("room" if room is not None else "splats")
        keep, counts = obstacle_splats(scene, cfg)
        scales = scene.scales[keep]
        means, sigma = scene.means[keep], scales.max(axis=1)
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
        cams = None if camera_centres is None else camera_rays(camera_centres)
        if cams is not None:  # the grid grows to hold every camera and its margin
            top = origin + np.array(shape) * voxel
            low, high = np.minimum(origin, cams[0].min(axis=0) - cfg.margin), np.maximum(top, cams[0].max(axis=0) + cfg.margin)
            if np.any(low < origin) or np.any(high > top):
                origin, shape = low, tuple(int(n) for n in np.ceil((high - low) / voxel))
        # sigmas scale the scales the kernel reads (its reach is r + 2 sigma_max): x 1 for the default 2 sigma
        scaled = scales * np.float32(cfg.sigmas / 2.0)
        grid = cls._mark(means, scaled, scene.opacities[keep], cfg.min_opacity, radius, origin, voxel, shape, d)
        if cams is not None:
            grid = cls._carve(grid, means, scaled, scene.opacities[keep], cfg, cams, origin, voxel, unknown_lo, unknown_hi, d)
        return cls(grid, origin, float(voxel), float(radius), cfg, unknown_lo, unknown_hi, text, means, sigma, counts, 0 if cams is None else len(cams[0]))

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
    def _carve(cls, grid, means, scales, opacities, cfg, cams, origin, voxel, unknown_lo, unknown_hi, device) -> wp.array:
        """occupied = marked by a splat, or outside the unknown box and on no camera ray before its first core."""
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
        occupied = (grid.numpy() > 0) | (~unknown & ~seen)
        return wp.array(occupied.astype(np.uint8), dtype=wp.uint8, device=device)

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
        a = np.clip(np.ceil((lo - self.origin) / self.voxel - 0.5).astype(int), 0, occ.shape)
        b = np.clip(np.floor((hi - self.origin) / self.voxel - 0.5).astype(int) + 1, 0, occ.shape)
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
