"""Map repair from the robot's depth (ours): obstacle splats of the map that the robot has seen through.

A map is not always the world: a trained capture holds floaters (translucent Gaussians in free space) that the
planner's occupancy counts as obstacles, and they can close the only way to the goal. The robot's own depth image
says where the world is empty. With o the camera centre, d_n the unit ray of every `stride`-th pixel and h_n its hit
distance (observed_grid.back_project; depth 0, or a hit beyond `max_range`: none, h_n = max_range), and for an
obstacle splat k of mean mu_k, rotation R_k and scales S_k = diag(s_k), A_k = S_k^-1 R_k^T:

    a = A_k (o - mu_k),  b = A_k d_n,   t* = -(a . b) / (b . b),   m^2 = |a|^2 - (a . b)^2 / (b . b),

the least Mahalanobis distance of the ray's line to the splat (at distance t* along it). Ray n passes splat k where

    m <= 1  and  near <= t* <= min(h_n, max_range) - margin,

the ray crossed the splat's 1-sigma ellipsoid well before anything stopped it; a hit x = o + h_n d_n (h_n <=
max_range) lies on splat k where |A_k (x - mu_k)| <= hit_sigmas. Over the episode each obstacle splat counts the rays
that passed it and the hits on it, and it is seen through while

    passes >= min_passes  and  hits <= max_hits;

those splats leave the planner's occupancy (`Occupancy.without`), and one that later gets hit comes back. In the
world a surface's splats stop the rays that cross them (the depth ends there), so only a splat the world lacks is
crossed with depth to spare. Candidates per image: the splats whose mean's voxel lies within ceil((sigma_max + v/2) / v)
voxels of a voxel some ray passed (`ray_voxels`, `box_sums`; a ray that crosses the 1-sigma ellipsoid passes within
sigma_max of the mean, and one of its points every v/2 before its end within v/2 more), tested exactly in chunks. The repair only drops obstacles: one the map lacks
is found by the blocked-move rule (navigator.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.baselines.observed_grid import back_project
from beings_warp.checks import check_int, check_number
from beings_warp.render.camera import Camera
from beings_warp.scene.gaussians import quat_to_rotmat
from beings_warp.scene.occupancy import Occupancy


@dataclass(frozen=True)
class SeeThroughConfig:
    enabled: bool = False  # ours, off: the robot's depth drops the map's obstacle splats it sees through
    stride: int = 8  # every stride-th pixel row and column of the depth image (a 320 x 240 camera: 1,200 rays)
    max_range: float = 4.0  # metres along a ray: a farther hit, or none, passes up to this range
    margin: float = 0.5  # metres: a ray passes splats up to this short of where it ends
    near: float = 0.2  # metres: nor closer than this to the camera (the views' near plane)
    hit_sigmas: float = 1.5  # a hit within this Mahalanobis distance of a splat's mean lies on it (3: a floater beside a wall kept)
    min_passes: int = 3  # rays that passed a splat before it counts as seen through
    max_hits: int = 0  # ... and at most this many hits on it

    def __post_init__(self) -> None:
        check_int("SeeThroughConfig", "stride", self.stride, 1)
        check_int("SeeThroughConfig", "min_passes", self.min_passes, 1)
        check_int("SeeThroughConfig", "max_hits", self.max_hits, 0)
        check_number("SeeThroughConfig", "max_range", self.max_range, 0.0, open_low=True)
        for name in ("margin", "near"):
            check_number("SeeThroughConfig", name, getattr(self, name), 0.0)
        check_number("SeeThroughConfig", "hit_sigmas", self.hit_sigmas, 0.0, open_low=True)


def ray_voxels(origin: np.ndarray, rays: np.ndarray, hits: np.ndarray, grid_origin: np.ndarray, voxel: float, shape, max_range: float,
               margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(passed, hit): flat voxel indices of the grid (`grid_origin`, `voxel`, `shape`) that the rays from `origin`
    (unit `rays` (N, 3), hit distances `hits` (N,), 0 or inf: none) pass, once per ray and voxel (points every v/2 up
    to min(h, max_range) - margin), and that their hits within max_range fall in (one index per hit)."""
    shape = np.asarray(shape)
    hit = np.isfinite(hits) & (hits > 0) & (hits <= max_range)
    end = np.where(hit, hits, max_range) - margin
    step = 0.5 * voxel
    s = np.arange(0.0, max_range + step, step)
    along = s[None, :] <= end[:, None]
    pts = origin[None, None, :] + s[None, :, None] * rays[:, None, :]  # (N, S, 3)
    ray = np.broadcast_to(np.arange(len(rays))[:, None], along.shape)[along]
    ijk = np.floor((pts[along] - grid_origin) / voxel).astype(np.int64)
    ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
    flat = np.ravel_multi_index(tuple(ijk[ok].T), tuple(shape))
    passed = np.unique(ray[ok] * int(np.prod(shape)) + flat) % int(np.prod(shape))  # once per ray and voxel
    ends = origin + hits[hit, None] * rays[hit]
    ijk = np.floor((ends - grid_origin) / voxel).astype(np.int64)
    ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
    return passed, np.ravel_multi_index(tuple(ijk[ok].T), tuple(shape))


def whitening(scales: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """A_k = S_k^-1 R_k^T (K, 3, 3) of splats with scales (K, 3) and unit quaternions w x y z (K, 4)."""
    return np.transpose(quat_to_rotmat(np.asarray(quats, dtype=np.float64)), (0, 2, 1)) / np.asarray(scales, dtype=np.float64)[:, :, None]


def ray_passes(origin: np.ndarray, rays: np.ndarray, ends: np.ndarray, means: np.ndarray, whiten: np.ndarray, near: float) -> np.ndarray:
    """(K,) how many of the rays from `origin` (unit (N, 3), each passing up to `ends` (N,) metres) cross each splat's
    1-sigma ellipsoid (mean (K, 3), A_k (K, 3, 3)) at near <= t* <= end: m^2 <= 1 (module docstring)."""
    a = np.einsum("kij,kj->ki", whiten, origin[None, :] - means)  # (K, 3)
    b = np.einsum("kij,nj->kni", whiten, rays)  # (K, N, 3)
    ab = np.einsum("kni,ki->kn", b, a)
    bb = np.einsum("kni,kni->kn", b, b)
    t = -ab / bb
    m2 = np.einsum("ki,ki->k", a, a)[:, None] - ab * ab / bb
    return ((m2 <= 1.0) & (t >= near) & (t <= ends[None, :])).sum(axis=1)


def hits_on(points: np.ndarray, means: np.ndarray, whiten: np.ndarray, sigmas: float) -> np.ndarray:
    """(K,) how many of the hit points (P, 3) lie within `sigmas` Mahalanobis distance of each splat."""
    y = np.einsum("kij,kpj->kpi", whiten, points[None, :, :] - means[:, None, :])
    return (np.einsum("kpi,kpi->kp", y, y) <= sigmas * sigmas).sum(axis=1)


def seen_through(passes: np.ndarray, hits: np.ndarray, min_passes: int, max_hits: int) -> np.ndarray:
    """passes >= min_passes and hits <= max_hits, per splat."""
    return (passes >= min_passes) & (hits <= max_hits)


def box_sums(counts: np.ndarray, c: int) -> np.ndarray:
    """Each voxel's sum of `counts` (nx, ny, nz) over the (2c + 1)^3 voxels around it (clipped at the grid's faces)."""
    out = np.asarray(counts, dtype=np.int64)
    for axis in range(out.ndim):
        pad = [(0, 0)] * out.ndim
        pad[axis] = (c + 1, c)
        cum = np.cumsum(np.pad(out, pad), axis=axis)
        n = out.shape[axis]
        out = np.take(cum, np.arange(2 * c + 1, 2 * c + 1 + n), axis=axis) - np.take(cum, np.arange(0, n), axis=axis)
    return out


CHUNK = 1024  # splats tested at once against every ray (K x N x 3 doubles in memory)
PAIRS = 786_432  # splat-hit pairs tested at once


class SeeThroughRepair:
    """The per-splat counts of one episode over `occupancy`'s obstacle splats, and those dropped now (module
    docstring). `observe(depth, pose, camera)` -> the repaired Occupancy where the dropped set changed, else None."""

    def __init__(self, occupancy: Occupancy, config: SeeThroughConfig = SeeThroughConfig()) -> None:
        if occupancy.obstacle_means is None or occupancy.obstacle_scales is None or occupancy.obstacle_quats is None:
            raise ValueError("SeeThroughRepair: the occupancy must be built from splats (Occupancy.from_splats)")
        self.config = config
        self.base = occupancy
        self.shape = tuple(occupancy.grid.shape)
        self.means = np.asarray(occupancy.obstacle_means, np.float64)
        self.whiten = whitening(occupancy.obstacle_scales, occupancy.obstacle_quats)
        ijk = np.floor((self.means - occupancy.origin) / occupancy.voxel).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.shape)), axis=1)
        self._splat_voxel = np.full(len(ijk), -1, np.int64)  # -1: outside the grid, never a candidate
        self._splat_voxel[inside] = np.ravel_multi_index(tuple(ijk[inside].T), self.shape)
        sigma = np.asarray(occupancy.obstacle_scales, np.float64).max(axis=1)
        self._reach = np.ceil((sigma + 0.5 * occupancy.voxel) / occupancy.voxel - 1e-9).astype(np.int64)  # voxels a side
        self.passes = np.zeros(len(ijk), np.int64)
        self.hits = np.zeros(len(ijk), np.int64)
        self.dropped = np.zeros(len(ijk), dtype=bool)

    def observe(self, depth: np.ndarray, pose, camera: Camera) -> Occupancy | None:
        cfg, occ = self.config, self.base
        o, d, dist = back_project(depth, camera, pose, cfg.stride)
        hit = np.isfinite(dist) & (dist > 0) & (dist <= cfg.max_range)
        ends = np.where(hit, dist, cfg.max_range) - cfg.margin
        passed, _ = ray_voxels(o, d, dist, occ.origin, occ.voxel, self.shape, cfg.max_range, cfg.margin)
        seen = np.zeros(int(np.prod(self.shape)), np.int64)
        seen[passed] = 1
        v = self._splat_voxel
        candidates = []
        for r in np.unique(self._reach[v >= 0]):
            near = box_sums(seen.reshape(self.shape), int(r)).ravel() > 0
            candidates.append(np.flatnonzero((v >= 0) & (self._reach == r) & near[np.maximum(v, 0)]))
        candidates = np.concatenate(candidates) if candidates else np.zeros(0, np.int64)
        for i in range(0, len(candidates), CHUNK):
            c = candidates[i:i + CHUNK]
            self.passes[c] += ray_passes(o, d, ends, self.means[c], self.whiten[c], cfg.near)
        points = o + dist[hit, None] * d[hit]
        watched = np.flatnonzero(self.passes > 0)  # only a splat some ray passed can be dropped
        step = max(1, PAIRS // max(1, len(points)))
        for i in range(0, len(watched) if len(points) else 0, step):
            c = watched[i:i + step]
            self.hits[c] += hits_on(points, self.means[c], self.whiten[c], cfg.hit_sigmas)
        drop = seen_through(self.passes, self.hits, cfg.min_passes, cfg.max_hits)
        if np.array_equal(drop, self.dropped):
            return None
        self.dropped = drop
        return occ.without(drop)
