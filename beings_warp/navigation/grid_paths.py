"""Shortest paths on an 8-connected grid of x-y cells (scipy.sparse.csgraph's Dijkstra).

Cell (i, j) neighbours (i + a, j + b) for a, b in {-1, 0, 1}, not both 0. A move
by (a, b) from cell u to cell v costs

    w(u, v) = l(a, b) * (f(u) + f(v)) / 2,

l(a, b) the caller's step length (metres; l(-a, -b) = l(a, b)) and f a per-cell
factor: 1 for free space, larger for a cell to be crossed at a price, not finite
for a cell that is no node at all (no move enters or leaves it). Without corner
cutting, a diagonal move also needs both cells it passes by, (i + a, j) and
(i, j + b), to be nodes. The distance d(s, v) is the least sum of w over the
paths from s to v (0 at s, inf where none is).

The grid's users: the free-space grid of the waypoint follower
(free_space.FreeSpaceGrid) and the belief's cost-to-go
(cost_to_go.free_graph), both over free cells only, no corner cutting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import dijkstra

NEIGHBOUR_SHIFTS = tuple((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0))


@dataclass(frozen=True)
class GridGraph:
    """The moves of an (nx, ny) grid as a sparse graph over its cells in flat (row-major) order."""

    shape: tuple[int, int]
    edges: csr_array  # (M, M): edges[u, v] = w(u, v), M = nx * ny

    @classmethod
    def build(cls, factors: np.ndarray, step_lengths: np.ndarray, corner_cutting: bool = True) -> GridGraph:
        """The graph of a grid whose cells have `factors` (nx, ny) (not finite: no node) and whose moves by (a, b)
        have length step_lengths[a + 1, b + 1] ((3, 3)); diagonal moves past a missing node are left out unless
        corner_cutting."""
        f = np.asarray(factors, dtype=np.float64)
        nx, ny = f.shape
        node = np.isfinite(f)
        index = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, weights = [], [], []
        for a, b in NEIGHBOUR_SHIFTS:
            # moves from the cells [si, sj] to the cells [ti, tj] = [si + a, sj + b]
            si, ti = slice(max(-a, 0), nx + min(-a, 0)), slice(max(a, 0), nx + min(a, 0))
            sj, tj = slice(max(-b, 0), ny + min(-b, 0)), slice(max(b, 0), ny + min(b, 0))
            allowed = node[si, sj] & node[ti, tj]
            if a and b and not corner_cutting:
                allowed &= node[ti, sj] & node[si, tj]  # the cells (i + a, j) and (i, j + b) the move passes by
            length = float(step_lengths[a + 1, b + 1])
            w = length * 0.5 * (f[ti, tj] + f[si, sj])
            rows.append(index[si, sj][allowed])
            cols.append(index[ti, tj][allowed])
            weights.append(w[allowed])
        m = nx * ny
        edges = csr_array((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m))
        return cls((nx, ny), edges)

    def distances(self, sources: int | np.ndarray | None = None) -> np.ndarray:
        """d(s, v) for every cell v: (M,) from one flat source index, (S, M) from S of them, (M, M) from every
        cell (None)."""
        return dijkstra(self.edges, directed=True, indices=sources)
