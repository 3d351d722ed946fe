"""Pinhole camera and the pose conventions of DESIGN.md."""

import math

import numpy as np
import pytest

from beings_warp import (
    Camera,
    as_view_matrices,
    camera_from_world,
    look_at,
    world_from_camera,
)
from beings_warp.render.camera import invert_rigid


def _project(camera, view, point):
    p = view[:3, :3] @ np.asarray(point, float) + view[:3, 3]
    return camera.fx * p[0] / p[2] + camera.cx, camera.fy * p[1] / p[2] + camera.cy, p[2]


def test_from_fov():
    cam = Camera.from_fov(64, 48, 90.0)
    assert cam.fx == pytest.approx(32.0) and cam.fy == pytest.approx(32.0)
    assert (cam.cx, cam.cy) == (32.0, 24.0)
    assert cam.fov_x_deg == pytest.approx(90.0)
    half = cam.scaled(32, 24)
    assert half.fx == pytest.approx(16.0) and half.cx == pytest.approx(16.0)


@pytest.mark.parametrize("bad", [dict(width=0), dict(height=-1), dict(fx=0.0), dict(cx=float("nan"))])
def test_bad_intrinsics(bad):
    args = dict(width=10, height=10, fx=5.0, fy=5.0, cx=5.0, cy=5.0) | bad
    with pytest.raises(ValueError):
        Camera(**args)
    with pytest.raises(ValueError, match="fov_deg"):
        Camera.from_fov(10, 10, 180.0)


def test_yaw_zero_looks_along_x_with_opencv_axes():
    cam = Camera.from_fov(64, 48, 90.0)
    view = camera_from_world([1.0, 2.0, 0.5, 0.0])[0]
    u, v, z = _project(cam, view, [3.0, 2.0, 0.5])  # straight ahead
    assert (u, v, z) == pytest.approx((32.0, 24.0, 2.0))
    u, v, _ = _project(cam, view, [3.0, 2.5, 0.5])  # +y is to the left
    assert u < 32.0
    u, v, _ = _project(cam, view, [3.0, 2.0, 1.0])  # +z is up: smaller row index
    assert v < 24.0


def test_yaw_rotates_about_z():
    view = camera_from_world([0.0, 0.0, 0.0, math.pi / 2])[0]
    p = view[:3, :3] @ [0.0, 1.0, 0.0] + view[:3, 3]
    assert p == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)


def test_world_from_camera_is_the_inverse_and_right_handed():
    rng = np.random.default_rng()
    poses = rng.normal(size=(5, 4))
    wfc = world_from_camera(poses)
    np.testing.assert_allclose(wfc @ camera_from_world(poses), np.tile(np.eye(4), (5, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(wfc[:, :3, :3]), 1.0)
    np.testing.assert_allclose(wfc[:, :3, 3], poses[:, :3])
    np.testing.assert_allclose(invert_rigid(invert_rigid(wfc)), wfc, atol=1e-12)


def test_look_at_matches_the_yaw_pose():
    m = look_at([0, 0, 1], [1, 1, 1])
    np.testing.assert_allclose(m, world_from_camera([0, 0, 1, math.pi / 4])[0], atol=1e-12)


def test_as_view_matrices_by_rank():
    poses = np.random.default_rng().normal(size=(4, 4))  # four poses, not one matrix
    mats = as_view_matrices(poses)
    assert mats.shape == (4, 4, 4)
    np.testing.assert_array_equal(as_view_matrices(mats), mats)
    assert as_view_matrices([0, 0, 0, 0]).shape == (1, 4, 4)
    with pytest.raises(ValueError, match="not rigid"):
        as_view_matrices(np.diag([1.0, 2.0, 1.0, 1.0])[None])
    with pytest.raises(ValueError, match="shape"):
        as_view_matrices(np.zeros((2, 3, 3)))


def test_the_framing_view_sees_the_whole_box():
    """framing_view: every corner of the box projects inside the image, in front of the camera, for boxes and
    cameras of several shapes; robust_box leaves out a far floater."""
    from beings_warp.render.camera import framing_view, robust_box

    rng = np.random.default_rng()
    for cam in (Camera.from_fov(64, 48, 90.0), Camera.from_fov(40, 80, 60.0)):
        for _ in range(5):
            lo = rng.uniform(-20, 20, 3)
            hi = lo + rng.uniform(0.05, 8.0, 3)
            view = invert_rigid(framing_view(lo, hi, cam))
            for corner in np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), -1).reshape(-1, 3):
                u, v, z = _project(cam, view, corner)
                assert z > 0.2 and 0 <= u <= cam.width and 0 <= v <= cam.height
    points = np.concatenate([rng.uniform(0, 1, (500, 3)), [[500.0, 0.0, 0.0]]])
    lo, hi = robust_box(points)
    assert hi[0] < 1.0 and lo[0] >= 0.0
