"""Grid shortest paths against Dijkstra (the cost-to-go's geodesics, the free-space grid's distances and paths),
V = G pi, and the bilinear lookup."""

import heapq
from itertools import product

import numpy as np

from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.cost_to_go import CostToGo, grid_geodesics
from beings_warp.navigation.free_space import FreeSpaceGrid
from beings_warp.navigation.grid_paths import GridGraph


def dijkstra_on(shape: tuple[int, int], source: tuple[int, int], move_cost) -> np.ndarray:
    """Plain Dijkstra over the 8-connected cells of a grid: move_cost(i, j, a, b) is the length of the move from cell
    (i, j) by (a, b), or None where that move is not allowed. Distances (nx, ny)."""
    nx, ny = shape
    dist = np.full((nx, ny), np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for a, b in product((-1, 0, 1), repeat=2):
            ti, tj = i + a, j + b
            if (a, b) == (0, 0) or not (0 <= ti < nx and 0 <= tj < ny):
                continue
            step = move_cost(i, j, a, b)
            if step is not None and d + step < dist[ti, tj]:
                dist[ti, tj] = d + step
                heapq.heappush(heap, (d + step, (ti, tj)))
    return dist


def dijkstra(free: np.ndarray, cell: np.ndarray, source: tuple[int, int], blocked_factor: float) -> np.ndarray:
    """Every cell, a move's length hypot(a c_x, b c_y) times the mean of its two cells' factors (blocked_factor where
    a cell is not free); flattened."""
    fac = np.where(free, 1.0, blocked_factor)
    return dijkstra_on(free.shape, source, lambda i, j, a, b: np.hypot(a * cell[0], b * cell[1]) * 0.5 * (fac[i, j] + fac[i + a, j + b])).reshape(-1)


def test_free_grid_geodesics_are_octile_distances():
    cell = np.array([0.5, 0.4])
    g = grid_geodesics(np.ones((4, 3), bool), cell)
    ij = np.array(list(np.ndindex(4, 3)))
    d = np.abs(ij[:, None, :] - ij[None, :, :]) * cell
    # 8-connected: diagonal moves of (cx, cy) while both axes have steps left, then straight ones
    steps = np.abs(ij[:, None, :] - ij[None, :, :])
    diag = steps.min(axis=2)
    octile = diag * np.hypot(*cell) + (steps[..., 0] - diag) * cell[0] + (steps[..., 1] - diag) * cell[1]
    np.testing.assert_allclose(g, octile, rtol=1e-12)
    assert np.all(g <= d.sum(axis=2) + 1e-12) and np.all(g >= np.linalg.norm(d, axis=2) - 1e-12)


def test_geodesics_match_dijkstra_on_random_obstacles():
    rng = np.random.default_rng()
    for _ in range(3):
        nx, ny = rng.integers(4, 9, 2)
        free = rng.random((nx, ny)) > 0.3
        cell = rng.uniform(0.3, 0.8, 2)
        factor = float(rng.uniform(2.0, 12.0))
        g = grid_geodesics(free, cell, factor)
        for s in rng.choice(nx * ny, 4, replace=False):
            np.testing.assert_allclose(g[s], dijkstra(free, cell, np.unravel_index(s, (nx, ny)), factor), rtol=1e-12)
        np.testing.assert_allclose(g, g.T, rtol=1e-12)


def dijkstra_free_cells(free: np.ndarray, cell: float, source: tuple[int, int]) -> np.ndarray:
    """Moves of cell * hypot(a, b) between free cells only, a diagonal only where both cells it passes are free."""
    def move(i, j, a, b):
        if not free[i + a, j + b] or (a and b and not (free[i + a, j] and free[i, j + b])):
            return None
        return cell * np.hypot(a, b)

    return dijkstra_on(free.shape, source, move)


def test_grid_graph_without_corner_cutting_matches_dijkstra_on_random_grids():
    rng = np.random.default_rng()
    for _ in range(4):
        nx, ny = rng.integers(3, 12, 2)
        free = rng.random((nx, ny)) > 0.3
        cell = float(rng.uniform(0.1, 0.6))
        lengths = np.array([[cell * np.hypot(a, b) for b in (-1, 0, 1)] for a in (-1, 0, 1)])
        graph = GridGraph.build(np.where(free, 1.0, np.inf), lengths, corner_cutting=False)
        for s in map(tuple, np.argwhere(free)[:5]):
            got = graph.distances(int(np.ravel_multi_index(s, (nx, ny)))).reshape(nx, ny)
            want = dijkstra_free_cells(free, cell, s)
            assert np.array_equal(np.isinf(got), np.isinf(want))
            np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-12)


class _Walls:
    """Occupancy stand-in: a wall along x = 0 for y < 1 at every height."""

    voxel = 0.1

    def occupied(self, points):
        p = np.asarray(points)
        return (np.abs(p[:, 0]) < 0.3) & (p[:, 1] < 1.0)


def test_cost_to_go_goes_round_a_wall_and_follows_the_belief():
    belief = GridBelief.uniform([-2.0, -2.0], [2.0, 2.0], 0.5)
    ctg = CostToGo(belief, _Walls(), (0.5, 1.5))
    assert not ctg.free[3:5, :6].any() and ctg.free[:, 6:].all()
    masses = np.zeros(belief.shape)
    goal = (6, 1)  # x = 1.25, y = -1.25, behind the wall from the west side
    masses[goal] = 1.0
    belief.masses = masses
    v = ctg.values(belief)
    np.testing.assert_allclose(v.reshape(-1), ctg.geodesics[:, np.ravel_multi_index(goal, belief.shape)])
    west = v[1, 1]  # x = -1.25, y = -1.25: straight line 2.5 m, round the wall much more
    assert west > 2.5 + 2.0
    # a spread belief averages the distances
    masses = np.random.default_rng().dirichlet(np.ones(belief.masses.size)).reshape(belief.shape)
    belief.masses = masses
    np.testing.assert_allclose(ctg.values(belief).reshape(-1), ctg.geodesics @ masses.reshape(-1), rtol=1e-12)
    # bilinear: exact at centres, between the neighbours elsewhere, clamped outside
    vals = ctg.values(belief)
    centres = belief.cell_centres()
    np.testing.assert_allclose(ctg.at(vals, centres), vals.reshape(-1), rtol=1e-12)
    mid = 0.5 * (centres[0] + centres[1])
    np.testing.assert_allclose(ctg.at(vals, mid), 0.5 * (vals[0, 0] + vals[0, 1]), rtol=1e-12)
    np.testing.assert_allclose(ctg.at(vals, [-9.0, -9.0]), vals[0, 0], rtol=1e-12)


def test_free_space_grid_goes_round_a_wall():
    """FreeSpaceGrid's distances are Dijkstra's over its free cells; its path descends them from the start's cell
    through free neighbours, round the wall, to the goal."""
    grid = FreeSpaceGrid(_Walls(), [-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], cell=0.2)
    start, goal = np.array([-1.2, -1.5]), np.array([1.2, -1.5])
    dist = grid.distances(goal)
    np.testing.assert_allclose(dist, dijkstra_free_cells(grid.free, grid.cell, grid.index(goal)), rtol=1e-12)
    assert dist[grid.index(start)] > 2.4 + 2.0  # round the wall (x = 0 for y < 1), not through it
    path = grid.path(start, goal)
    cells = [grid.index(start)] + [grid.index(p) for p in path[:-1]]
    assert all(grid.free[c] for c in cells) and np.array_equal(path[-1], goal) and dist[cells[-1]] == 0.0
    assert np.abs(np.diff(np.array(cells), axis=0)).max() == 1 and np.all(np.diff([dist[c] for c in cells]) < 0)
