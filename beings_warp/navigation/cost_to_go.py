"""Cost-to-go from the belief: the expected free-space distance to the goal (ours, not the paper's).

V lives on a grid of path cells finer than the belief's: each x-y belief cell (masses pi_j marginalised over z and
heading) is cut into s x s path cells (s = `to_go_subdivision`, cells of at most MPCConfig.to_go_cell, by default
the occupancy's 0.1 m voxel), so that a doorway narrower than a belief cell stays open, a thin wall inside one stays
a wall, and V's free space is the space the rollouts' collision checks see. A path cell is free where its column is
free at no less than `free_share` (1/2) of the search range's heights (voxel steps) in the planner's occupancy (not
ground truth), blocked otherwise (or where a blocked move marked it, `CostToGo.block`). V cannot tell heights
apart: a column free at a few heights only (the rim of a wall, whose splats' reach wiggles by a voxel with height)
would promise the robot a way at a height it is not flying at, while open space is free at most heights (all but
the floor's and ceiling's reach).

Each belief cell j's mass sits at its source r_j, the free path cell nearest its centre (the first in row-major
order among equals; none where the cell has no free path cell, and then its mass is left out): `belief_sources`.
g(c, r) is the shortest 8-connected path length between the centres of path cells c and r through free cells only
(a diagonal move only where both cells it passes by are free: no corner of a wall is cut), inf where no such path
exists (`source_geodesics`). Walls are walls: no path enters a blocked cell, so any way round is cheaper than any
way through. With a clearance (MPCConfig.to_go_clearance > 0; off by default) a move's length is weighted by the mean
factor of its two cells, `clearance_factor` for a free cell within the clearance of a blocked one, 1 for the others
(`free_space.clearance_factors`): V then prefers ways that keep clear of walls and still takes a narrow one where there is no
other.

For a free cell c whose component (the free cells reachable from it) holds mass m_C = sum_{j: r_j in C} pi_j > 0,

    V(c) = sum_{j: r_j in C} pi_j g(c, r_j) / m_C

the expected distance to the goal given that it is reachable from c: the mass of cells without a source and in
other components is left out and the rest renormalised, so V is finite wherever the robot can be. Every other cell
(blocked, or in a component without mass) is given V in layers, by its number of 8-connected moves from the
cells with a value: the largest V(n) + l(n, c) over its neighbours n of earlier layers, l the move's length
(`fill_from_neighbours`). A blocked cell's V so exceeds every free neighbour's, on both sides of a thin wall (the
least neighbour's + the step would let a wall's far side pull through it), and the bilinear lookup near a wall
rises into it; a pocket without mass rises the same way. Where no free cell's component holds mass, V = 0
everywhere (nothing to go to). `cost_to_go_values` computes it.

The MPC adds w_G V(s_K) (bilinear between path cell centres) to J: it pulls a rollout's end toward where the belief
mass is, around obstacles, farther than one horizon reaches, and is flat only where the belief is.

Why: the paper's J = D(I_K, I_g) + sum C / (P Q) has no term that favours travel, so far from the goal (where D
is flat) the cheapest rollout is to turn in place (C = 0). With an informative belief (the similarity prior, or
one revised by search) V gives the robot a direction at any distance.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components

from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.free_space import clearance_factors
from beings_warp.navigation.grid_paths import NEIGHBOUR_SHIFTS, GridGraph


def to_go_subdivision(belief_cell, to_go_cell: float) -> int:
    """s, the least integer with max(belief cell's x-y sides) / s <= to_go_cell: the path cells per belief cell side."""
    return max(1, int(np.ceil(float(np.max(np.asarray(belief_cell, dtype=np.float64)[:2])) / to_go_cell - 1e-9)))


def belief_sources(free: np.ndarray, subdivision: int) -> np.ndarray:
    """(nx * ny,) the flat path cell index of each belief cell's source r_j, row-major over the belief's (nx, ny)
    cells: of its s x s path cells (free (nx s, ny s)), the free one nearest its centre, the first in row-major
    order among equals; -1 where none is free."""
    s = subdivision
    nx, ny = free.shape[0] // s, free.shape[1] // s
    a, b = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
    order = np.lexsort((b.ravel(), a.ravel(), ((a + 0.5 - s / 2) ** 2 + (b + 0.5 - s / 2) ** 2).ravel()))  # nearest first
    blocks = np.asarray(free, bool).reshape(nx, s, ny, s).transpose(0, 2, 1, 3).reshape(nx, ny, s * s)[..., order]
    first = np.argmax(blocks, axis=2)  # the nearest free path cell of each belief cell (0 where none)
    i = np.arange(nx)[:, None] * s + a.ravel()[order][first]
    j = np.arange(ny)[None, :] * s + b.ravel()[order][first]
    return np.where(blocks.any(axis=2), i * free.shape[1] + j, -1).reshape(-1)


def step_lengths(cell: np.ndarray) -> np.ndarray:
    """(3, 3): the length hypot(a c_x, b c_y) of a move by (a, b) cells, indexed [a + 1, b + 1]."""
    return np.array([[np.hypot(a * cell[0], b * cell[1]) for b in (-1, 0, 1)] for a in (-1, 0, 1)])


def free_graph(free: np.ndarray, cell: np.ndarray, factors: np.ndarray | None = None) -> GridGraph:
    """The moves between the free cells of a 2-D grid (free (nx, ny) bool, cell (2,) sizes): 8-connected, no corner
    cutting, a move by (a, b) hypot(a c_x, b c_y) long times the mean of its two cells' `factors` (default 1)
    (grid_paths.GridGraph with blocked cells as no node)."""
    f = np.where(free, 1.0 if factors is None else factors, np.inf)
    return GridGraph.build(f, step_lengths(cell), corner_cutting=False)


def source_geodesics(free: np.ndarray, cell: np.ndarray, sources: np.ndarray, factors: np.ndarray | None = None,
                     graph: GridGraph | None = None) -> np.ndarray:
    """g (S, M): the shortest path lengths from each source cell (flat indices) to every cell through free cells
    only (`free_graph`, moves weighted by `factors`, or `graph` where it is already built); inf where no free path
    joins them, and from or to a blocked cell (0 at the source)."""
    if not len(sources):
        return np.zeros((0, np.size(free)))
    graph = free_graph(free, cell, factors) if graph is None else graph
    g = graph.distances(np.asarray(sources, dtype=np.int64)).reshape(len(sources), -1)
    blocked = ~np.asarray(free, bool).reshape(-1)
    g[:, blocked] = np.inf
    g[blocked[sources]] = np.inf
    return g


def component_labels(free: np.ndarray, graph: GridGraph) -> np.ndarray:
    """(M,) the component of each cell of `graph` (`free_graph` of `free`): the free cells joined by free paths share
    one label, -1 for a blocked cell."""
    _, labels = connected_components(graph.edges, directed=False)
    return np.where(np.asarray(free, bool).reshape(-1), labels, -1)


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


def cost_to_go_values(finite_geodesics: np.ndarray, source_labels: np.ndarray, labels: np.ndarray, masses: np.ndarray,
                      shape: tuple[int, int], cell: np.ndarray) -> np.ndarray:
    """V (shape) of the module's definition from g with inf as 0 (S, M) (`source_geodesics`, then inf -> 0), the
    sources' and the cells' `component_labels` (-1: blocked) and the sources' masses (S,): V(c) = sum_{r in C(c)}
    pi_r g(r, c) / m_C(c) on free cells whose component holds mass, the others filled from their neighbours
    (`fill_from_neighbours`); 0 everywhere where no component holds mass."""
    free = labels >= 0
    m = np.asarray(masses, dtype=np.float64)
    per_component = np.bincount(source_labels, weights=m, minlength=labels.size) if len(m) else np.zeros(labels.size)
    component_mass = np.where(free, per_component[np.maximum(labels, 0)], 0.0)  # m_C(c): the mass reachable from c
    known = free & (component_mass > 0.0)
    if not known.any():
        return np.zeros(shape)
    v = np.zeros(labels.size)
    v[known] = (m.astype(finite_geodesics.dtype) @ finite_geodesics)[known] / component_mass[known]  # (no float64 copy of g)
    return fill_from_neighbours(v.reshape(shape), known.reshape(shape), cell)


class CostToGo:
    """V on the path grid (the module's definition): `subdivision` path cells per belief cell side, the free columns
    from the planner's occupancy, less the cells marked by `block`."""

    def __init__(self, belief: GridBelief, occupancy, z_range: tuple[float, float], subdivision: int = 1, free_share: float = 0.5,
                 clearance: float = 0.0, clearance_factor: float = 3.0) -> None:
        s = int(subdivision)
        self.clearance, self.clearance_factor = float(clearance), float(clearance_factor)
        self.belief_shape = tuple(belief.shape[:2])
        shape = (self.belief_shape[0] * s, self.belief_shape[1] * s)
        lo = np.asarray(belief.lo[:2], dtype=np.float64)
        cell = np.asarray(belief.cell_size[:2], dtype=np.float64) / s
        xs = lo[0] + (np.arange(shape[0]) + 0.5) * cell[0]
        ys = lo[1] + (np.arange(shape[1]) + 0.5) * cell[1]
        step = getattr(occupancy, "voxel", 0.1)
        zs = np.arange(z_range[0], z_range[1] + 1e-9, step) if z_range[1] > z_range[0] else np.array([z_range[0]])
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        occupied = occupancy.occupied(np.stack([gx, gy, gz], -1).reshape(-1, 3)).reshape(len(xs), len(ys), len(zs))
        self.lo, self.cell, self.shape, self.subdivision = lo, cell, shape, s
        self._set_free((~occupied).mean(axis=2) >= free_share)  # free at no less than free_share of the heights

    @classmethod
    def from_free(cls, free: np.ndarray, lo, cell, subdivision: int = 1, clearance: float = 0.0, clearance_factor: float = 3.0) -> CostToGo:
        """V on a path grid of cells (nx s, ny s) of sizes `cell` from its lower corner `lo`, `free` given, for a
        belief of (nx, ny) cells s times as large."""
        self = cls.__new__(cls)
        self.clearance, self.clearance_factor = float(clearance), float(clearance_factor)
        self.lo, self.cell = np.asarray(lo, dtype=np.float64)[:2], np.broadcast_to(np.asarray(cell, dtype=np.float64), (2,)).copy()
        self.shape, self.subdivision = tuple(np.shape(free)), int(subdivision)
        if self.shape[0] % self.subdivision or self.shape[1] % self.subdivision:
            raise ValueError(f"CostToGo.from_free: a grid of {self.shape} cells is not {self.subdivision} x {self.subdivision} per belief cell")
        self.belief_shape = (self.shape[0] // self.subdivision, self.shape[1] // self.subdivision)
        self._set_free(np.array(free, bool))
        return self

    def _set_free(self, free: np.ndarray) -> None:
        self.free = free
        self.sources = belief_sources(free, self.subdivision)  # (nx ny,) r_j, -1 where the belief cell has none
        have = self.sources >= 0
        graph = free_graph(free, self.cell, clearance_factors(free, self.cell, self.clearance, self.clearance_factor))
        g = source_geodesics(free, self.cell, self.sources[have], graph=graph)
        g[~np.isfinite(g)] = 0.0
        self._finite = g.astype(np.float32)  # (a large room's path grid: tens of MB)
        self.labels = component_labels(free, graph)
        self._source_labels = self.labels[self.sources[have]]
        self._has_source = have

    def cell_of(self, positions) -> np.ndarray:
        """(..., 2) integer x-y cell of each position (..., >= 2), clamped to the grid."""
        p = np.asarray(positions, dtype=np.float64)[..., :2]
        return np.clip(np.floor((p - self.lo) / self.cell).astype(int), 0, np.array(self.shape) - 1)

    def block(self, positions, keep=None) -> bool:
        """Mark the x-y cells holding `positions` (P, >= 2) blocked (a move into them did not happen) and recompute
        g, except the cell holding `keep` (the robot's); whether any cell changed."""
        return self.block_moves([(positions, keep)])

    def block_moves(self, moves) -> bool:
        """`block` for several (positions, keep) pairs with one recomputation of g; whether any cell changed."""
        free = self.free.copy()
        for positions, keep in moves:
            ij = self.cell_of(np.atleast_2d(positions))
            if keep is not None:
                ij = ij[np.any(ij != self.cell_of(keep), axis=-1)]
            free[ij[:, 0], ij[:, 1]] = False
        changed = bool((free != self.free).any())
        if changed:
            self._set_free(free)
        return changed

    def values(self, belief: GridBelief) -> np.ndarray:
        """V at every path cell centre, (nx s, ny s), from the belief's masses (marginalised over z and heading),
        each at its cell's source (`belief_sources`)."""
        masses = belief.masses if belief.dims == 2 else belief.masses.sum(axis=2)
        return cost_to_go_values(self._finite, self._source_labels, self.labels, masses.reshape(-1)[self._has_source], self.shape, self.cell)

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
