"""Motion models F: s_{t+1} = F(s_t, u_t), state s = (x, y, z, yaw), control u = (vx, vy, vz, omega).

Controls are per step in the body frame (metres and radians per step), and
only one component may be non-zero in a step (the paper's blimp):

    x' = x + cos(yaw) vx - sin(yaw) vy,   y' = y + sin(yaw) vx + cos(yaw) vy,
    z' = z + vz,                           yaw' = wrap(yaw + omega).

A motion model is one small class that owns both forms of its F: `step`, the
NumPy form (the simulated robot, the last mile, rollouts on the host), and
`warp_step`, the same F as a @wp.func (s: wp.vec4, u: wp.vec4) -> wp.vec4
that the MPC's rollout kernel (kernels/mpc.py `rollout_states`) is built
around, or None for a model that has no Warp form (its rollouts then run in
NumPy, by `rollout`). Besides F it gives its `axes` (which components it may
move), per-axis bounds, `sample` and `project`. A ground robot is BlimpModel
with axes (vx, omega); a drone would be one new class that lifts the
one-component rule (`sample`, `project`) and keeps or replaces F.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import warp as wp

from beings_warp.checks import check_number

AXIS_NAMES = ("vx", "vy", "vz", "omega")


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi): (a + pi) mod 2 pi - pi."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@wp.func
def wrap_angle_warp(a: float) -> float:
    """`wrap_angle` in Warp: a - 2 pi floor((a + pi) / 2 pi), into [-pi, pi)."""
    return a - 2.0 * wp.pi * wp.floor((a + wp.pi) / (2.0 * wp.pi))


@wp.func
def blimp_step_warp(s: wp.vec4, u: wp.vec4) -> wp.vec4:
    """The blimp's F (`BlimpModel.step`) in Warp: x' = x + cos(yaw) vx - sin(yaw) vy, y' = y + sin(yaw) vx +
    cos(yaw) vy, z' = z + vz, yaw' = wrap(yaw + omega)."""
    c = wp.cos(s[3])
    sn = wp.sin(s[3])
    return wp.vec4(s[0] + c * u[0] - sn * u[1], s[1] + sn * u[0] + c * u[1], s[2] + u[2], wrap_angle_warp(s[3] + u[3]))


@dataclass(frozen=True)
class BlimpModel:
    """The paper's blimp: one of vx, vy, vz, omega per step, each within its bound.

    `warp_step` is the Warp form of `step` (the same F). A subclass that replaces `step` or `rollout` without
    naming its own `warp_step` has none (None): it is rolled out in NumPy by its own step, never by the blimp's
    Warp F.
    """

    max_translation: float = 0.5  # metres per step along vx, vy, vz
    max_rotation: float = math.radians(45.0)  # radians per step
    axes: tuple[int, ...] = (0, 1, 2, 3)  # components this robot can move
    warp_step: ClassVar[wp.Function | None] = blimp_step_warp  # F in Warp (s, u) -> s', or None: rollouts in NumPy

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if ("step" in vars(cls) or "rollout" in vars(cls)) and "warp_step" not in vars(cls):
            cls.warp_step = None  # a new NumPy F without its Warp form: the inherited Warp F would be another F

    def __post_init__(self) -> None:
        check_number(type(self).__name__, "max_translation", self.max_translation, 0.0, open_low=True)
        check_number(type(self).__name__, "max_rotation", self.max_rotation, 0.0, open_low=True)
        if not self.axes or any(a not in (0, 1, 2, 3) for a in self.axes):
            raise ValueError(f"motion axes must be a non-empty subset of 0..3 (vx vy vz omega), got {self.axes}")

    @property
    def bounds(self) -> np.ndarray:
        """Per-component bound (4,); 0 for components the robot cannot move."""
        b = np.array([self.max_translation] * 3 + [self.max_rotation])
        mask = np.zeros(4, dtype=bool)
        mask[list(self.axes)] = True
        return np.where(mask, b, 0.0)

    def project(self, controls: np.ndarray) -> np.ndarray:
        """The nearest admissible controls: keep the component largest relative to its bound, clip it."""
        u = np.asarray(controls, dtype=np.float64)
        b = self.bounds
        rel = np.abs(u) / np.where(b > 0, b, np.inf)
        keep = np.argmax(rel, axis=-1)
        out = np.zeros_like(u)
        idx = np.indices(keep.shape)
        val = np.take_along_axis(u, keep[..., None], axis=-1)[..., 0]
        out[(*idx, keep)] = np.clip(val, -b[keep], b[keep])
        return out

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Random admissible controls (*shape, 4): a uniformly chosen axis, a uniform value within its bound."""
        axes = np.asarray(self.axes)
        which = axes[rng.integers(0, len(axes), size=shape)]
        val = rng.uniform(-1.0, 1.0, size=shape) * self.bounds[which]
        u = np.zeros((*shape, 4))
        np.put_along_axis(u, which[..., None], val[..., None], axis=-1)
        return u

    def step(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """F(s, u) for states (..., 4) and controls (..., 4), in NumPy (its Warp form: `warp_step`)."""
        s = np.asarray(states, dtype=np.float64)
        u = np.asarray(controls, dtype=np.float64)
        c, sn = np.cos(s[..., 3]), np.sin(s[..., 3])
        out = np.empty(np.broadcast_shapes(s.shape, u.shape))
        out[..., 0] = s[..., 0] + c * u[..., 0] - sn * u[..., 1]
        out[..., 1] = s[..., 1] + sn * u[..., 0] + c * u[..., 1]
        out[..., 2] = s[..., 2] + u[..., 2]
        out[..., 3] = wrap_angle(s[..., 3] + u[..., 3])
        return out

    def rollout(self, state: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """States s_1..s_K (N, K, 4) of control sequences (N, K, 4) from one state (4,): s_{t+1} = F(s_t, u_t)."""
        u = np.asarray(controls, dtype=np.float64)
        out = np.empty(u.shape)
        s = np.broadcast_to(np.asarray(state, dtype=np.float64), u[:, 0].shape)
        for k in range(u.shape[1]):  # K is small (5..10); the N rollouts advance together
            s = self.step(s, u[:, k])
            out[:, k] = s
        return out

    @staticmethod
    def distance(controls: np.ndarray) -> np.ndarray:
        """Distance moved by each control (translation norm; turning in place moves 0 m)."""
        return np.linalg.norm(np.asarray(controls)[..., :3], axis=-1)


@dataclass(frozen=True)
class GroundRobotModel(BlimpModel):
    """A ground robot: forward motion and turning only (vy = vz = 0); the blimp's F in both forms."""

    axes: tuple[int, ...] = (0, 3)
