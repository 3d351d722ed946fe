"""The last mile: once D(I_g, I) < epsilon, descend D of rendered views to its local minimum.

The search stage stops at D < epsilon, which the weight-free VLAD reaches a
metre or more short of the goal pose (D falls slowly near it). The paper's
"last-mile stage begins" there; ours is a greedy descent in the rendered
domain, where the camera gap (blur, noise, exposure) does not bias D:

    u* = argmin_{u in U_prim} D(I_g, render(F(s, u))) + lambda |u|_translation,   U_prim = {+-b_a, +-b_a / 2, ...} per axis a,

applied while that score is below D(render(s)) - margin, the move is free
in the planner's occupancy, and fewer than `max_steps` steps were taken; then
the robot has arrived. Comparing rendered with rendered keeps the stop rule
independent of how far the real camera is from the splats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.checks import check_int, check_number
from beings_warp.navigation.similarity import dissimilarity


@dataclass(frozen=True)
class LastMileConfig:
    enabled: bool = True  # False: stop as soon as D < epsilon (the search stage's rule alone)
    max_steps: int = 12  # at most this many descent steps
    margin: float = 0.005  # move only if the best candidate lowers rendered D by more than this
    metre_price: float = 0.1  # lambda: D a move must gain per metre translated (turns are free, as in C)
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25)  # candidate step sizes, as fractions of the motion bounds

    def __post_init__(self) -> None:
        check_int("LastMileConfig", "max_steps", self.max_steps, 0)
        check_number("LastMileConfig", "margin", self.margin, 0.0)
        check_number("LastMileConfig", "metre_price", self.metre_price, 0.0)
        if not self.fractions or any(not 0.0 < f <= 1.0 for f in self.fractions):
            raise ValueError(f"LastMileConfig.fractions must be in (0, 1], got {self.fractions}")


class LastMile:
    """Greedy descent of rendered D over motion primitives; `step(state)` -> control, or None when arrived."""

    def __init__(self, renderer, extractor, occupancy, motion, goal_descriptor, search_lo, search_hi, config: LastMileConfig = LastMileConfig()):
        self.renderer, self.extractor, self.occupancy, self.motion = renderer, extractor, occupancy, motion
        self.goal_descriptor = goal_descriptor
        self.search_lo, self.search_hi = np.asarray(search_lo, float), np.asarray(search_hi, float)
        self.config = config
        self.steps = 0
        self.last_candidates: np.ndarray | None = None  # (C, 4) states tried in the last step
        self.last_dissimilarity: np.ndarray | None = None  # (C + 1,) rendered D: current pose first

    def primitives(self) -> np.ndarray:
        b = self.motion.bounds
        prims = []
        for a in self.motion.axes:
            for f in self.config.fractions:
                for sgn in (1.0, -1.0):
                    u = np.zeros(4)
                    u[a] = sgn * f * b[a]
                    prims.append(u)
        return np.array(prims)

    def _free(self, start: np.ndarray, ends: np.ndarray, checks: int = 4) -> np.ndarray:
        """(C,) bool: each move start -> ends[c] stays inside the search bounds and out of the occupancy."""
        inside = np.all((ends[:, :3] >= self.search_lo) & (ends[:, :3] <= self.search_hi), axis=1)
        t = np.arange(1, checks + 1)[None, :, None] / checks
        pts = start[None, None, :3] + (ends[:, None, :3] - start[None, None, :3]) * t  # (C, checks, 3)
        hit = self.occupancy.occupied(pts.reshape(-1, 3)).reshape(len(ends), checks).any(axis=1)
        return inside & ~hit

    def step(self, state) -> np.ndarray | None:
        """The next control of the descent from `state`, or None: arrived (no free candidate lowers D)."""
        state = np.asarray(state, dtype=np.float64)
        if self.steps >= self.config.max_steps:
            return None
        prims = self.primitives()
        ends = self.motion.rollout(state, prims[:, None, :])[:, 0]
        poses = np.concatenate([state[None], ends], axis=0)
        dis = dissimilarity(self.goal_descriptor, self.extractor.describe(self.renderer.render(poses).rgb)).numpy().astype(np.float64)
        self.last_candidates, self.last_dissimilarity = ends, dis
        free = self._free(state, ends)
        if not free.any():
            return None
        cand = np.where(free, dis[1:] + self.config.metre_price * np.linalg.norm(prims[:, :3], axis=1), np.inf)
        best = int(np.argmin(cand))
        if not cand[best] < dis[0] - self.config.margin:
            return None
        self.steps += 1
        return prims[best].copy()
