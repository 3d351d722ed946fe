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

Motion: free_space.py's waypoint follower on an 8-connected grid path (0.2 m
cells) through the planner's occupancy (from the splats, as BEINGS uses).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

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
