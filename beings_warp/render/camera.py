"""Pinhole camera and pose conventions.

World: right-handed, metres, z up. A pose is (x, y, z, yaw): the body at
(x, y, z), yaw about +z, yaw 0 looking along +x. The camera is the body
(the paper's choice) with OpenCV axes: x right, y down, z forward, so for yaw
psi the camera axes in world frame are

    x_c = (sin psi, -cos psi, 0),  y_c = (0, 0, -1),  z_c = (cos psi, sin psi, 0).

A pixel (u, v) = (fx X/Z + cx, fy Y/Z + cy); pixel (i, j) has its centre at
(u, v) = (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# The most pixels a camera may have: one view's rgb (H W 3 floats) within Warp's 2^31 - 1 elements a device array.
MAX_CAMERA_PIXELS = (2**31 - 1) // 3


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"Camera.{name} must be a positive integer, got {v!r}")
        if int(self.width) * int(self.height) > MAX_CAMERA_PIXELS:
            raise ValueError(f"Camera: {self.width}x{self.height} is {int(self.width) * int(self.height):,} pixels, more than the "
                             f"{MAX_CAMERA_PIXELS:,} one view's rgb may hold (Warp's 2^31 - 1 elements an array)")
        for name in ("fx", "fy", "cx", "cy"):
            v = getattr(self, name)
            if not math.isfinite(float(v)):
                raise ValueError(f"Camera.{name} must be finite, got {v!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"Camera focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float = 90.0) -> "Camera":
        """Square pixels, principal point at the image centre, horizontal field of view fov_deg."""
        if not 0.0 < fov_deg < 180.0:
            raise ValueError(f"Camera.from_fov: fov_deg must lie in (0, 180), got {fov_deg}")
        f = 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)
        return cls(int(width), int(height), f, f, width / 2.0, height / 2.0)

    def scaled(self, width: int, height: int) -> "Camera":
        """The same optics at another resolution."""
        sx, sy = width / self.width, height / self.height
        return Camera(int(width), int(height), self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    @property
    def fov_x_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.width / self.fx))

    def intrinsics(self) -> np.ndarray:
        """K (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def frustum_limits(camera: Camera) -> tuple[float, float, float, float]:
    """(x+, x-, y+, y-): the tangents to which the EWA Jacobian's mean direction t_x/t_z, t_y/t_z is clamped: the image
    edge's tangent plus 0.3 tan(fov/2), tan(fov_x/2) = W / (2 f_x), i.e. (W - c_x)/f_x + 0.3 tan(fov_x/2) and
    c_x/f_x + 0.3 tan(fov_x/2) (likewise in y). gsplat's form of the Inria code's 1.3 tan(fov/2), which it equals for a
    centred principal point."""
    tan_x, tan_y = 0.5 * camera.width / camera.fx, 0.5 * camera.height / camera.fy
    return ((camera.width - camera.cx) / camera.fx + 0.3 * tan_x, camera.cx / camera.fx + 0.3 * tan_x,
            (camera.height - camera.cy) / camera.fy + 0.3 * tan_y, camera.cy / camera.fy + 0.3 * tan_y)


def as_poses(poses) -> np.ndarray:
    """Validate (x, y, z, yaw) poses, (4,) or (V, 4), into float64 (V, 4)."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 4:
        raise ValueError(f"poses must have shape (4,) or (V, 4) as (x, y, z, yaw), got {np.shape(poses)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"poses must be finite, got NaN or infinity at rows {np.argwhere(~np.isfinite(p).all(1)).ravel().tolist()}")
    return p


def world_from_camera(poses) -> np.ndarray:
    """(V, 4) poses (x, y, z, yaw) -> (V, 4, 4) world-from-camera matrices (OpenCV camera axes)."""
    p = as_poses(poses)
    c, s = np.cos(p[:, 3]), np.sin(p[:, 3])
    m = np.zeros((p.shape[0], 4, 4))
    m[:, 0, 0], m[:, 1, 0] = s, -c  # camera x (right)
    m[:, 2, 1] = -1.0  # camera y (down)
    m[:, 0, 2], m[:, 1, 2] = c, s  # camera z (forward)
    m[:, :3, 3] = p[:, :3]
    m[:, 3, 3] = 1.0
    return m


def invert_rigid(m: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): [R t] -> [R^T, -R^T t]."""
    m = np.asarray(m, dtype=np.float64)
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def camera_from_world(poses) -> np.ndarray:
    """(V, 4) poses -> (V, 4, 4) camera-from-world (view) matrices."""
    return invert_rigid(world_from_camera(poses))


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World-from-camera (4, 4) of a camera at `eye` looking at `target` (OpenCV axes) for 6-DoF callers."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-12:
        raise ValueError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def as_view_matrices(poses_or_matrices) -> np.ndarray:
    """Poses (4,) or (V, 4), or camera-from-world matrices (V, 4, 4) -> (V, 4, 4) float64.

    The rank decides: a 2-D array is always a batch of poses (so 4 poses are
    never mistaken for one matrix); pass one matrix as (1, 4, 4). Matrices
    must be rigid (orthonormal rotation, bottom row 0 0 0 1).
    """
    a = np.asarray(poses_or_matrices, dtype=np.float64)
    if a.ndim in (1, 2):
        return camera_from_world(a)
    if a.ndim != 3 or a.shape[1:] != (4, 4):
        raise ValueError(f"expected poses (V, 4) or camera-from-world matrices (V, 4, 4), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("camera-from-world matrices contain NaN or infinity")
    r = a[:, :3, :3]
    err = np.abs(np.einsum("vji,vjk->vik", r, r) - np.eye(3)).max(axis=(1, 2))
    err = np.maximum(err, np.abs(a[:, 3] - [0, 0, 0, 1]).max(axis=1))
    if (err > 1e-4).any():
        bad = int(np.argmax(err))
        raise ValueError(f"camera-from-world matrix {bad} is not rigid (error {err[bad]:.3g} against an orthonormal [R t; 0 0 0 1])")
    return a


def framing_distance(radius: float, camera: Camera) -> float:
    """How far from a ball's centre a camera must stand for the ball of `radius` to fit its narrower field of
    view: d = R / sin(min(fov_x, fov_y) / 2)."""
    half = min(math.atan(0.5 * camera.width / camera.fx), math.atan(0.5 * camera.height / camera.fy))
    return float(radius) / math.sin(half)


def robust_box(points: np.ndarray, share: float = 0.98) -> tuple[np.ndarray, np.ndarray]:
    """The box holding the central `share` of the points on every axis (quantiles (1 - share) / 2 and (1 + share)
    / 2): a capture's far background splats and floaters do not stretch it."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    q = (1.0 - share) / 2.0
    return np.quantile(p, q, axis=0), np.quantile(p, 1.0 - q, axis=0)


def look_at_upright(eye, target) -> np.ndarray:
    """`look_at` with z up, or y up where the view is vertical (a top-down view)."""
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    d = target - eye
    vertical = np.linalg.norm(d[:2]) < 1e-6 * max(np.linalg.norm(d), 1e-12)
    return look_at(eye, target, up=(0.0, 1.0, 0.0) if vertical else (0.0, 0.0, 1.0))


def framing_view(lo, hi, camera: Camera, azimuth_deg: float = -135.0, elevation_deg: float = 30.0) -> np.ndarray:
    """World-from-camera (4, 4) of a camera that sees the whole box [lo, hi]: looking at its centre c from
    c + d (cos el cos az, cos el sin az, sin el), d = `framing_distance` of the box's half diagonal (at least
    0.1 m); by default from the -x, -y side, 30 degrees above."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre, radius = (lo + hi) / 2.0, max(0.5 * float(np.linalg.norm(hi - lo)), 0.1)
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return look_at_upright(centre + framing_distance(radius, camera) * direction, centre)
