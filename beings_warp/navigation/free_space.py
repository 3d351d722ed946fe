"""Paths through free space: an 8-connected grid of the free columns at the robot's height band and its shortest
paths (grid_paths.GridGraph), and a follower that drives along them with one control axis per step, as the blimp
needs: turn toward the next path point (at most the yaw bound), else move forward (at most the forward bound).

The grid's cells are the occupancy's voxels (0.1 m by default), so a doorway the occupancy leaves open (its free
width is the door's less the robot's reach on both sides, 0.4 m for a 1 m door) stays open. A free cell within
`clearance` of a blocked one costs `clearance_factor` times its length: paths keep clear of walls where there is
room and still take a narrow way where there is no other."""

from __future__ import annotations

import numpy as np

from beings_warp.navigation.grid_paths import GridGraph
from beings_warp.navigation.motion import wrap_angle


class GridCells:
    """Queries shared by x-y grids of cells that a path may use or not: `lo` (x, y) its corner, `cell` its side (m),
    `shape` (nx, ny) and `free` (nx, ny) bool set by the subclass."""

    lo: np.ndarray
    cell: float
    shape: tuple[int, int]
    free: np.ndarray

    def index(self, p) -> tuple[int, int]:
        """The (i, j) cell holding the x-y point p, clamped to the grid."""
        ij = np.floor((np.asarray(p[:2], float) - self.lo) / self.cell).astype(int)
        return tuple(np.clip(ij, 0, np.array(self.shape) - 1))

    def nearest_free(self, ij: tuple[int, int]) -> tuple[int, int]:
        """ij, or the nearest cell a path may use (ij itself where there is none)."""
        if self.free[ij]:
            return ij
        cand = np.argwhere(self.free)
        if not len(cand):
            return ij
        return tuple(cand[np.argmin(np.sum((cand - np.array(ij)) ** 2, 1))])

    def line_free(self, a, b) -> bool:
        """Every cell the straight segment a -> b passes (sampled at a quarter cell) may be used by a path."""
        a, b = np.asarray(a[:2], float), np.asarray(b[:2], float)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.25 * self.cell))) + 1)
        return all(self.free[self.index(a + (b - a) * t)] for t in np.linspace(0.0, 1.0, n)[1:])


def inflate(mask: np.ndarray, cells: int) -> np.ndarray:
    """mask grown by the disk of `cells` cells: every cell within Euclidean index distance `cells` of a true cell."""
    out = mask.copy()
    nx, ny = mask.shape
    for a in range(-cells, cells + 1):
        for b in range(-cells, cells + 1):
            if (a or b) and a * a + b * b <= cells * cells:
                out[max(a, 0):nx + min(a, 0), max(b, 0):ny + min(b, 0)] |= mask[max(-a, 0):nx + min(-a, 0), max(-b, 0):ny + min(-b, 0)]
    return out


def clearance_factors(free: np.ndarray, cell, clearance: float, factor: float) -> np.ndarray:
    """(nx, ny) path factors: `factor` on a free cell within `clearance` metres of a blocked one (the disk of
    round(clearance / least cell side) cells), 1 on the other free cells, inf on blocked ones."""
    free = np.asarray(free, bool)
    near = inflate(~free, int(round(clearance / float(np.min(cell))))) if clearance > 0 else np.zeros(free.shape, bool)
    return np.where(free, np.where(near, factor, 1.0), np.inf)


class FreeSpaceGrid(GridCells):
    """8-connected shortest paths over the x-y grid of free columns at the robot's height band: free cells only,
    no corner cutting (grid_paths.GridGraph); a move by (a, b) cells is `cell` * sqrt(a^2 + b^2) metres long times
    the mean factor of its two cells, `clearance_factor` for a cell within `clearance` metres of a blocked one
    (the disk of round(clearance / cell) cells), 1 for the others."""

    def __init__(self, occupancy, lo, hi, cell: float = 0.1, z_range: tuple[float, float] = (0.8, 1.4), clearance: float = 0.2,
                 clearance_factor: float = 3.0) -> None:
        self.lo = np.asarray(lo[:2], float)
        self.cell = cell
        self.shape = tuple(int(n) for n in np.maximum(1, np.round((np.asarray(hi[:2]) - self.lo) / cell)))
        xs = self.lo[0] + (np.arange(self.shape[0]) + 0.5) * cell
        ys = self.lo[1] + (np.arange(self.shape[1]) + 0.5) * cell
        zs = np.linspace(z_range[0], z_range[1], 4)
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        occ = occupancy.occupied(np.stack([gx, gy, gz], -1).reshape(-1, 3)).reshape(*self.shape, len(zs))
        blocked = occ.any(axis=2)
        self.free = ~blocked
        self.factors = clearance_factors(self.free, cell, clearance, clearance_factor)
        self.centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
        step_lengths = np.array([[cell * np.hypot(a, b) for b in (-1, 0, 1)] for a in (-1, 0, 1)])
        self.graph = GridGraph.build(self.factors, step_lengths, corner_cutting=False)
        self._distances: dict[tuple[int, int], np.ndarray] = {}  # the last few sources' distances

    def distances(self, source) -> np.ndarray:
        """Path length (m, each move weighted by its cells' factors) from `source` (x, y) to every cell; inf where unreachable
        (the last few kept)."""
        start = self.nearest_free(self.index(source))
        cache = self._distances
        if start in cache:
            return cache[start]
        dist = self.graph.distances(int(np.ravel_multi_index(start, self.shape))).reshape(self.shape)
        if len(cache) >= 16:
            cache.pop(next(iter(cache)))
        cache[start] = dist
        return dist

    def path(self, start, goal) -> np.ndarray:
        """Cell centres (P, 2) from start to goal (inclusive of the goal point itself)."""
        dist = self.distances(goal)  # descend the distance field from the start
        ij = self.nearest_free(self.index(start))
        if not np.isfinite(dist[ij]):
            return np.asarray([np.asarray(goal[:2], float)])
        pts = []
        while dist[ij] > 0:
            best = ij
            for a in (-1, 0, 1):
                for b in (-1, 0, 1):
                    ti, tj = ij[0] + a, ij[1] + b
                    if 0 <= ti < self.shape[0] and 0 <= tj < self.shape[1] and dist[ti, tj] < dist[best]:
                        best = (ti, tj)
            if best == ij:
                break
            ij = best
            pts.append(self.centres[ij])
        pts.append(np.asarray(goal[:2], float))
        return np.asarray(pts)


class WaypointFollower:
    """Drives to (x, y[, z, yaw]) targets with one control axis per step."""

    def __init__(self, grid: FreeSpaceGrid, motion, lookahead: float = 0.6, yaw_tolerance: float = 0.2) -> None:
        self.grid, self.motion = grid, motion
        self.lookahead, self.yaw_tolerance = lookahead, yaw_tolerance

    def control(self, pose: np.ndarray, target: np.ndarray, final_yaw: float | None = None, tolerance: float = 0.25) -> np.ndarray | None:
        """The next control toward target; None once within `tolerance` (and turned to final_yaw if given)."""
        b = self.motion.bounds
        u = np.zeros(4)
        offset = np.asarray(target[:2], float) - pose[:2]
        if np.linalg.norm(offset) <= tolerance:
            if final_yaw is None:
                return None
            err = wrap_angle(final_yaw - pose[3])
            if abs(err) <= self.yaw_tolerance:
                return None
            u[3] = np.clip(err, -b[3], b[3])
            return u
        path = self.grid.path(pose, target)
        aim = path[0]
        for p in path:  # the farthest path point within the lookahead in line of sight (or the first one)
            if np.linalg.norm(p - pose[:2]) > self.lookahead or not self.grid.line_free(pose, p):
                break
            aim = p
        d = aim - pose[:2]
        err = wrap_angle(np.arctan2(d[1], d[0]) - pose[3])
        if abs(err) > self.yaw_tolerance:
            u[3] = np.clip(err, -b[3], b[3])
        else:
            u[0] = min(b[0], float(np.linalg.norm(d)))
        return u
