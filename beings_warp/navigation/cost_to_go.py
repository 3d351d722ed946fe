"""Cost-to-go from the belief: the expected free-space distance to the goal (ours, not the paper's).

On the belief's x-y grid (cells c, masses pi_j marginalised over z and heading), a cell is free where some
height of its column in the search range is free in the planner's occupancy (not ground truth), blocked
otherwise (or where a blocked move marked it, `CostToGo.block`). g(c, j) is the shortest 8-connected path
length between the centres of free cells c and j through free cells only (a diagonal move only where both cells
it passes by are free: no corner of a wall is cut), inf where no such path exists (`free_geodesics`). Walls are
walls: no path enters a blocked cell, so any way round is cheaper than any way through.

For a free cell c whose component (the free cells reachable from it) holds mass m_C = sum_{j in C} pi_j > 0,

    V(c) = sum_{j in C} pi_j g(c, j) / m_C

the expected distance to the goal given that it is reachable from c: the mass in blocked cells and in other
components is left out and the rest renormalised, so V is finite wherever the robot can be. Every other cell
(blocked, or in a component without mass) is given V in layers, by its number of 8-connected moves from the
cells with a value: the largest V(n) + l(n, c) over its neighbours n of earlier layers, l the move's length
(`fill_from_neighbours`). A blocked cell's V so exceeds every free neighbour's, on both sides of a thin wall (the
least neighbour's + the step would let a wall's far side pull through it), and the bilinear lookup near a wall
rises into it; a pocket without mass rises the same way. Where no free cell's component holds mass, V = 0
everywhere (nothing to go to). `cost_to_go_values` computes it.

The MPC adds w_G V(s_K) (bilinear between cell centres) to J: it pulls a rollout's end toward where the belief
mass is, around obstacles, farther than one horizon reaches, and is flat only where the belief is.

Why: the paper's J = D(I_K, I_g) + sum C / (P Q) has no term that favours travel, so far from the goal (where D
is flat) the cheapest rollout is to turn in place (C = 0). With an informative belief (the similarity prior, or
one revised by search) V gives the robot a direction at any distance.
"""

from __future__ import annotations

import numpy as np

from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.grid_paths import NEIGHBOUR_SHIFTS, GridGraph


def step_lengths(cell: np.ndarray) -> np.ndarray:
    """(3, 3): the length hypot(a c_x, b c_y) of a move by (a, b) cells, indexed [a + 1, b + 1]."""
    return np.array([[np.hypot(a * cell[0], b * cell[1]) for b in (-1, 0, 1)] for a in (-1, 0, 1)])


def free_geodesics(free: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """All-pairs shortest path lengths g (M, M) between the cells of a 2-D grid through free cells only, 8-connected
    without corner cutting (grid_paths.GridGraph with blocked cells as no node): inf between cells that no free path
    joins, and from or to a blocked cell (0 on the diagonal). free: (nx, ny) bool; cell: (2,) cell sizes (cx, cy)."""
    g = GridGraph.build(np.where(free, 1.0, np.inf), step_lengths(cell), corner_cutting=False).distances()
    blocked = ~np.asarray(free, bool).reshape(-1)
    g[blocked, :] = np.inf
    g[:, blocked] = np.inf
    return g


def fill_from_neighbours(values: np.ndarray, known: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """values (nx, ny) where `known`; the other cells in layers, by their number of 8-connected moves from a known
    cell: each takes the largest values[n] + l(n, c) over its 8 neighbours n of earlier layers (l the move's
    length), so V rises into a wall from every side it has. All cells inf where none is known."""
    v = np.where(known, values, -np.inf).astype(np.float64)
    have = np.array(known, bool)
    if not have.any():
        return np.full(v.shape, np.inf)
    lengths = step_lengths(cell)
    nx, ny = v.shape
    while not have.all():
        best = np.full(v.shape, -np.inf)
        for a, b in NEIGHBOUR_SHIFTS:
            # the cells c reached by a move by (a, b) from a cell n of an earlier layer: best[c] = max(v[n] + l)
            src_i, dst_i = slice(max(-a, 0), nx + min(-a, 0)), slice(max(a, 0), nx + min(a, 0))
            src_j, dst_j = slice(max(-b, 0), ny + min(-b, 0)), slice(max(b, 0), ny + min(b, 0))
            np.maximum(best[dst_i, dst_j], v[src_i, src_j] + lengths[a + 1, b + 1], out=best[dst_i, dst_j])
        layer = ~have & (best > -np.inf)
        v[layer] = best[layer]
        have |= layer
    return v


def component_labels(geodesics: np.ndarray) -> np.ndarray:
    """(M,) the component of each cell: the least index of a cell it reaches (g finite), -1 for a blocked cell."""
    finite = np.isfinite(geodesics)
    labels = np.argmax(finite, axis=1)
    labels[~finite.any(axis=1)] = -1
    return labels


def cost_to_go_values(finite_geodesics: np.ndarray, labels: np.ndarray, masses: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """V (nx, ny) of the module's definition from g with inf as 0 (`free_geodesics`, then np.where(finite, g, 0)),
    the cells' `component_labels` (-1: blocked) and the x-y masses (nx, ny): V(c) = sum_{j in C(c)} pi_j g(c, j) /
    m_C(c) on free cells whose component holds mass, the others filled from their neighbours
    (`fill_from_neighbours`); 0 everywhere where no component holds mass."""
    shape = masses.shape
    free = labels >= 0
    m = np.where(free, masses.reshape(-1), 0.0).astype(np.float64)
    per_component = np.bincount(labels[free], weights=m[free], minlength=labels.size)
    component_mass = np.where(free, per_component[np.maximum(labels, 0)], 0.0)  # m_C(c): the mass reachable from c
    known = free & (component_mass > 0.0)
    if not known.any():
        return np.zeros(shape)
    v = np.zeros(m.size)
    v[known] = (finite_geodesics @ m)[known] / component_mass[known]
    return fill_from_neighbours(v.reshape(shape), known.reshape(shape), cell)


class CostToGo:
    """V on the belief's x-y grid (the module's definition); the free columns from the planner's occupancy, less
    the cells marked by `block`."""

    def __init__(self, belief: GridBelief, occupancy, z_range: tuple[float, float]) -> None:
        shape = tuple(belief.shape[:2])
        lo = np.asarray(belief.lo[:2], dtype=np.float64)
        cell = np.asarray(belief.cell_size[:2], dtype=np.float64)
        xs = lo[0] + (np.arange(shape[0]) + 0.5) * cell[0]
        ys = lo[1] + (np.arange(shape[1]) + 0.5) * cell[1]
        step = getattr(occupancy, "voxel", 0.1)
        zs = np.arange(z_range[0], z_range[1] + 1e-9, step) if z_range[1] > z_range[0] else np.array([z_range[0]])
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        occupied = occupancy.occupied(np.stack([gx, gy, gz], -1).reshape(-1, 3)).reshape(len(xs), len(ys), len(zs))
        self.lo, self.cell, self.shape = lo, cell, shape
        self._set_free(~occupied.all(axis=2))  # some height in the search range is free

    @classmethod
    def from_free(cls, free: np.ndarray, lo, cell) -> CostToGo:
        """V on a grid of cells (nx, ny) of sizes `cell` from its lower corner `lo`, `free` given."""
        self = cls.__new__(cls)
        self.lo, self.cell = np.asarray(lo, dtype=np.float64)[:2], np.broadcast_to(np.asarray(cell, dtype=np.float64), (2,)).copy()
        self.shape = tuple(np.shape(free))
        self._set_free(np.array(free, bool))
        return self

    def _set_free(self, free: np.ndarray) -> None:
        self.free = free
        self.geodesics = free_geodesics(free, self.cell)  # g, inf where no free path
        self._finite = np.where(np.isfinite(self.geodesics), self.geodesics, 0.0)
        self.labels = component_labels(self.geodesics)

    def cell_of(self, positions) -> np.ndarray:
        """(..., 2) integer x-y cell of each position (..., >= 2), clamped to the grid."""
        p = np.asarray(positions, dtype=np.float64)[..., :2]
        return np.clip(np.floor((p - self.lo) / self.cell).astype(int), 0, np.array(self.shape) - 1)

    def block(self, positions, keep=None) -> bool:
        """Mark the x-y cells holding `positions` (P, >= 2) blocked (a move into them did not happen) and recompute
        g, except the cell holding `keep` (the robot's); whether any cell changed."""
        ij = self.cell_of(np.atleast_2d(positions))
        if keep is not None:
            ij = ij[np.any(ij != self.cell_of(keep), axis=-1)]
        changed = bool(self.free[ij[:, 0], ij[:, 1]].any())
        if changed:
            free = self.free.copy()
            free[ij[:, 0], ij[:, 1]] = False
            self._set_free(free)
        return changed

    def values(self, belief: GridBelief) -> np.ndarray:
        """V at every x-y cell centre, (nx, ny), from the belief's masses (marginalised over z and heading)."""
        masses = belief.masses if belief.dims == 2 else belief.masses.sum(axis=2)
        return cost_to_go_values(self._finite, self.labels, masses, self.cell)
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
