"""Exploration strategies of the paper's baselines, with the navigator's interface (BEINGS, Sec. V-A).

Every strategy has `step(image, pose, depth=None) -> control`, `reached`, `history` and `stage` like `Navigator`,
and all share its perception: D(I_g, I) of the observation with the same VLAD. The stop rule: D < epsilon ends the
search; then the rendered last mile (last_mile.py) where the strategy was given one (`last_mile=True`: only a prior that
has the 3DGS can render it), else the episode ends there. They differ in where they go next:

- `Directly`: to the prior's best guess of the goal pose, then turn to its heading, and stop there. The paper's
  (no grid): turn toward the guess and drive straight at it, with no path planning: an obstacle on the line is
  met every step (the simulator blocks the move and charges the collision). With a FreeSpaceGrid (the "+planner"
  rows): along a free-space path through the map.
- `FrontierBased`: the paper's (an `ObservedGrid`, built from the robot's own depth): the frontier cell (free, next
  to unknown) of highest prior probability, the nearest first among near-equals (score P / (1 + path length));
  one it has reached without resolving is not chosen again. With a FreeSpaceGrid: the unexplored belief cell of
  that score, cells within `view_range` in the camera's field of view counting as explored.
- `Stubborn`: the four corners of a square around the prior's guess, growing by `growth` each lap, looking around
  (a full turn) at every corner; corners the grid cannot reach are skipped.
- `Uniformly`: exploration goals drawn uniformly over the grid's usable cells, a new one after reaching it or after
  `timeout` steps (or, on an observed grid, once it is found blocked).

Motion: free_space.py's waypoint follower on the grid's shortest paths (8-connected, no corner cutting): the
observed grid's (`wants_depth`: the simulator passes the robot's depth image) or the map's FreeSpaceGrid.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from beings_warp.baselines.observed_grid import ObservedGrid
from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.free_space import FreeSpaceGrid, WaypointFollower
from beings_warp.navigation.last_mile import LastMile
from beings_warp.navigation.motion import wrap_angle


@dataclass
class StrategyStep:
    dissimilarity: float
    reached: bool
    target: np.ndarray | None  # the waypoint being driven to
    seconds: float
    stage: str = "search"
    control: np.ndarray | None = None
    plan: None = None  # strategies have no rollouts (kept for the viewers' sake)


def straight_control(pose: np.ndarray, target: np.ndarray, bounds: np.ndarray, final_yaw: float | None = None, tolerance: float = 0.25,
                     yaw_tolerance: float = 0.2) -> np.ndarray | None:
    """One control straight at target (no path planning): beyond `tolerance` (m), turn by the bearing error
    e = wrap(atan2(dy, dx) - yaw) clipped to the yaw bound while |e| > yaw_tolerance, else forward by
    min(bound, distance); within it, turn to final_yaw the same way; None once there (and turned)."""
    u = np.zeros(4)
    offset = np.asarray(target[:2], float) - pose[:2]
    dist = float(np.linalg.norm(offset))
    if dist <= tolerance:
        if final_yaw is None:
            return None
        err = float(wrap_angle(final_yaw - pose[3]))
        if abs(err) <= yaw_tolerance:
            return None
        u[3] = np.clip(err, -bounds[3], bounds[3])
        return u
    err = float(wrap_angle(np.arctan2(offset[1], offset[0]) - pose[3]))
    if abs(err) > yaw_tolerance:
        u[3] = np.clip(err, -bounds[3], bounds[3])
    else:
        u[0] = min(bounds[0], dist)
    return u


class Strategy:
    """Shared perception and stop rule; subclasses choose `next_control`. `grid`: an ObservedGrid (updated from the
    depth image each step), the map's FreeSpaceGrid, or None (Directly's straight line)."""

    name = "strategy"

    def __init__(self, perception, prior, grid: ObservedGrid | FreeSpaceGrid | None, belief: GridBelief, config, seed: int = 0,
                 last_mile: bool = True) -> None:
        self.perception = perception  # a Navigator-like object: dissimilarity(image), renderer, extractor, camera, ...
        self.prior, self.grid, self.belief, self.config = prior, grid, belief, config
        self.follower = None if grid is None else WaypointFollower(grid, perception.motion)
        self.rng = np.random.default_rng(seed)
        self.last_mile = None
        if last_mile and config.last_mile.enabled:
            self.last_mile = LastMile(
                perception.renderer, perception.extractor, perception.occupancy, perception.motion, perception.goal_descriptor,
                perception.search_lo, perception.search_hi, config.last_mile, goal_image=perception.goal_image, seed=seed,
            )
        self.stage = "search"
        self.reached = False
        self.history: list[StrategyStep] = []
        self.target: np.ndarray | None = None

    @property
    def wants_depth(self) -> bool:
        """Whether step needs the robot's depth image (it explores an observed grid)."""
        return isinstance(self.grid, ObservedGrid)

    def next_control(self, pose: np.ndarray) -> np.ndarray | None:
        raise NotImplementedError

    def turn(self) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, self.perception.motion.bounds[3]])

    def step(self, image, pose, depth=None) -> np.ndarray:
        """One control from the robot's image and pose (and its depth image, (H, W) camera depth in metres at the
        camera's size, for a strategy that `wants_depth`); zero once reached."""
        t0 = time.perf_counter()
        pose = np.asarray(pose, dtype=np.float64)
        if self.wants_depth:
            if depth is None:
                raise ValueError(f"{self.name}: explores the occupancy grid the robot observes and needs its depth image: step(image, pose, depth)")
            self.grid.update(depth, pose, self.perception.camera)
        d = self.perception.dissimilarity(image)
        if self.stage == "search" and d < self.config.epsilon:
            self.stage = "last_mile" if self.last_mile is not None else "reached"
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
    """To the prior's best guess, then turn to its heading; arrival there ends the episode. Without a grid: straight
    at it (`straight_control`), no path planning and no replanning around what it meets; with one: along its path."""

    name = "Directly"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.goal = self.prior.estimate().pose

    def next_control(self, pose):
        self.target = self.goal
        if self.follower is None:
            return straight_control(pose, self.goal, self.perception.motion.bounds, final_yaw=float(self.goal[3]))
        return self.follower.control(pose, self.goal, final_yaw=float(self.goal[3]))


class FrontierBased(Strategy):
    """The frontier (observed grid) or unexplored belief cell (FreeSpaceGrid) with the highest P / (1 + path length)."""

    name = "FB"
    view_range = 2.5  # FreeSpaceGrid: cells within this range in the field of view count as explored
    fov = np.radians(90.0)
    min_distance = 0.5  # observed grid: frontiers closer than this (path length, m) are not targets

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.p = self.prior.cell_probabilities(self.belief)
        self.centres = self.belief.cell_centres()[:, :2].reshape(*self.belief.shape, 2)
        self.explored = np.zeros(self.belief.shape, bool)
        if self.wants_depth:
            g = self.grid
            self.p_grid = self.p.ravel()[self.belief.cell_index(g.centres.reshape(-1, 2))].reshape(g.shape)  # P of the belief cell
            self.visited = np.zeros(g.shape, bool)  # frontiers reached that stayed frontiers

    def next_control(self, pose):
        return self._frontier_control(pose) if self.wants_depth else self._explored_control(pose)

    # -------------------------------------------------------- observed grid
    def _frontier_target(self, pose) -> np.ndarray | None:
        """The frontier cell of highest P / (1 + L), L its path length; None where no frontier is reachable."""
        g = self.grid
        dist = g.distances(pose)
        cand = g.frontiers() & ~self.visited & np.isfinite(dist) & (dist >= self.min_distance)
        if not cand.any():
            return None
        score = np.where(cand, self.p_grid / (1.0 + dist), -np.inf)
        ij = np.unravel_index(int(np.argmax(score)), score.shape)
        return np.append(g.centres[ij], 0.0)

    def _frontier_control(self, pose):
        g = self.grid
        for _ in range(3):
            if self.target is not None:
                ij = g.index(self.target)
                if not g.frontiers()[ij] or self.visited[ij] or not np.isfinite(g.distances(pose)[ij]):
                    self.target = None  # resolved, or found blocked: the next frontier
            if self.target is None:
                self.target = self._frontier_target(pose)
                if self.target is None:
                    return self.turn()  # no frontier left to reach: look around
            u = self.follower.control(pose, self.target)
            if u is not None:
                return u
            self.visited[g.index(self.target)] = True  # reached and still a frontier: not again
            self.target = None
        return self.turn()

    # ------------------------------------------------------- FreeSpaceGrid
    def _mark(self, pose):
        d = self.centres - pose[:2]
        r = np.linalg.norm(d, axis=-1)
        ang = np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - pose[3]))
        self.explored |= (r <= self.view_range) & ((ang <= self.fov / 2) | (r < 0.5 * self.belief.cell_size[0]))

    def _explored_control(self, pose):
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
        return self.turn()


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
        lo, hi = self.perception.search_lo[:2] + 0.3, self.perception.search_hi[:2] - 0.3
        return np.clip(self.centre + h * np.array([sx, sy]), lo, hi)

    def _advance(self):
        self.corner = (self.corner + 1) % 4
        self.lap += self.corner == 0
        self.turned = 0.0

    def _unreachable(self, pose, target) -> bool:
        ij = self.grid.index(target)
        return not self.grid.free[ij] or (self.wants_depth and not np.isfinite(self.grid.distances(pose)[ij]))

    def next_control(self, pose):
        b = self.perception.motion.bounds
        for _ in range(8):
            self.target = np.append(self._corner(), 0.0)
            u = self.follower.control(pose, self.target, tolerance=0.3)
            if u is not None and self._unreachable(pose, self.target):
                self._advance()  # a corner inside an obstacle (or cut off from the robot): skip it
                continue
            if u is not None:
                return u
            if self.turned < 2 * np.pi - 1e-6:
                self.turned += b[3]
                return np.array([0.0, 0.0, 0.0, b[3]])
            self._advance()
        return self.turn()


class Uniformly(Strategy):
    """Exploration goals uniform over the grid's usable cells; a new one on arrival or after `timeout` steps."""

    name = "Uniformly"
    timeout = 10

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.since = 0

    def _draw(self, pose) -> np.ndarray | None:
        usable = self.grid.free
        if self.wants_depth:  # the observed grid: free or unknown cells of the search box the robot can reach
            usable = usable & self.grid.inside & np.isfinite(self.grid.distances(pose))
        cells = np.argwhere(usable)
        if not len(cells):
            return None
        ij = cells[self.rng.integers(len(cells))]
        return np.append(self.grid.centres[tuple(ij)], 0.0)

    def next_control(self, pose):
        for _ in range(4):
            if self.target is not None and self.wants_depth and not self.grid.free[self.grid.index(self.target)]:
                self.target = None  # its cell turned out blocked
            if self.target is None or self.since >= self.timeout:
                self.target, self.since = self._draw(pose), 0
                if self.target is None:
                    return self.turn()
            u = self.follower.control(pose, self.target)
            if u is not None:
                self.since += 1
                return u
            self.target = None
        return self.turn()


STRATEGIES = {cls.name: cls for cls in (Directly, FrontierBased, Stubborn, Uniformly)}
