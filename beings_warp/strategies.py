"""Exploration strategies of the paper's baselines, with the navigator's interface (BEINGS, Sec. V-A).

Every strategy has `step(image, pose) -> control`, `reached`, `history` and
`stage` like `Navigator`, and all share its perception: D(I_g, I) of the
observation with the same VLAD, stop at D < epsilon (then the same last-mile
descent). They differ in where they go next:

- `Directly`: go to the prior's best guess of the goal pose along a
  free-space path, turn to its heading, and stop there.
- `FrontierBased`: go to the unexplored cell of highest prior probability,
  the nearest first among near-equals (score P / (1 + distance)); cells within
  `view_range` in the camera's field of view count as explored.
- `Stubborn`: the four corners of a square around the prior's guess, growing
  by `growth` each lap, looking around (a full turn) at every corner.
- `Uniformly`: exploration goals drawn uniformly over free space, a new one
  after reaching it or after `timeout` steps.

Motion: a waypoint follower on an 8-connected grid path (0.2 m cells, the
shortest paths of grid_paths.py) through the planner's occupancy (from the
splats, as BEINGS uses): turn toward the next path point (at most the yaw
bound), else move forward (at most the forward bound), one control axis per
step as the blimp needs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .belief import GridBelief
from .grid_paths import GridGraph
from .last_mile import LastMile
from .motion import wrap_angle


@dataclass
class StrategyStep:
    dissimilarity: float
    reached: bool
    target: np.ndarray | None  # the waypoint being driven to
    seconds: float
    stage: str = "search"
    control: np.ndarray | None = None
    plan: None = None  # strategies have no rollouts (kept for the viewers' sake)


class FreeSpaceGrid:
    """8-connected shortest paths over the x-y grid of free columns at the robot's height band: free cells only,
    a move by (a, b) cells `cell` * sqrt(a^2 + b^2) metres long, no corner cutting (grid_paths.GridGraph)."""

    def __init__(self, occupancy, lo, hi, cell: float = 0.2, z_range: tuple[float, float] = (0.8, 1.4), inflate: int = 1) -> None:
        self.lo = np.asarray(lo[:2], float)
        self.cell = cell
        self.shape = tuple(int(n) for n in np.maximum(1, np.round((np.asarray(hi[:2]) - self.lo) / cell)))
        xs = self.lo[0] + (np.arange(self.shape[0]) + 0.5) * cell
        ys = self.lo[1] + (np.arange(self.shape[1]) + 0.5) * cell
        zs = np.linspace(z_range[0], z_range[1], 4)
        gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
        occ = occupancy.occupied(np.stack([gx, gy, gz], -1).reshape(-1, 3)).reshape(*self.shape, len(zs))
        blocked = occ.any(axis=2)
        for _ in range(inflate):  # keep one cell of clearance beyond the occupancy's robot radius
            grown = blocked.copy()
            grown[1:] |= blocked[:-1]
            grown[:-1] |= blocked[1:]
            grown[:, 1:] |= blocked[:, :-1]
            grown[:, :-1] |= blocked[:, 1:]
            blocked = grown
        self.free = ~blocked
        self.centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)
        step_lengths = np.array([[cell * np.hypot(a, b) for b in (-1, 0, 1)] for a in (-1, 0, 1)])
        self.graph = GridGraph.build(np.where(self.free, 1.0, np.inf), step_lengths, corner_cutting=False)
        self._distances: dict[tuple[int, int], np.ndarray] = {}  # the last few sources' distances

    def index(self, p) -> tuple[int, int]:
        ij = np.floor((np.asarray(p[:2], float) - self.lo) / self.cell).astype(int)
        return tuple(np.clip(ij, 0, np.array(self.shape) - 1))

    def nearest_free(self, ij: tuple[int, int]) -> tuple[int, int]:
        if self.free[ij]:
            return ij
        cand = np.argwhere(self.free)
        return tuple(cand[np.argmin(np.sum((cand - np.array(ij)) ** 2, 1))])

    def distances(self, source) -> np.ndarray:
        """Path length (m) from `source` (x, y) to every cell; inf where unreachable (the last few kept)."""
        start = self.nearest_free(self.index(source))
        cache = self._distances
        if start in cache:
            return cache[start]
        dist = self.graph.distances(int(np.ravel_multi_index(start, self.shape))).reshape(self.shape)
        if len(cache) >= 16:
            cache.pop(next(iter(cache)))
        cache[start] = dist
        return dist

    def line_free(self, a, b) -> bool:
        """Every grid cell the straight segment a -> b passes (sampled at a quarter cell) is free."""
        a, b = np.asarray(a[:2], float), np.asarray(b[:2], float)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.25 * self.cell))) + 1)
        return all(self.free[self.index(a + (b - a) * t)] for t in np.linspace(0.0, 1.0, n)[1:])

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


class Strategy:
    """Shared perception and stop rule; subclasses choose `next_target`."""

    name = "strategy"

    def __init__(self, perception, prior, grid: FreeSpaceGrid, belief: GridBelief, config, seed: int = 0) -> None:
        self.perception = perception  # a Navigator-like object: dissimilarity(image), renderer, extractor, ...
        self.prior, self.grid, self.belief, self.config = prior, grid, belief, config
        self.follower = WaypointFollower(grid, perception.motion)
        self.rng = np.random.default_rng(seed)
        self.last_mile = LastMile(
            perception.renderer, perception.extractor, perception.occupancy, perception.motion, perception.goal_descriptor,
            perception.search_lo, perception.search_hi, config.last_mile,
        )
        self.stage = "search"
        self.reached = False
        self.history: list[StrategyStep] = []
        self.target: np.ndarray | None = None

    def next_control(self, pose: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def step(self, image, pose) -> np.ndarray:
        t0 = time.perf_counter()
        pose = np.asarray(pose, dtype=np.float64)
        d = self.perception.dissimilarity(image)
        if self.stage == "search" and d < self.config.epsilon:
            self.stage = "last_mile" if self.config.last_mile.enabled else "reached"
        u = None
        if self.stage == "last_mile":
            u = self.last_mile.step(pose)
            if u is None:
                self.stage = "reached"
        if self.stage == "search":
            u = self.next_control(pose)
            if u is None:
                self.stage = "reached"
        if self.stage == "reached":
            self.reached, u = True, np.zeros(4)
        self.history.append(StrategyStep(d, self.reached, self.target, time.perf_counter() - t0, self.stage, u))
        return u


class Directly(Strategy):
    """Straight to the prior's best guess, then turn to its heading; arrival there ends the episode."""

    name = "Directly"

    def next_control(self, pose):
        est = self.prior.estimate().pose
        self.target = est
        return self.follower.control(pose, est, final_yaw=float(est[3]))


class FrontierBased(Strategy):
    """The unexplored cell with the highest P / (1 + path length); cells seen within view_range are explored."""

    name = "FB"
    view_range = 2.5
    fov = np.radians(90.0)

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.p = self.prior.cell_probabilities(self.belief)
        self.explored = np.zeros(self.belief.shape, bool)
        self.centres = self.belief.cell_centres()[:, :2].reshape(*self.belief.shape, 2)

    def _mark(self, pose):
        d = self.centres - pose[:2]
        r = np.linalg.norm(d, axis=-1)
        ang = np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - pose[3]))
        self.explored |= (r <= self.view_range) & ((ang <= self.fov / 2) | (r < 0.5 * self.belief.cell_size[0]))

    def next_control(self, pose):
        self._mark(pose)
        for _ in range(3):
            if self.target is None or self.explored[tuple(np.unravel_index(self.belief.cell_index(self.target[:2]), self.belief.shape))]:
                dist = self.grid.distances(pose)
                lengths = np.array([dist[self.grid.index(c)] for c in self.centres.reshape(-1, 2)]).reshape(self.belief.shape)
                score = np.where(~self.explored & np.isfinite(lengths), self.p / (1.0 + lengths), -np.inf)
                if not np.isfinite(score).any():
                    self.explored[:] = False  # all seen: start over
                    continue
                ij = np.unravel_index(int(np.argmax(score)), score.shape)
                self.target = np.append(self.centres[ij], 0.0)
            u = self.follower.control(pose, self.target)
            if u is not None:
                return u
            # arrived: look around, then the next frontier
            self.explored[np.unravel_index(self.belief.cell_index(self.target[:2]), self.belief.shape)] = True
            self.target = None
        return np.array([0.0, 0.0, 0.0, self.perception.motion.bounds[3]])


class Stubborn(Strategy):
    """Corners of a square around the prior's guess, growing by `growth` m per lap; a full turn at each corner."""

    name = "Stubborn"
    start_half = 0.5
    growth = 0.5

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.centre = self.prior.estimate().pose[:2]
        self.corner, self.lap, self.turned = 0, 0, 0.0

    def _corner(self) -> np.ndarray:
        h = self.start_half + self.growth * self.lap
        sx, sy = [(1, 1), (-1, 1), (-1, -1), (1, -1)][self.corner]
        lo, hi = self.grid.lo + 0.3, self.grid.lo + np.array(self.grid.shape) * self.grid.cell - 0.3
        return np.clip(self.centre + h * np.array([sx, sy]), lo, hi)

    def _advance(self):
        self.corner = (self.corner + 1) % 4
        self.lap += self.corner == 0
        self.turned = 0.0

    def next_control(self, pose):
        b = self.perception.motion.bounds
        for _ in range(8):
            self.target = np.append(self._corner(), 0.0)
            u = self.follower.control(pose, self.target, tolerance=0.3)
            if u is not None and not self.grid.free[self.grid.index(self.target)]:
                self._advance()  # a corner inside an obstacle: skip it
                continue
            if u is not None:
                return u
            if self.turned < 2 * np.pi - 1e-6:
                self.turned += b[3]
                return np.array([0.0, 0.0, 0.0, b[3]])
            self._advance()
        return np.array([0.0, 0.0, 0.0, b[3]])


class Uniformly(Strategy):
    """Exploration goals uniform over free space; a new one on arrival or after `timeout` steps."""

    name = "Uniformly"
    timeout = 10

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.since = 0

    def _draw(self) -> np.ndarray:
        cells = np.argwhere(self.grid.free)
        ij = cells[self.rng.integers(len(cells))]
        return np.append(self.grid.centres[tuple(ij)], 0.0)

    def next_control(self, pose):
        for _ in range(4):
            if self.target is None or self.since >= self.timeout:
                self.target, self.since = self._draw(), 0
            u = self.follower.control(pose, self.target)
            if u is not None:
                self.since += 1
                return u
            self.target = None
        return np.array([0.0, 0.0, 0.0, self.perception.motion.bounds[3]])


STRATEGIES = {cls.name: cls for cls in (Directly, FrontierBased, Stubborn, Uniformly)}
