"""The last mile: once D(I_g, I) < epsilon, find where the goal view was taken in the rendered domain and go there.

The search stage stops at D < epsilon, which the weight-free VLAD reaches up
to a metre short of the goal pose (D falls slowly near it). The paper's
"last-mile stage begins" there; ours works in the rendered domain, where the
camera gap (blur, noise, exposure) does not bias the comparison of the goal
image with a view. Two searches (`search`):

- "localise" (default): estimate the goal pose g^ = argmin_x E(I_g, render(x)) near the robot by CEM
  (goal_pose.py), drive to it one control axis at a time, estimate again from there with a narrower spread
  (`refine`), `rounds` estimates in all; arrived once the robot stands within `tolerance` of the last estimate
  (metres in x-y, half of them in height, radians in yaw) or an estimate lies within it.
- "descent": greedy motion primitives,

      u* = argmin_{u in U_prim} E(I_g, render(F(s, u))) + lambda |u|_translation,   U_prim = {+-b_a, +-b_a / 2, ...} per axis a,

  applied while that score is below E(I_g, render(s)) - margin and the move is free; where no primitive pays,
  U_prim is halved (a compass search's contraction) up to `contractions` times; then arrived.

Either way at most `max_steps` moves, each free in the planner's occupancy and inside the search box.

E is the objective: "photometric" (default) the blurred ZNCC P of photometric.py, whose basin around the goal
pose is smooth over half a metre and a few tenths of a radian; "descriptor" the search stage's D itself, flat and
bumpy there (local minima within 0.2 m of the goal, plateaus 0.1 rad off its heading). D of the view where the
robot stops is kept for the arrival check (`last_dissimilarity[0]`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from beings_warp.checks import check_int, check_number
from beings_warp.navigation.goal_pose import GoalPoseConfig, estimate_goal_pose
from beings_warp.navigation.motion import wrap_angle
from beings_warp.navigation.photometric import dissimilarity_to_normalised, normalised_blur
from beings_warp.navigation.similarity import dissimilarity
from beings_warp.scene.occupancy import free_in_box

OBJECTIVES = ("photometric", "descriptor")
SEARCHES = ("localise", "descent")
# The descent's (margin, lambda, contractions) for each objective where the config leaves them None: D's set on the
# dev split (no contraction: D's bumps stop it anyway); P's scaled to its range (P falls about 0.1 a metre in the
# last metre, D about 0.2), its contractions down to 1/8 of the primitives (1.6 cm and 1.4 degrees at the smallest)
DESCENT_DEFAULTS = {"descriptor": (0.005, 0.1, 0), "photometric": (0.0005, 0.01, 3)}


@dataclass(frozen=True)
class LastMileConfig:
    enabled: bool = True  # False: stop as soon as D < epsilon (the search stage's rule alone)
    max_steps: int = 12  # at most this many moves
    search: str = "localise"  # "localise" (estimate the goal pose, drive there) or "descent" (greedy primitives)
    objective: str = "photometric"  # E: "photometric" (blurred ZNCC, photometric.py) or "descriptor" (D)
    blur: float = 1.0 / 64.0  # the photometric objective's sigma, a fraction of the view's width (1 pixel at 64)
    # localise
    goal_pose: GoalPoseConfig = field(default_factory=GoalPoseConfig)  # the first estimate's CEM
    rounds: int = 1  # estimates in all: the first, then refinements from where the robot drove to
    refine: float = 0.3  # a refinement's CEM spread, a fraction of the first's
    tolerance: tuple[float, float] = (0.06, 0.06)  # (m, rad): an estimate this close to the robot is reached
    # descent
    margin: float | None = None  # move only if the best candidate lowers E by more than this (None: the objective's)
    metre_price: float | None = None  # lambda: E a move must gain per metre translated (turns are free, as in C)
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25)  # candidate step sizes, as fractions of the motion bounds
    contractions: int | None = None  # halvings of the step sizes where none pays, before arrival (None: the objective's)

    def __post_init__(self) -> None:
        check_int("LastMileConfig", "max_steps", self.max_steps, 0)
        if self.search not in SEARCHES:
            raise ValueError(f"LastMileConfig.search must be one of {', '.join(SEARCHES)}, got {self.search!r}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"LastMileConfig.objective must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        check_number("LastMileConfig", "blur", self.blur, 0.0)
        check_int("LastMileConfig", "rounds", self.rounds, 1)
        check_number("LastMileConfig", "refine", self.refine, 0.0, open_low=True)
        if not isinstance(self.goal_pose, GoalPoseConfig):
            raise ValueError(f"LastMileConfig.goal_pose must be a GoalPoseConfig, got {self.goal_pose!r}")
        if not isinstance(self.tolerance, (tuple, list)) or len(self.tolerance) != 2:
            raise ValueError(f"LastMileConfig.tolerance must be (metres, radians), got {self.tolerance!r}")
        for v in self.tolerance:
            check_number("LastMileConfig", "tolerance", v, 0.0, open_low=True)
        if self.margin is not None:
            check_number("LastMileConfig", "margin", self.margin, 0.0)
        if self.metre_price is not None:
            check_number("LastMileConfig", "metre_price", self.metre_price, 0.0)
        if self.contractions is not None:
            check_int("LastMileConfig", "contractions", self.contractions, 0)
        if (not isinstance(self.fractions, (tuple, list)) or not self.fractions
                or any(not isinstance(f, (int, float)) or not 0.0 < f <= 1.0 for f in self.fractions)):
            raise ValueError(f"LastMileConfig.fractions must be in (0, 1], got {self.fractions}")

    @property
    def step_margin(self) -> float:
        return DESCENT_DEFAULTS[self.objective][0] if self.margin is None else self.margin

    @property
    def price(self) -> float:
        return DESCENT_DEFAULTS[self.objective][1] if self.metre_price is None else self.metre_price

    @property
    def halvings(self) -> int:
        return DESCENT_DEFAULTS[self.objective][2] if self.contractions is None else self.contractions


class LastMile:
    """The last mile's controller: `step(state)` -> the next control, or None when arrived.

    `goal_image` (H, W, 3) in [0, 1], at any size of the view's aspect: the photometric objective's I_g (resized
    to the renderer's camera); the descriptor objective needs only `goal_descriptor`. `seed`: the CEM's draws."""

    def __init__(self, renderer, extractor, occupancy, motion, goal_descriptor, search_lo, search_hi, config: LastMileConfig = LastMileConfig(),
                 goal_image: np.ndarray | None = None, seed: int = 0):
        self.renderer, self.extractor, self.occupancy, self.motion = renderer, extractor, occupancy, motion
        self.goal_descriptor = goal_descriptor
        self.search_lo, self.search_hi = np.asarray(search_lo, float), np.asarray(search_hi, float)
        self.config = config
        self.goal_view: np.ndarray | None = None
        if config.objective == "photometric":
            if goal_image is None:
                raise ValueError("LastMile: the photometric objective needs the goal image (goal_image=...)")
            goal = np.asarray(goal_image)
            if goal.ndim != 3 or goal.shape[2] != 3 or not np.all(np.isfinite(goal)):
                raise ValueError(f"LastMile: goal_image must be a finite RGB image (H, W, 3), got shape {goal.shape}")
            self.goal_view = view_sized(goal, renderer.camera.width, renderer.camera.height)
            self._goal_normalised = normalised_blur(self.goal_view[None], self._sigma)[0]  # g~_g, once
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.steps = 0
        self.scale = 1.0  # descent: the primitives' size now, a fraction of `fractions` (halved by each contraction)
        self.rounds = 0  # localise: estimates made in this descent
        self.target: np.ndarray | None = None  # localise: the estimate the robot drives to
        self.last_candidates: np.ndarray | None = None  # (C, 4) poses rendered in the last step
        self.last_dissimilarity: np.ndarray | None = None  # rendered D: the current pose first
        self.last_objective: np.ndarray | None = None  # rendered E: the current pose first

    def restart(self) -> None:
        """A new last mile: no move taken, the primitives at full size, no estimate."""
        self.steps, self.scale, self.rounds, self.target = 0, 1.0, 0, None

    def step(self, state) -> np.ndarray | None:
        """The next control from `state`, or None: arrived."""
        state = np.asarray(state, dtype=np.float64)
        if self.steps >= self.config.max_steps:
            return self._arrive(state)
        u = self._localise_step(state) if self.config.search == "localise" else self._descent_step(state)
        if u is None:
            return None
        self.steps += 1
        return u

    # -- E of rendered views ---------------------------------------------------------------------------------

    @property
    def _sigma(self) -> float:
        """The photometric blur in pixels of the renderer's camera."""
        return self.config.blur * self.renderer.camera.width

    def _render_scores(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(D, E) of the views rendered at `poses` (P, 4)."""
        rgb = self.renderer.render(poses).rgb
        dis = dissimilarity(self.goal_descriptor, self.extractor.describe(rgb)).numpy().astype(np.float64)
        if self.goal_view is None:
            return dis, dis
        return dis, dissimilarity_to_normalised(self._goal_normalised, rgb.numpy(), self._sigma)

    def _render_objective(self, poses: np.ndarray) -> np.ndarray:
        """E alone of the views rendered at `poses` (P, 4): the CEM's cost, with no descriptor where E is P."""
        if self.goal_view is None:
            return self._render_scores(poses)[1]
        return dissimilarity_to_normalised(self._goal_normalised, self.renderer.render(poses).rgb.numpy(), self._sigma)

    def _admissible(self, poses: np.ndarray) -> np.ndarray:
        """(P,) bool: the pose lies inside the search box and out of the occupancy."""
        return free_in_box(poses, self.occupancy.occupied, self.search_lo, self.search_hi)

    def _free(self, start: np.ndarray, ends: np.ndarray, checks: int = 4) -> np.ndarray:
        """(C,) bool: each move start -> ends[c] ends inside the search box and its `checks` points along the way
        (the end among them) are out of the occupancy."""
        t = np.arange(1, checks + 1)[None, :, None] / checks
        pts = start[None, None, :3] + (ends[:, None, :3] - start[None, None, :3]) * t  # (C, checks, 3)
        hit = self.occupancy.occupied(pts.reshape(-1, 3)).reshape(len(ends), checks).any(axis=1)
        return self._admissible(ends) & ~hit

    def _arrive(self, state: np.ndarray) -> None:
        """Arrived at `state`: its rendered D (and E) kept for the arrival check."""
        if self.last_dissimilarity is None or self.last_candidates is None or not np.array_equal(self.last_candidates[0], state):
            dis, obj = self._render_scores(state[None])
            self.last_candidates, self.last_dissimilarity, self.last_objective = state[None].copy(), dis, obj
        return None

    # -- localise ---------------------------------------------------------------------------------------------

    def _localise_step(self, state: np.ndarray) -> np.ndarray | None:
        cfg = self.config
        while True:
            if self.target is None:
                if self.rounds >= cfg.rounds:
                    return self._arrive(state)
                target = self.estimate(state, cfg.goal_pose if self.rounds == 0 else cfg.goal_pose.scaled(cfg.refine))
                self.rounds += 1
                if pose_gap_within(target, state, cfg.tolerance):  # the estimate is where the robot stands
                    return self._arrive(state)
                self.target = target
            u = drive_toward(state, self.target, self.motion, cfg.tolerance)
            if u is None:  # at the estimate: estimate again from here
                self.target = None
                continue
            end = self.motion.rollout(state, u[None, None])[:, 0]
            if not self._free(state, end)[0]:  # the way to the estimate crosses the map's obstacles: stay, arrived
                self.target, self.rounds = None, cfg.rounds
                return self._arrive(state)
            return u

    def estimate(self, state: np.ndarray, config: GoalPoseConfig) -> np.ndarray:
        """g^: the least-E admissible pose CEM finds around `state` (the robot's reachable components only)."""
        pose, _, tried = estimate_goal_pose(self._admissible_objective, state, config, self.rng, self._movable())
        self.last_candidates, self.last_dissimilarity, self.last_objective = tried, None, None
        return pose

    def least_objective_near(self, pose: np.ndarray) -> float:
        """min E over the admissible poses the goal-pose CEM tries around `pose` (the first estimate's spread), with
        draws of its own (the same for every call), rendered only: the last mile's state and draws are untouched."""
        rng = np.random.default_rng((self.seed, 1))
        _, e, _ = estimate_goal_pose(self._admissible_objective, np.asarray(pose, dtype=np.float64), self.config.goal_pose, rng, self._movable())
        return float(e)

    def _admissible_objective(self, poses: np.ndarray) -> np.ndarray:
        """E of the views at `poses` (P, 4), inf where the pose is outside the search box or in the occupancy."""
        ok = self._admissible(poses)
        e = np.full(len(poses), np.inf)
        if ok.any():
            e[ok] = self._render_objective(poses[ok])
        return e

    def _movable(self) -> np.ndarray:
        """(4,) bool: the pose components (x, y, z, yaw) the robot can change."""
        axes = self.motion.axes
        return np.array([0 in axes or 1 in axes, 0 in axes or 1 in axes, 2 in axes, 3 in axes])

    # -- descent ----------------------------------------------------------------------------------------------

    def primitives(self) -> np.ndarray:
        """The descent's candidate controls at the current scale: +-f b_a for each axis a and fraction f."""
        b = self.motion.bounds * self.scale
        prims = []
        for a in self.motion.axes:
            for f in self.config.fractions:
                for sgn in (1.0, -1.0):
                    u = np.zeros(4)
                    u[a] = sgn * f * b[a]
                    prims.append(u)
        return np.array(prims)

    def _descent_step(self, state: np.ndarray) -> np.ndarray | None:
        while True:
            u = self._best_primitive(state)
            if u is not None:
                return u
            if self.scale <= 0.5 ** self.config.halvings:
                return None
            self.scale *= 0.5

    def _best_primitive(self, state: np.ndarray) -> np.ndarray | None:
        """The primitive (at the current scale) of least priced E, where it pays by the margin; else None."""
        prims = self.primitives()
        ends = self.motion.rollout(state, prims[:, None, :])[:, 0]
        poses = np.concatenate([state[None], ends], axis=0)
        dis, objective = self._render_scores(poses)
        self.last_candidates, self.last_dissimilarity, self.last_objective = poses, dis, objective
        free = self._free(state, ends)
        if not free.any():
            return None
        cand = np.where(free, objective[1:] + self.config.price * np.linalg.norm(prims[:, :3], axis=1), np.inf)
        best = int(np.argmin(cand))
        if not cand[best] < objective[0] - self.config.step_margin:
            return None
        return prims[best].copy()


def pose_gap_within(a: np.ndarray, b: np.ndarray, tolerance: tuple[float, float]) -> bool:
    """Whether poses a and b (4,) lie within (metres, radians) of each other."""
    return bool(np.linalg.norm(np.asarray(a[:3]) - np.asarray(b[:3])) <= tolerance[0] and abs(wrap_angle(a[3] - b[3])) <= tolerance[1])


def drive_toward(state: np.ndarray, target: np.ndarray, motion, tolerance: tuple[float, float]) -> np.ndarray | None:
    """One admissible control (one axis, within its bound) that brings `state` toward `target` along the straight
    line; None once within `tolerance` (metres in x-y, half of it in z, radians in yaw: a move smaller than that
    would chase the actuation's own slip). Path cost counts metres, not turns, so the robot turns until one of the
    directions it can translate in (forward, back, and sideways where it has vy) points at the target's x-y (to
    within half the tolerance at its end), the one needing the least turn, then moves along it (a robot with vy
    closes a gap under twice the tolerance along its body axes, without turning); then closes the height gap, then
    turns to the target's heading."""
    state, target = np.asarray(state, dtype=np.float64), np.asarray(target, dtype=np.float64)
    b = motion.bounds
    gap = target[:3] - state[:3]
    dist = float(np.hypot(gap[0], gap[1]))
    if dist > tolerance[0] and b[0] > 0:
        bearing = float(np.arctan2(gap[1], gap[0]))
        directions = [(0, 1.0, 0.0), (0, -1.0, np.pi)] + ([(1, 1.0, np.pi / 2.0), (1, -1.0, -np.pi / 2.0)] if b[1] > 0 else [])
        turns = [wrap_angle(bearing - offset - state[3]) for _, _, offset in directions]
        k = int(np.argmin(np.abs(turns)))
        axis, sign, _ = directions[k]
        near = dist <= 2.0 * tolerance[0] and b[1] > 0  # a short gap a sideways robot closes along its body axes
        if abs(turns[k]) > np.arctan2(tolerance[0] / 2.0, dist) and b[3] > 0 and not near:  # off the line by over half the tolerance
            return motion.project(np.array([0.0, 0.0, 0.0, turns[k]]))
        u = np.zeros(4)
        u[axis] = sign * dist * np.cos(turns[k])
        if abs(u[axis]) > 1e-6:  # (a robot that cannot turn may have no axis along the gap: then height and heading)
            return motion.project(u)
    if abs(gap[2]) > tolerance[0] / 2.0 and b[2] > 0:
        return motion.project(np.array([0.0, 0.0, gap[2], 0.0]))
    turn = wrap_angle(target[3] - state[3])
    if abs(turn) > tolerance[1] and b[3] > 0:
        return motion.project(np.array([0.0, 0.0, 0.0, turn]))
    return None


def view_sized(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """An RGB image (H, W, 3) as float32 at (height, width) (area-averaged when it shrinks)."""
    import cv2

    img = np.asarray(image, dtype=np.float32)
    if img.shape[:2] == (height, width):
        return img
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA if img.shape[1] > width else cv2.INTER_LINEAR)
