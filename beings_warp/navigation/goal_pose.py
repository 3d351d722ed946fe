"""Where the goal photo was taken, near the robot: the pose of least rendered E, found by the cross-entropy method.

Near the goal a pose's lateral offset and a turn change the view alike (a valley of E along their sum), which a
descent one control axis at a time crosses in many small steps and often stops in. CEM samples whole poses
x = s + dx from a Gaussian N(mu, Sigma) (mu = 0 and Sigma = diag(spread^2) at first), keeps the `elites` of least E,
and refits the Gaussian to them (its full covariance follows the valley):

    mu' = mean of the elites,   Sigma' = covariance of the elites + diag(floor^2),

for `iterations` rounds of `population` poses, the mean itself among each round's poses; the least-E pose seen is
the estimate. Poses outside the search box or in occupied space score +inf.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from beings_warp.checks import check_int, check_number
from beings_warp.navigation.motion import wrap_angle


@dataclass(frozen=True)
class GoalPoseConfig:
    population: int = 128  # poses rendered a round
    elites: int = 12  # the least-E poses the Gaussian is refitted to
    iterations: int = 10  # rounds
    spread: tuple[float, float, float, float] = (0.4, 0.4, 0.1, 0.3)  # first std of dx: x, y, z (m), yaw (rad)
    floor: tuple[float, float, float, float] = (0.01, 0.01, 0.005, 0.01)  # std whose square is added to the refit: no collapse

    def __post_init__(self) -> None:
        check_int("GoalPoseConfig", "population", self.population, 2)
        check_int("GoalPoseConfig", "elites", self.elites, 2)
        check_int("GoalPoseConfig", "iterations", self.iterations, 1)
        if self.elites > self.population:
            raise ValueError(f"GoalPoseConfig.elites ({self.elites}) must not exceed population ({self.population})")
        for name in ("spread", "floor"):
            values = getattr(self, name)
            if not isinstance(values, (tuple, list)) or len(values) != 4:
                raise ValueError(f"GoalPoseConfig.{name} must hold 4 values (x, y, z, yaw), got {values}")
            for v in values:
                check_number("GoalPoseConfig", name, v, 0.0)

    def scaled(self, factor: float) -> "GoalPoseConfig":
        """The same search with its first spread times `factor` (a refinement around an estimate)."""
        from dataclasses import replace

        return replace(self, spread=tuple(factor * s for s in self.spread))


def refit_gaussian(elites: np.ndarray, floor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mu', Sigma') of the elite offsets (E, 4): their mean, their covariance plus diag(floor^2)."""
    mu = elites.mean(axis=0)
    centred = elites - mu
    sigma = centred.T @ centred / max(len(elites) - 1, 1) + np.diag(np.square(floor))
    return mu, sigma


def estimate_goal_pose(cost: Callable[[np.ndarray], np.ndarray], state: np.ndarray, config: GoalPoseConfig, rng: np.random.Generator,
                       movable: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """(pose, E, poses tried): the least-E pose CEM finds around `state` (4,). cost(poses (P, 4)) -> (P,) E, +inf
    where a pose may not be taken. `movable` (4,) bool: the components that may differ from `state` (default all)."""
    state = np.asarray(state, dtype=np.float64)
    mask = np.ones(4, dtype=bool) if movable is None else np.asarray(movable, dtype=bool)
    spread = np.where(mask, config.spread, 0.0)
    floor = np.where(mask, config.floor, 0.0)
    mu, sigma = np.zeros(4), np.diag(np.square(spread))
    best, best_cost = state.copy(), np.inf
    tried = []
    for _ in range(config.iterations):
        dx = rng.multivariate_normal(mu, sigma, size=config.population, method="eigh")
        dx[0] = mu
        dx[:, ~mask] = 0.0
        poses = state + dx
        poses[:, 3] = wrap_angle(poses[:, 3])
        e = np.asarray(cost(poses), dtype=np.float64)
        tried.append(poses)
        order = np.argsort(e, kind="stable")
        if e[order[0]] < best_cost:
            best, best_cost = poses[order[0]].copy(), float(e[order[0]])
        finite = order[np.isfinite(e[order])][: config.elites]
        if len(finite) < 2:  # too few admissible poses to refit: sample the same Gaussian again
            continue
        mu, sigma = refit_gaussian(dx[finite], floor)
    return best, best_cost, np.concatenate(tried)
