"""Grid shortest paths against Dijkstra (the cost-to-go's geodesics through free cells, the free-space grid's distances
and paths), V against a cell-by-cell reference (walls as walls, a partition left by its doorway, a belief cell's mass
at its source path cell, a doorway narrower than a belief cell), and the bilinear lookup."""

import heapq
from itertools import product

import numpy as np

from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.cost_to_go import CostToGo, source_geodesics, to_go_subdivision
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


def dijkstra_free_cells(free: np.ndarray, cell, source: tuple[int, int]) -> np.ndarray:
    """Moves of hypot(a c_x, b c_y) between free cells only, a diagonal only where both cells it passes are free."""
    cx, cy = np.broadcast_to(np.asarray(cell, float), (2,))

    def move(i, j, a, b):
        if not free[i + a, j + b] or (a and b and not (free[i + a, j] and free[i, j + b])):
            return None
        return float(np.hypot(a * cx, b * cy))

    return dijkstra_on(free.shape, source, move)


def reference_cost_to_go(free: np.ndarray, cell: np.ndarray, masses: np.ndarray, factors: np.ndarray | None = None) -> np.ndarray:
    """V as cost_to_go.py defines it, cell by cell: on a free cell c whose free component holds mass, sum over the cells
    j it reaches of pi_j g(c, j) / their mass; the other cells in breadth-first layers from those, each the largest
    V(n) + |n - c| over its neighbours n of earlier layers; 0 everywhere where no component holds mass."""
    nx, ny = free.shape
    v = np.full((nx, ny), np.nan)
    for c in map(tuple, np.argwhere(free)):
        g = dijkstra_free_cells(free, cell, c) if factors is None else dijkstra_weighted(factors, float(cell[0]), c)
        reach = np.isfinite(g) & free
        mass = masses[reach].sum()
        if mass > 0:
            v[c] = (masses[reach] * g[reach]).sum() / mass
    if np.isnan(v).all():
        return np.zeros((nx, ny))
    layer = {c: 0 for c in map(tuple, np.argwhere(~np.isnan(v)))}
    frontier = list(layer)
    while frontier:  # breadth-first: each cell's layer is its number of moves from a cell with a value
        nxt = []
        for i, j in frontier:
            for a, b in product((-1, 0, 1), repeat=2):
                t = (i + a, j + b)
                if (a, b) != (0, 0) and 0 <= t[0] < nx and 0 <= t[1] < ny and t not in layer:
                    layer[t] = layer[(i, j)] + 1
                    nxt.append(t)
        frontier = nxt
    for depth in range(1, max(layer.values()) + 1):
        for c in [c for c, d in layer.items() if d == depth]:
            earlier = [(c[0] + a, c[1] + b) for a, b in product((-1, 0, 1), repeat=2)]
            v[c] = max(v[n] + np.hypot((n[0] - c[0]) * cell[0], (n[1] - c[1]) * cell[1]) for n in earlier if n in layer and layer[n] < depth)
    return v


def all_pairs(free: np.ndarray, cell) -> np.ndarray:
    """g (M, M) from every cell of the grid (`source_geodesics` with every cell a source)."""
    return source_geodesics(free, np.asarray(cell, float), np.arange(free.size))


def test_free_grid_geodesics_are_octile_distances():
    cell = np.array([0.5, 0.4])
    g = all_pairs(np.ones((4, 3), bool), cell)
    ij = np.array(list(np.ndindex(4, 3)))
    d = np.abs(ij[:, None, :] - ij[None, :, :]) * cell
    # 8-connected: diagonal moves of (cx, cy) while both axes have steps left, then straight ones
    steps = np.abs(ij[:, None, :] - ij[None, :, :])
    diag = steps.min(axis=2)
    octile = diag * np.hypot(*cell) + (steps[..., 0] - diag) * cell[0] + (steps[..., 1] - diag) * cell[1]
    np.testing.assert_allclose(g, octile, rtol=1e-12)
    assert np.all(g <= d.sum(axis=2) + 1e-12) and np.all(g >= np.linalg.norm(d, axis=2) - 1e-12)


def test_geodesics_match_dijkstra_through_free_cells_on_random_walls():
    """g never enters a blocked cell: Dijkstra's over free cells (no corner cutting), inf across walls and at blocked
    cells, symmetric."""
    rng = np.random.default_rng()
    for _ in range(3):
        nx, ny = rng.integers(4, 9, 2)
        free = rng.random((nx, ny)) > 0.3
        cell = rng.uniform(0.3, 0.8, 2)
        g = all_pairs(free, cell)
        for s in rng.choice(nx * ny, 4, replace=False):
            if not free.reshape(-1)[s]:
                assert np.isinf(g[s]).all()
                continue
            want = dijkstra_free_cells(free, cell, np.unravel_index(s, (nx, ny))).reshape(-1)
            want[~free.reshape(-1)] = np.inf
            assert np.array_equal(np.isinf(g[s]), np.isinf(want))
            np.testing.assert_allclose(g[s][np.isfinite(want)], want[np.isfinite(want)], rtol=1e-12)
        np.testing.assert_array_equal(np.isinf(g), np.isinf(g.T))
        np.testing.assert_allclose(g[np.isfinite(g)], g.T[np.isfinite(g)], rtol=1e-12)


def test_cost_to_go_matches_a_plain_reference_on_random_walls():
    """V on random grids with walls (several components, mass in blocked cells and in components without the robot)
    against the cell-by-cell reference: finite everywhere, each component's mass renormalised, every blocked cell
    above all its free neighbours; all the mass in blocked cells gives V = 0."""
    rng = np.random.default_rng()
    for trial in range(4):
        nx, ny = rng.integers(4, 10, 2)
        free = rng.random((nx, ny)) > 0.35
        free[0, 0] = True
        cell = rng.uniform(0.3, 0.8, 2)
        masses = rng.dirichlet(np.ones(nx * ny) * 0.5).reshape(nx, ny)
        if trial == 3:
            masses = np.where(free, 0.0, masses + 1e-3)  # all mass in blocked cells: nothing to go to
            masses /= masses.sum()
        ctg = CostToGo.from_free(free, [0.0, 0.0], cell)
        belief = GridBelief(np.zeros(2), cell * [nx, ny], (nx, ny), masses)
        v = ctg.values(belief)
        want = reference_cost_to_go(free, cell, masses)
        assert np.isfinite(v).all()
        np.testing.assert_allclose(v, want, rtol=1e-6, atol=1e-9)  # (g kept in float32)
        if trial == 3:
            assert np.all(v == 0.0)
            continue
        for b in map(tuple, np.argwhere(~free)):
            around = [(b[0] + a, b[1] + c) for a, c in product((-1, 0, 1), repeat=2) if (a, c) != (0, 0)]
            assert all(v[b] > v[n] for n in around if 0 <= n[0] < nx and 0 <= n[1] < ny and free[n])


def test_a_partition_is_left_by_its_doorway():
    """A full partition (column 7, rows 0..9 blocked) with a doorway at one end (rows 10, 11), the mass behind it:
    V is the free-space distance round through the doorway, falls at every step of the descent from the far side to
    the goal (which passes the doorway), and rises into the partition from both sides. A blocked factor of 10 (the
    old rule: a wall crossed at 10x its length) would have gone through."""
    cell = np.array([0.5, 0.5])
    free = np.ones((14, 12), bool)
    free[7, :10] = False
    goal = (10, 1)
    masses = np.zeros(free.shape)
    masses[goal] = 1.0
    ctg = CostToGo.from_free(free, [0.0, 0.0], cell)
    v = ctg.values(GridBelief(np.zeros(2), cell * free.shape, free.shape, masses))
    np.testing.assert_allclose(v[free], dijkstra_free_cells(free, cell, goal)[free], rtol=1e-6)
    start = (4, 1)
    through = GridGraph.build(np.where(free, 1.0, 10.0), np.array([[np.hypot(a, b) * 0.5 for b in (-1, 0, 1)] for a in (-1, 0, 1)]))
    assert through.distances(int(np.ravel_multi_index(start, free.shape)))[np.ravel_multi_index(goal, free.shape)] < v[start] - 2.0
    path, c = [start], start
    while c != goal:  # the greedy descent of V over the 8 neighbours
        around = [(c[0] + a, c[1] + b) for a, b in product((-1, 0, 1), repeat=2) if (a, b) != (0, 0)]
        c = min((n for n in around if 0 <= n[0] < 14 and 0 <= n[1] < 12), key=lambda n: v[n])
        assert v[c] < v[path[-1]] and free[c]
        path.append(c)
        assert len(path) < 40
    assert any(i == 7 and j >= 10 for i, j in path)  # through the doorway
    for j in range(10):
        assert v[7, j] > max(v[6, j], v[8, j])
    xs = np.linspace(3.25, 4.25, 5)  # bilinear across the partition (x = 3.75) between its neighbours' centres: rising into it
    row = ctg.at(v, np.stack([xs, np.full_like(xs, 0.75)], -1))
    assert np.all(np.diff(row[:3]) > 0) and np.all(np.diff(row[2:]) < 0)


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
    free = ctg.free.reshape(-1)
    np.testing.assert_allclose(v.reshape(-1)[free], all_pairs(ctg.free, ctg.cell)[free, np.ravel_multi_index(goal, belief.shape)], rtol=1e-6)
    west = v[1, 1]  # x = -1.25, y = -1.25: straight line 2.5 m, round the wall much more
    assert west > 2.5 + 2.0
    # a spread belief averages the distances over the free cells' mass (renormalised), the wall above its sides
    masses = np.random.default_rng().dirichlet(np.ones(belief.masses.size)).reshape(belief.shape)
    belief.masses = masses
    m = np.where(free, masses.reshape(-1), 0.0)
    np.testing.assert_allclose(ctg.values(belief).reshape(-1)[free], (all_pairs(ctg.free, ctg.cell)[free][:, free] @ m[free]) / m.sum(), rtol=1e-6)
    np.testing.assert_allclose(ctg.values(belief), reference_cost_to_go(ctg.free, ctg.cell, masses), rtol=1e-6)
    # bilinear: exact at centres, between the neighbours elsewhere, clamped outside
    vals = ctg.values(belief)
    centres = belief.cell_centres()
    np.testing.assert_allclose(ctg.at(vals, centres), vals.reshape(-1), rtol=1e-12)
    mid = 0.5 * (centres[0] + centres[1])
    np.testing.assert_allclose(ctg.at(vals, mid), 0.5 * (vals[0, 0] + vals[0, 1]), rtol=1e-12)
    np.testing.assert_allclose(ctg.at(vals, [-9.0, -9.0]), vals[0, 0], rtol=1e-12)


def clearance_factors(free: np.ndarray, cells: int, factor: float) -> np.ndarray:
    """factor on a free cell within Euclidean index distance `cells` of a blocked cell, 1 on the others, inf on blocked."""
    blocked = np.argwhere(~free)
    out = np.full(free.shape, np.inf)
    for c in map(tuple, np.argwhere(free)):
        near = len(blocked) and np.min(np.sum((blocked - np.array(c)) ** 2, axis=1)) <= cells * cells
        out[c] = factor if near else 1.0
    return out


def dijkstra_weighted(factors: np.ndarray, cell: float, source: tuple[int, int]) -> np.ndarray:
    """Moves between finite-factor cells, length hypot(a, b) cell times the mean of the two cells' factors, a diagonal only
    where both cells it passes are finite."""
    ok = np.isfinite(factors)

    def move(i, j, a, b):
        if not ok[i + a, j + b] or (a and b and not (ok[i + a, j] and ok[i, j + b])):
            return None
        return float(np.hypot(a, b) * cell * 0.5 * (factors[i, j] + factors[i + a, j + b]))

    return dijkstra_on(factors.shape, source, move)


def test_free_space_grid_goes_round_a_wall():
    """FreeSpaceGrid's distances are Dijkstra's over its free cells with the clearance factor near blocked ones; its path
    descends them from the start's cell through free neighbours, round the wall, to the goal."""
    rng = np.random.default_rng()
    factor = float(rng.uniform(1.5, 4.0))
    grid = FreeSpaceGrid(_Walls(), [-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], cell=0.2, clearance=0.4, clearance_factor=factor)
    start, goal = np.array([-1.2, -1.5]), np.array([1.2, -1.5])
    dist = grid.distances(goal)
    want = dijkstra_weighted(clearance_factors(grid.free, 2, factor), grid.cell, grid.index(goal))
    np.testing.assert_allclose(dist, want, rtol=1e-12)
    assert dist[grid.index(start)] > 2.4 + 2.0  # round the wall (x = 0 for y < 1), not through it
    path = grid.path(start, goal)
    cells = [grid.index(start)] + [grid.index(p) for p in path[:-1]]
    assert all(grid.free[c] for c in cells) and np.array_equal(path[-1], goal) and dist[cells[-1]] == 0.0
    assert np.abs(np.diff(np.array(cells), axis=0)).max() == 1 and np.all(np.diff([dist[c] for c in cells]) < 0)


class _Doorway:
    """Occupancy stand-in: a wall |x| < 0.3 at every height, open only for 0.3 < y < 0.7: a doorway 0.4 m wide that the
    centres of 0.5 m cells from y = -2 (y = 0.25, 0.75) miss."""

    voxel = 0.1

    def occupied(self, points):
        p = np.asarray(points)
        return (np.abs(p[:, 0]) < 0.3) & ~((p[:, 1] > 0.3) & (p[:, 1] < 0.7))


def masses_at_sources(masses: np.ndarray, free: np.ndarray, s: int) -> np.ndarray:
    """Each belief cell's mass on one of its s x s path cells, cell by cell: the free one nearest the belief cell's centre,
    the first in row-major order among equals; nowhere where none is free."""
    out = np.zeros(free.shape)
    for i, j in np.ndindex(masses.shape):
        best = None
        for a, b in np.ndindex(s, s):  # row-major
            if free[i * s + a, j * s + b]:
                d = (a + 0.5 - s / 2) ** 2 + (b + 0.5 - s / 2) ** 2
                if best is None or d < best[0] - 1e-12:
                    best = (d, a, b)
        if best is not None:
            out[i * s + best[1], j * s + best[2]] = masses[i, j]
    return out


def test_cost_to_go_on_path_cells_puts_each_belief_cell_mass_at_its_source():
    """V on a path grid s times finer than the belief (random walls, s = 2, 3, 5) against the cell-by-cell reference on
    the path grid with each belief cell's mass at its source; the subdivision from the config's cell size."""
    rng = np.random.default_rng()
    for s in (2, 3, 5):
        nx, ny = rng.integers(2, 5, 2)
        free = rng.random((nx * s, ny * s)) > 0.3
        free[: s, : s] = False  # one belief cell without a free path cell: its mass is left out
        cell = rng.uniform(0.3, 0.8, 2)
        masses = rng.dirichlet(np.ones(nx * ny) * 0.7).reshape(nx, ny)
        ctg = CostToGo.from_free(free, [0.0, 0.0], cell / s, subdivision=s)
        assert ctg.sources[0] == -1
        v = ctg.values(GridBelief(np.zeros(2), cell * [nx, ny], (nx, ny), masses))
        assert v.shape == free.shape and np.isfinite(v).all()
        np.testing.assert_allclose(v, reference_cost_to_go(free, cell / s, masses_at_sources(masses, free, s)), rtol=1e-6, atol=1e-9)
    assert [to_go_subdivision([0.5, 0.5], c) for c in (0.5, 0.3, 0.25, 0.2, 0.1, 1.0)] == [1, 2, 2, 3, 5, 1]


def test_a_doorway_narrower_than_a_belief_cell_stays_open():
    """A wall with a 0.4 m doorway between the centres of the belief's 0.5 m cells: on the belief's own cells the two
    sides are cut apart; on path cells of 0.25 m V runs through the doorway (the reference on the path grid), and its
    greedy descent from the far side passes the doorway to the goal's cells."""
    belief = GridBelief.uniform([-2.0, -2.0], [2.0, 2.0], 0.5)
    masses = np.zeros(belief.shape)
    masses[6, 1] = 1.0  # x = 1.25, y = -1.25: behind the wall from the west
    belief.masses = masses
    coarse = CostToGo(belief, _Doorway(), (0.5, 1.5))
    west, east = coarse.cell_of([-1.25, -1.25]), coarse.cell_of([1.25, -1.25])
    assert coarse.labels.reshape(coarse.shape)[tuple(west)] != coarse.labels.reshape(coarse.shape)[tuple(east)]
    fine = CostToGo(belief, _Doorway(), (0.5, 1.5), subdivision=2)
    assert fine.shape == (16, 16) and np.allclose(fine.cell, 0.25)
    v = fine.values(belief)
    np.testing.assert_allclose(v, reference_cost_to_go(fine.free, fine.cell, masses_at_sources(masses, fine.free, 2)), rtol=1e-6)
    c = tuple(fine.cell_of([-1.25, -1.25]))
    assert np.hypot(1.0, 1.75) * 2 - 0.5 < v[c] < 6.0  # through the doorway at y = 0.5, not round anything longer
    path = [c]
    while masses[c[0] // 2, c[1] // 2] == 0.0:
        around = [(c[0] + a, c[1] + b) for a, b in product((-1, 0, 1), repeat=2) if (a, b) != (0, 0)]
        c = min((n for n in around if 0 <= n[0] < 16 and 0 <= n[1] < 16), key=lambda n: v[n])
        assert fine.free[c] and v[c] < v[path[-1]]
        path.append(c)
        assert len(path) < 40
    assert any(i in (7, 8) and j in (9, 10) for i, j in path)  # the doorway's cells: x in (-0.3, 0.3) at y = 0.375 and 0.625


def test_cost_to_go_with_a_clearance_weights_moves_near_walls():
    """V with a clearance (moves weighted by the mean factor of their cells: the factor within the clearance of a blocked
    cell, 1 elsewhere) against the cell-by-cell reference with those weights; a corridor one cell wide is still taken."""
    rng = np.random.default_rng()
    for _ in range(3):
        nx, ny = rng.integers(5, 10, 2)
        free = rng.random((nx, ny)) > 0.3
        free[0, 0] = True
        cell, cells, factor = float(rng.uniform(0.1, 0.5)), int(rng.integers(1, 3)), float(rng.uniform(1.5, 4.0))
        masses = rng.dirichlet(np.ones(nx * ny) * 0.5).reshape(nx, ny)
        ctg = CostToGo.from_free(free, [0.0, 0.0], [cell, cell], clearance=cells * cell, clearance_factor=factor)
        v = ctg.values(GridBelief(np.zeros(2), cell * np.array([nx, ny]), (nx, ny), masses))
        want = reference_cost_to_go(free, np.array([cell, cell]), masses, clearance_factors(free, cells, factor))
        np.testing.assert_allclose(v, want, rtol=1e-6, atol=1e-9)
    free = np.zeros((7, 3), bool)
    free[:, 1] = True  # a corridor: every cell beside a wall
    masses = np.zeros((7, 3))
    masses[6, 1] = 1.0
    v = CostToGo.from_free(free, [0.0, 0.0], [0.5, 0.5], clearance=0.5, clearance_factor=3.0).values(GridBelief(np.zeros(2), [3.5, 1.5], (7, 3), masses))
    np.testing.assert_allclose(v[:, 1], 3.0 * 0.5 * np.arange(6, -1, -1), rtol=1e-6)  # 3x its length, not blocked


def test_blocking_several_moves_at_once_equals_blocking_them_one_by_one():
    """block_moves marks every (positions, keep) pair and recomputes g once: the same free cells and V as `block` per
    pair."""
    rng = np.random.default_rng()
    free = rng.random((8, 6)) > 0.2
    masses = rng.dirichlet(np.ones(48)).reshape(8, 6)
    belief = GridBelief(np.zeros(2), np.array([4.0, 3.0]), (8, 6), masses)
    moves = [(rng.uniform([0, 0], [4, 3], (3, 2)), rng.uniform([0, 0], [4, 3])) for _ in range(3)]
    one, each = CostToGo.from_free(free, [0.0, 0.0], 0.5), CostToGo.from_free(free, [0.0, 0.0], 0.5)
    assert one.block_moves(moves) == any([each.block(p, keep=k) for p, k in moves])
    np.testing.assert_array_equal(one.free, each.free)
    np.testing.assert_allclose(one.values(belief), each.values(belief), rtol=1e-6)
