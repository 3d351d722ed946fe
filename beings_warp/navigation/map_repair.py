"""Map repair from the robot's depth (ours): obstacle splats of the map that the robot has seen through.

A map is not always the world: a trained capture holds floaters (translucent Gaussians in free space) that the
planner's occupancy counts as obstacles, and they can close the only way to the goal. The robot's own depth image
says where the world is empty. Each observation adds to per-voxel counts on the occupancy's voxel grid: with o the
camera centre, d_n the unit ray of every `stride`-th pixel and h_n its hit distance (observed_grid.back_project; a
pixel of depth 0 or beyond `max_range` hits nothing), the points

    o + s d_n,   s = 0, v/2, v, ...  while  s <= min(h_n, max_range) - margin      (v the voxel)

pass their voxel (a ray counts once per voxel), and a hit o + h_n d_n with h_n <= max_range hits its voxel. With P, H
the passes and hits summed over the (2c + 1)^3 voxels around a voxel (c = `core`: rays a few centimetres apart
still meet a splat's neighbourhood), the voxel is seen through once

    P >= min_passes  and  H <= max_hits,

and an obstacle splat whose mean lies in a voxel seen through is dropped from the planner's occupancy
(`Occupancy.without`): the marks of the splats that remain are all that is left. A wall's splats sit where its rays
end: a ray that grazes a wall passes voxels beside it, but the rays that end on it leave hits there, and with
max_hits = 0 one hit anywhere in the neighbourhood keeps every splat of it. The repair only drops obstacles: one the map lacks is found by
the blocked-move rule (navigator.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.baselines.observed_grid import back_project
from beings_warp.checks import check_int, check_number
from beings_warp.render.camera import Camera
from beings_warp.scene.occupancy import Occupancy


@dataclass(frozen=True)
class SeeThroughConfig:
    enabled: bool = False  # ours, off: the robot's depth drops the map's obstacle splats it sees through
    stride: int = 2  # every stride-th pixel row and column of the depth image
    max_range: float = 4.0  # metres along a ray: a farther hit, or none, passes up to this range
    margin: float = 0.3  # metres: a ray passes voxels up to this short of where it ends
    core: int = 1  # c: passes and hits are summed over the (2c + 1)^3 voxels around each voxel
    min_passes: int = 3  # rays passing there before a voxel counts as seen through
    max_hits: int = 0  # ... and at most this many hits there

    def __post_init__(self) -> None:
        check_int("SeeThroughConfig", "stride", self.stride, 1)
        check_int("SeeThroughConfig", "min_passes", self.min_passes, 1)
        check_int("SeeThroughConfig", "core", self.core, 0)
        check_int("SeeThroughConfig", "max_hits", self.max_hits, 0)
        check_number("SeeThroughConfig", "max_range", self.max_range, 0.0, open_low=True)
        check_number("SeeThroughConfig", "margin", self.margin, 0.0)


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


def seen_through(passes: np.ndarray, hits: np.ndarray, min_passes: int, max_hits: int) -> np.ndarray:
    """P >= min_passes and H <= max_hits, per voxel (P, H the summed passes and hits)."""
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


class SeeThroughRepair:
    """The counts of one episode over `occupancy`'s voxel grid, and the obstacle splats dropped so far (module
    docstring). `observe(depth, pose, camera)` -> the repaired Occupancy where this image dropped splats, else None."""

    def __init__(self, occupancy: Occupancy, config: SeeThroughConfig = SeeThroughConfig()) -> None:
        if occupancy.obstacle_means is None or occupancy.obstacle_reach is None:
            raise ValueError("SeeThroughRepair: the occupancy must be built from splats (Occupancy.from_splats)")
        self.config = config
        self.base = occupancy
        self.shape = tuple(occupancy.grid.shape)
        size = int(np.prod(self.shape))
        self.passes = np.zeros(size, np.int64)
        self.hits = np.zeros(size, np.int64)
        ijk = np.floor((np.asarray(occupancy.obstacle_means, np.float64) - occupancy.origin) / occupancy.voxel).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.shape)), axis=1)
        self._splat_voxel = np.full(len(ijk), -1, np.int64)  # -1: outside the grid, never dropped
        self._splat_voxel[inside] = np.ravel_multi_index(tuple(ijk[inside].T), self.shape)
        self.dropped = np.zeros(len(ijk), dtype=bool)

    def observe(self, depth: np.ndarray, pose, camera: Camera) -> Occupancy | None:
        cfg, occ = self.config, self.base
        o, d, dist = back_project(depth, camera, pose, cfg.stride)
        passed, hit = ray_voxels(o, d, dist, occ.origin, occ.voxel, self.shape, cfg.max_range, cfg.margin)
        self.passes += np.bincount(passed, minlength=len(self.passes))
        self.hits += np.bincount(hit, minlength=len(self.hits))
        through = seen_through(box_sums(self.passes.reshape(self.shape), cfg.core).ravel(), box_sums(self.hits.reshape(self.shape), cfg.core).ravel(),
                               cfg.min_passes, cfg.max_hits)
        v = self._splat_voxel
        drop = (v >= 0) & through[np.maximum(v, 0)]
        if not (drop & ~self.dropped).any():
            return None
        self.dropped |= drop
        return occ.without(self.dropped)
