"""Cost-to-go from the belief: the expected free-space distance to the goal (ours, not the paper's).

On the belief's x-y grid (cells c, masses pi_j marginalised over z),

    V(c) = sum_j pi_j g(c, j)

where g is the shortest 8-connected path length between cell centres through
the planner's occupancy (not ground truth). A cell whose whole column is
occupied stays passable at `blocked_factor` times the length, so V is finite
everywhere and rises steeply through walls instead of jumping to infinity.
The MPC adds w_G V(s_K) (bilinear between cell centres) to J: it pulls a
rollout's end toward where the belief mass is, around obstacles, farther than
one horizon reaches, and is flat only where the belief is.

Why: the paper's J = D(I_K, I_g) + sum C / (P Q) has no term that favours
travel, so far from the goal (where D is flat) the cheapest rollout is to turn
in place (C = 0). With an informative belief (the similarity prior, or one
revised by search) V gives the robot a direction at any distance.
"""

from __future__ import annotations

import numpy as np

from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.grid_paths import GridGraph


def grid_geodesics(free: np.ndarray, cell: np.ndarray, blocked_factor: float = 10.0) -> np.ndarray:
    """All-pairs shortest path lengths g (M, M) between the cells of a 2-D grid, 8-connected.

    free: (nx, ny) bool; cell: (2,) cell sizes (cx, cy). A move by (a, b) cells costs its length
    hypot(a cx, b cy) times the mean of its endpoints' factors (1 free, blocked_factor blocked; corners
    may be cut): grid_paths.GridGraph, every cell a node.
    """
    factors = np.where(free, 1.0, float(blocked_factor))
    step_lengths = np.array([[np.hypot(a * cell[0], b * cell[1]) for b in (-1, 0, 1)] for a in (-1, 0, 1)])
    return GridGraph.build(factors, step_lengths, corner_cutting=True).distances()


class CostToGo:
    """V(c) = sum_j pi_j g(c, j) on the belief's x-y grid; g from `grid_geodesics` over free columns."""

    def __init__(self, belief: GridBelief, occupancy, z_range: tuple[float, float], blocked_factor: float = 10.0) -> None:
        self.shape = tuple(belief.shape[:2])
        self.lo = np.asarray(belief.lo[:2], dtype=np.float64)
        self.cell = np.asarray(belief.cell_size[:2], dtype=np.float64)
        xs = self.lo[0] + (np.arange(self.shape[0]) + 0.5) * self.cell[0]
        ys = self.lo[1] + (np.arange(self.shape[1]) + 0.5) * self.cell[1]
        step = getattr(occupancy, "voxel", 0.1)
        zs = np.arange(z_range[0], z_range[1] + 1e-9, step) if z_range[1] > z_range[0] else np.array([z_range[0]])
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        occupied = occupancy.occupied(np.stack([gx, gy, gz], -1).reshape(-1, 3)).reshape(len(xs), len(ys), len(zs))
        self.free = ~occupied.all(axis=2)  # some height in the search range is free
        self.geodesics = grid_geodesics(self.free, self.cell, blocked_factor)

    def values(self, belief: GridBelief) -> np.ndarray:
        """V at every x-y cell centre, (nx, ny), from the belief's masses (marginalised over z)."""
        masses = belief.masses if belief.dims == 2 else belief.masses.sum(axis=2)
        return (self.geodesics @ masses.reshape(-1)).reshape(self.shape)

    def at(self, values: np.ndarray, positions) -> np.ndarray:
        """Bilinear V between cell centres at positions (..., >= 2), clamped to the grid (the kernel's rule)."""
        p = np.asarray(positions, dtype=np.float64)[..., :2]
        f = (p - self.lo) / self.cell - 0.5
        f = np.clip(f, 0.0, np.array(self.shape) - 1.0)
        i0 = np.minimum(np.floor(f).astype(int), np.array(self.shape) - 2).clip(0)
        t = f - i0
        i1 = np.minimum(i0 + 1, np.array(self.shape) - 1)
        v = values
        a = v[i0[..., 0], i0[..., 1]] * (1 - t[..., 1]) + v[i0[..., 0], i1[..., 1]] * t[..., 1]
        b = v[i1[..., 0], i0[..., 1]] * (1 - t[..., 1]) + v[i1[..., 0], i1[..., 1]] * t[..., 1]
        return a * (1 - t[..., 0]) + b * t[..., 0]
