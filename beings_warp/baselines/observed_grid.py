"""An occupancy grid built only from what the robot has seen: its own depth images (BEINGS, Sec. V-A baselines).

The grid covers the search box's x-y extent grown by `margin` (so the walls just outside it are seen) in square
cells of `cell` metres. Each cell is unknown, free or occupied. An update takes one depth image (camera depth z
per pixel, OpenCV axes, pose convention of render/camera.py) and every `stride`-th pixel of it:

    back-projection:  X_c = z ((u - c_x) / f_x, (v - c_y) / f_y, 1),   X_w = R(pose) X_c + t(pose),
    (u, v) = (j + 1/2, i + 1/2) the pixel centre, R, t the world-from-camera rotation and camera position.

A pixel with 0 < z and its point within `max_range` of the camera is a hit. Along each ray the points
o + s d (d the unit ray, s in steps of cell / 2) whose height lies in the robot's band
[z_o + band_lo, z_o + band_hi] (z_o the camera height) count one pass for their cell, for s up to

    s_free = |X_w - o| - cell   (a hit),      s_free = max_range   (no hit within range),

and a hit whose point lies in the band counts one hit for its cell (a ray counts once per cell). The cells within
the robot radius of the camera count a pass (the robot stands there). A cell's state:

    unknown  if hits + passes = 0,
    occupied if hits > 0 and passes <= clear_ratio * hits,
    free     otherwise.

Frontiers: free cells inside the search box with an unknown 4-neighbour. Paths (grid_paths.GridGraph, 8-connected,
no corner cutting): free cells at factor 1, unknown cells at `unknown_price` (1: optimistic), and no node within
the robot radius of an occupied cell (`inflate`: the disk of ceil(radius / cell) cells).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beings_warp.checks import check_box, check_int, check_number
from beings_warp.navigation.free_space import GridCells, inflate
from beings_warp.navigation.grid_paths import GridGraph
from beings_warp.render.camera import Camera, world_from_camera

UNKNOWN, FREE, OCCUPIED = 0, 1, 2


@dataclass(frozen=True)
class ObservedGridConfig:
    cell: float = 0.1  # metres
    margin: float = 0.4  # the grid extends this far beyond the search box (walls just outside it)
    max_range: float = 4.0  # metres along a ray; farther hits and no hit free up to this range
    stride: int = 8  # every stride-th pixel row and column of the depth image
    band: tuple[float, float] = (-0.35, 0.35)  # heights (relative to the camera) whose points mark cells
    robot_radius: float = 0.25  # occupied cells are inflated by this for paths; the robot's footprint counts free
    unknown_price: float = 1.5  # path factor of an unknown cell (1: optimistic)
    clear_ratio: float = 2.0  # an occupied cell turns free once its passes exceed clear_ratio x its hits

    def __post_init__(self) -> None:
        for name in ("cell", "max_range"):
            check_number("ObservedGridConfig", name, getattr(self, name), 0.0, open_low=True)
        for name in ("margin", "robot_radius"):
            check_number("ObservedGridConfig", name, getattr(self, name), 0.0)
        check_number("ObservedGridConfig", "unknown_price", self.unknown_price, 1.0)
        check_number("ObservedGridConfig", "clear_ratio", self.clear_ratio, 0.0)
        check_int("ObservedGridConfig", "stride", self.stride, 1)
        lo, hi = self.band
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"ObservedGridConfig.band must be two finite heights lo < hi (metres from the camera), got {self.band!r}")


def back_project(depth: np.ndarray, camera: Camera, pose, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera centre o (3,), unit world rays d (N, 3) and camera depths z (N,) of every stride-th pixel:
    X_c = z ((u - c_x) / f_x, (v - c_y) / f_y, 1) at the pixel centre (u, v) = (j + 1/2, i + 1/2), X_w = R X_c + t;
    the world point of pixel n is o + z_n |r_n| d_n, r_n the ray X_c / z."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth image: shape {depth.shape} is not the camera's (height, width) = ({camera.height}, {camera.width})")
    i, j = np.meshgrid(np.arange(0, camera.height, stride), np.arange(0, camera.width, stride), indexing="ij")
    rays = np.stack([(j.ravel() + 0.5 - camera.cx) / camera.fx, (i.ravel() + 0.5 - camera.cy) / camera.fy, np.ones(i.size)], 1)
    wfc = world_from_camera(pose)[0]
    d = rays @ wfc[:3, :3].T
    norm = np.linalg.norm(d, axis=1)
    return wfc[:3, 3].copy(), d / norm[:, None], depth[i.ravel(), j.ravel()] * norm


def frontier_mask(state: np.ndarray, inside: np.ndarray | None = None) -> np.ndarray:
    """Free cells with an unknown 4-neighbour (and inside `inside` where given)."""
    unknown = state == UNKNOWN
    near = np.zeros_like(unknown)
    near[1:] |= unknown[:-1]
    near[:-1] |= unknown[1:]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    out = (state == FREE) & near
    return out if inside is None else out & inside


def cell_states(hits: np.ndarray, passes: np.ndarray, clear_ratio: float) -> np.ndarray:
    """unknown where hits + passes = 0, occupied where hits > 0 and passes <= clear_ratio hits, else free."""
    state = np.full(hits.shape, FREE, dtype=np.int8)
    state[(hits + passes) == 0] = UNKNOWN
    state[(hits > 0) & (passes <= clear_ratio * hits)] = OCCUPIED
    return state


class ObservedGrid(GridCells):
    """The x-y occupancy the robot has observed (module docstring), with shortest paths over it. Its path interface
    (`free`, `centres`, `index`, `distances`, `path`, `line_free`) is FreeSpaceGrid's, so WaypointFollower drives on it;
    `free` there means "a path may use it" (free or unknown, clear of the inflated obstacles)."""

    def __init__(self, search_lo, search_hi, config: ObservedGridConfig = ObservedGridConfig()) -> None:
        lo, hi = check_box("ObservedGrid search box", np.ravel(search_lo)[:2], np.ravel(search_hi)[:2], size=2)
        self.config = config
        self.cell = float(config.cell)
        self.lo = lo - config.margin
        self.shape = tuple(int(n) for n in np.maximum(1, np.ceil((hi + config.margin - self.lo) / self.cell)))
        xs = self.lo[0] + (np.arange(self.shape[0]) + 0.5) * self.cell
        ys = self.lo[1] + (np.arange(self.shape[1]) + 0.5) * self.cell
        self.centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
        self.inside = (self.centres >= lo).all(-1) & (self.centres <= hi).all(-1)  # cells of the search box itself
        self.hits = np.zeros(self.shape, np.int64)
        self.passes = np.zeros(self.shape, np.int64)
        self.updates = 0
        self._refresh()

    # ------------------------------------------------------------------ updates
    def update(self, depth: np.ndarray, pose, camera: Camera) -> None:
        """Count one depth image's passes and hits (module docstring) and refresh the states and paths."""
        cfg = self.config
        o, d, dist = back_project(depth, camera, pose, cfg.stride)
        hit = np.isfinite(dist) & (dist > 0) & (dist <= cfg.max_range)
        s_free = np.where(hit, dist - self.cell, cfg.max_range)
        step = 0.5 * self.cell
        s = np.arange(0.0, cfg.max_range + step, step)
        pts = o + s[None, :, None] * d[:, None, :]  # (N, S, 3)
        z_lo, z_hi = o[2] + cfg.band[0], o[2] + cfg.band[1]
        along = (s[None, :] <= s_free[:, None]) & (pts[..., 2] >= z_lo) & (pts[..., 2] <= z_hi)
        ray = np.broadcast_to(np.arange(len(d))[:, None], along.shape)[along]
        flat, ok = self._flat_index(pts[along][:, :2])
        cells = np.unique(ray[ok].astype(np.int64) * self.hits.size + flat[ok]) % self.hits.size  # one pass per ray and cell
        self.passes += np.bincount(cells, minlength=self.hits.size).reshape(self.shape)
        end = o + dist[hit, None] * d[hit]
        end = end[(end[:, 2] >= z_lo) & (end[:, 2] <= z_hi)]
        flat, ok = self._flat_index(end[:, :2])
        self.hits += np.bincount(flat[ok], minlength=self.hits.size).reshape(self.shape)
        foot = np.linalg.norm(self.centres - o[:2], axis=-1) <= max(cfg.robot_radius, 0.5 * self.cell)
        self.passes[foot] += 1
        self.updates += 1
        self._refresh()

    def _flat_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index of x-y points and whether each lies on the grid."""
        ij = np.floor((xy - self.lo) / self.cell).astype(np.int64)
        ok = (ij >= 0).all(1) & (ij < np.array(self.shape)).all(1)
        ij = np.clip(ij, 0, np.array(self.shape) - 1)
        return ij[:, 0] * self.shape[1] + ij[:, 1], ok

    def _refresh(self) -> None:
        cfg = self.config
        self.state = cell_states(self.hits, self.passes, cfg.clear_ratio)
        self.blocked = inflate(self.state == OCCUPIED, math.ceil(cfg.robot_radius / self.cell - 1e-9))
        self.free = ~self.blocked
        factors = np.where(self.blocked, np.inf, np.where(self.state == UNKNOWN, cfg.unknown_price, 1.0))
        step_lengths = np.array([[self.cell * np.hypot(a, b) for b in (-1, 0, 1)] for a in (-1, 0, 1)])
        self.graph = GridGraph.build(factors, step_lengths, corner_cutting=False)
        self._distances: dict[tuple[int, int], np.ndarray] = {}

    # -------------------------------------------------------------- queries
    def frontiers(self) -> np.ndarray:
        """(nx, ny) mask of the frontier cells: free, inside the search box, next to an unknown cell."""
        return frontier_mask(self.state, self.inside)

    def distances(self, source) -> np.ndarray:
        """Path cost (m, unknown cells at their price) from `source` (x, y) to every cell; inf where unreachable."""
        start = self.nearest_free(self.index(source))
        if start not in self._distances:
            self._distances[start] = self.graph.distances(int(np.ravel_multi_index(start, self.shape))).reshape(self.shape)
        return self._distances[start]

    def path(self, start, goal) -> np.ndarray:
        """Cell centres (P, 2) along a least-cost path from start to goal, the goal point itself last (just the goal
        where it cannot be reached). Each move follows a graph edge: argmin over edges (u, v) of w(u, v) + d(v)."""
        dist = self.distances(goal)
        u = int(np.ravel_multi_index(self.nearest_free(self.index(start)), self.shape))
        flat = dist.ravel()
        if not np.isfinite(flat[u]):
            return np.asarray([np.asarray(goal[:2], float)])
        e = self.graph.edges
        pts = []
        while flat[u] > 0:
            lo, hi = e.indptr[u], e.indptr[u + 1]
            if lo == hi:
                break
            nb, w = e.indices[lo:hi], e.data[lo:hi]
            k = int(np.argmin(w + flat[nb]))
            if not flat[nb[k]] < flat[u]:
                break
            u = int(nb[k])
            pts.append(self.centres.reshape(-1, 2)[u])
        pts.append(np.asarray(goal[:2], float))
        return np.asarray(pts)
