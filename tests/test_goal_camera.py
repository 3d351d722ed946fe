"""The goal image taken by another camera than the robot's (issue 40, "trials that vary"): its target points, the
segmenter's view, the episode and the sweep's checks."""

import math

import numpy as np
import pytest

import beings_warp.baselines.methods as methods
from beings_warp.evaluation import catalog
from beings_warp.evaluation.evaluate import SweepConfig, check_sweep
from beings_warp.evaluation.sim import CameraGap, check_goal_camera, run_episode
from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import NavigatorConfig
from beings_warp.navigation.similarity import VladConfig
from beings_warp.render.camera import Camera, world_from_camera

COARSE = 0.2


@pytest.fixture(scope="module")
def field():
    return catalog.load("test-field", spacing=COARSE)


def test_a_narrower_goal_camera_sees_the_middle_of_the_robots_view(field):
    """The target points through a goal camera of horizontal fov f lie, seen from the goal pose by the robot's camera
    (fov F), within the middle tan(f / 2) / tan(F / 2) of its width and height (a pinhole's projection), all in view;
    the robot's own camera as the goal camera gives the default target points."""
    rng = np.random.default_rng()
    robot = field.camera
    same = field.ground_truth("medium", robot)
    np.testing.assert_array_equal(same._targets, field.ground_truth("medium")._targets)
    fov = float(rng.uniform(40.0, 80.0))
    goal_cam = Camera.from_fov(robot.width // 2, robot.height // 2, fov)
    truth = field.ground_truth("medium", goal_cam)
    assert truth.goal_view is goal_cam and truth.camera is robot
    goal = np.array(field.task("medium").goal)
    wfc = world_from_camera(goal)[0]
    pc = (truth._targets - wfc[:3, 3]) @ wfc[:3, :3]
    u = robot.fx * pc[:, 0] / pc[:, 2] + robot.cx
    v = robot.fy * pc[:, 1] / pc[:, 2] + robot.cy
    share = math.tan(math.radians(fov) / 2) / math.tan(math.radians(robot.fov_x_deg) / 2)
    assert np.all(np.abs(u - robot.cx) <= share * robot.width / 2 + 1e-6)
    assert np.all(np.abs(v - robot.cy) <= share * robot.height / 2 + 1e-6)
    assert truth.view_overlap(goal[None])[0] == pytest.approx(1.0)
    # the segmenter sees the goal image through its camera: a narrower view's label fractions, summing to at most 1
    wide, narrow = methods.segment_goal(field.ground_truth("medium"), goal), methods.segment_goal(truth, goal)
    assert set(narrow) <= set(wide) and sum(narrow.values()) == pytest.approx(1.0, abs=1e-9) and narrow != wide


def test_an_episode_takes_the_goal_image_with_the_goal_camera_and_refuses_a_wider_one(field, one_device):
    robot = field.camera
    goal_cam = Camera.from_fov(robot.width // 2, robot.height // 2, 70.0)
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=2), vlad=VladConfig(fit_views=32))
    rec = run_episode(field, "easy", config, device=one_device, seed=0, max_steps=1, camera_gap=CameraGap(), goal_camera=goal_cam)
    assert rec.goal_camera == [robot.width // 2, robot.height // 2, pytest.approx(70.0)]
    want = field.ground_truth("easy", goal_cam).goal_in_view(np.array(rec.poses[-1])[None])[0]
    assert rec.success == bool(want)
    image = field.goal_image("easy", device=one_device, camera=goal_cam)
    assert image.shape == (robot.height // 2, robot.width // 2, 3)
    for bad in (Camera.from_fov(robot.width, robot.height, 100.0), Camera.from_fov(robot.width, robot.width, 60.0)):
        with pytest.raises(ValueError, match="goal camera"):
            check_goal_camera(bad, robot)
        with pytest.raises(ValueError, match="goal camera"):
            run_episode(field, "easy", config, device=one_device, max_steps=1, goal_camera=bad)


def test_the_sweep_checks_the_goal_camera_before_it_runs():
    for bad in ((4, 3, 60.0), (64, 48, 200.0), (64, 48, float("nan"))):
        with pytest.raises(ValueError, match="goal_camera"):
            SweepConfig(methods=["Random"], goal_camera=bad)
    with pytest.raises(ValueError, match="goal camera 64x48, fov 120.0"):
        check_sweep(SweepConfig(methods=["Random"], tasks=["easy"], trials=1, goal_camera=(64, 48, 120.0)))
    check_sweep(SweepConfig(methods=["Random"], tasks=["easy"], trials=1, goal_camera=(64, 48, 60.0)))


def test_a_sweep_with_a_goal_camera_resumes_on_its_rows(tmp_path):
    """A row records the goal camera as JSON gives it back (a list); the same sweep resumes on it, another refuses."""
    import json
    from dataclasses import replace

    from beings_warp.evaluation.evaluate import EPISODES_FILE, SETTINGS_KEY, check_resumable, sweep_settings

    cfg = SweepConfig(methods=["Random"], tasks=["easy"], trials=2, goal_camera=(64, 48, 60.0))
    out = tmp_path / "eval"
    out.mkdir()
    row = {"method": "Random", "task": "easy", "seed": 0, "success": False, "steps": 3, "spc": 0.0, "navigation_error": 1.0,
           "collisions": 0, SETTINGS_KEY: sweep_settings(cfg, True)}
    (out / EPISODES_FILE).write_text(json.dumps(row) + "\n")
    check_resumable(cfg, out, True)
    with pytest.raises(ValueError, match="goal_camera"):
        check_resumable(replace(cfg, goal_camera=(64, 48, 50.0)), out, True)


def test_the_semantic_prior_casts_the_goal_cameras_view_cone(field, monkeypatch):
    """The semantic prior scores the cells by cones of the goal image's field of view, its label fractions from that
    camera's segmentation."""
    from beings_warp.navigation.belief import GridBelief

    seen = []
    real = methods.SemanticPrior
    monkeypatch.setattr(methods, "SemanticPrior", lambda fractions, *args, fov, **kw: seen.append((fractions, fov)) or real(fractions, *args, fov=fov, **kw))
    m = field.manifest
    goal_cam = Camera.from_fov(field.camera.width // 2, field.camera.height // 2, 55.0)
    occ = field.occupancy("easy", 0.25, 0.1, device="cpu")
    belief = GridBelief.uniform(m.search_min, m.search_max, 0.5, 2, 8)
    methods.semantic_prior(field, "easy", occ, m.search_min, m.search_max, belief, goal_cam)
    methods.semantic_prior(field, "easy", occ, m.search_min, m.search_max, belief)
    (narrow, fov), (wide, default_fov) = seen
    assert fov == pytest.approx(math.radians(55.0)) and default_fov == pytest.approx(math.radians(field.camera.fov_x_deg))
    assert narrow == methods.segment_goal(field.ground_truth("easy", goal_cam), field.task("easy").goal) and narrow != wide
