"""The map is not the world (map_changes.py), actuation noise (sim.ActuationNoise) and the sweep's trial options."""

import numpy as np
import pytest

from beings_warp.evaluation import catalog
from beings_warp.evaluation.evaluate import SweepConfig
from beings_warp.evaluation.map_changes import KINDS, MapChanges, draw_changes, map_scene, only_kinds, world_field
from beings_warp.evaluation.sim import ActuationNoise, SimulatedRobot, run_episode
from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import NavigatorConfig

COARSE = 0.2


@pytest.fixture(scope="module")
def field():
    return catalog.load("test-field", spacing=COARSE)


def test_changes_are_drawn_per_seed_and_the_world_and_map_differ_as_described(field):
    seed = int(np.random.default_rng().integers(1000))
    a, b = draw_changes(field, "hard", seed), draw_changes(field, "hard", seed)
    assert a == b and not a.empty
    assert draw_changes(field, "hard", seed + 1) != a
    world = world_field(field, "hard", a)
    truth = world.ground_truth("hard")
    t = world.task("hard")
    assert not truth.collides(np.array([t.start[:3], t.goal[:3]])).any()
    assert np.isfinite(truth.shortest_path().length)
    (moved_id, x, y), = a.moved
    boxes = {b.id: b for b in world.manifest.task_boxes("hard")}
    assert moved_id not in boxes and boxes[f"{moved_id}-moved"].centre == (x, y)
    (ax, ay), = a.added
    assert any(b.centre == (ax, ay) and b.size == (0.5, 0.5, 1.5) for b in boxes.values())
    assert truth.collides(np.array([[ax, ay, 1.0]]))[0]  # the world's ground truth holds the added obstacle
    # the map: the task's splats less the missing rectangle, plus the floaters
    scene = map_scene(field, "hard", a)
    full = field.splats("hard").scene
    x0, y0, x1, y1 = a.missing[0]
    inside = lambda m: (m[:, 0] >= x0) & (m[:, 0] <= x1) & (m[:, 1] >= y0) & (m[:, 1] <= y1)  # noqa: E731
    kept = full.means[~inside(full.means)]
    assert scene.num_gaussians == len(kept) + a.floaters
    np.testing.assert_array_equal(scene.means[: len(kept)], kept)
    floats = scene.means[len(kept):]
    assert np.all(floats >= np.array(field.manifest.search_min) - 1e-6) and np.all(floats <= np.array(field.manifest.search_max) + 1e-6)
    for p in (t.start, t.goal):
        assert np.linalg.norm(floats - np.array(p[:3]), axis=1).min() >= 1.0
    assert np.all(scene.opacities[len(kept):] < 0.71)
    # the world's splats hold the moved box at its new place (different splats than the map's)
    assert world.splats("hard").scene.num_gaussians != full.num_gaussians or not np.array_equal(world.splats("hard").scene.means, full.means)


def test_bad_change_kinds_are_refused(field):
    with pytest.raises(ValueError, match="unknown kind"):
        draw_changes(field, "hard", 0, kinds=("teleported",))
    assert MapChanges().empty and MapChanges().describe() == "none"
    for bad in (("floaters", "teleported"), ()):
        with pytest.raises(ValueError, match="map_change_kinds: (unknown kind|give at least one)"):
            SweepConfig(map_change_kinds=bad)


def test_one_kind_of_a_draw_keeps_that_change_and_drops_the_others(field):
    seed = int(np.random.default_rng().integers(1000))
    full = draw_changes(field, "hard", seed)
    for kind in KINDS:
        one = only_kinds(full, (kind,))
        assert getattr(one, kind) == getattr(full, kind) and getattr(one, kind)  # the same change as in the full draw
        assert all(not getattr(one, other) for other in KINDS if other != kind)
        assert one.seed == full.seed and not one.empty
    assert only_kinds(full, KINDS) == full and only_kinds(full, ("added", "moved")) == MapChanges(full.moved, full.added, (), 0, full.seed)
    assert only_kinds(full, ("floaters",), field, "hard").floaters == full.floaters  # checked against the world: valid
    start = field.task("hard").start
    on_start = MapChanges(added=((float(start[0]), float(start[1])),), floaters=5, seed=seed)  # an added obstacle on the start
    with pytest.raises(ValueError, match="hard: the map changes .* leave the start or goal blocked"):
        only_kinds(on_start, ("added",), field, "hard")


def test_actuation_noise_has_the_stated_spread_and_leaves_stops_alone(field):
    noise = ActuationNoise(translation_std=0.03, yaw_std=np.radians(2.0), vertical_std=0.01)
    rng = np.random.default_rng()
    pose = np.array([0.5, -3.0, 1.0, 0.3])
    target = pose + np.array([0.2, 0.0, 0.0, 0.1])
    out = np.array([noise.apply(pose, target, rng) for _ in range(4000)]) - target
    assert np.abs(out.mean(axis=0)).max() < 4 * 0.03 / np.sqrt(4000)
    np.testing.assert_allclose(out.std(axis=0), [0.03, 0.03, 0.01, np.radians(2.0)], rtol=0.08)
    np.testing.assert_array_equal(noise.apply(pose, pose.copy(), rng), pose)  # a stop does not drift
    with pytest.raises(ValueError, match="translation_std"):
        ActuationNoise(translation_std=-0.1)


def test_a_noisy_robot_stays_out_of_walls_and_its_moves_scatter(field, one_device):
    robot = SimulatedRobot(field, "easy", device=one_device, seed=3, actuation=ActuationNoise.realistic())
    quiet = SimulatedRobot(field, "easy", device=one_device, seed=3)
    u = np.array([0.3, 0.0, 0.0, 0.0])
    for _ in range(5):
        robot.apply(u)
        quiet.apply(u)
    assert not np.allclose(robot.pose, quiet.pose)
    assert np.linalg.norm(robot.pose[:2] - quiet.pose[:2]) < 0.5
    assert not field.ground_truth("easy").collides(robot.pose[None, :3])[0]


def test_trials_whose_map_changed_are_spread_over_the_seeds():
    cfg = SweepConfig(methods=["3DGS+BEINGS"], map_changes=0.3)
    changed = [s for s in range(20) if cfg.changes_map(s)]
    assert changed == [3, 6, 9, 13, 16, 19]
    assert not any(SweepConfig(methods=["3DGS+BEINGS"]).changes_map(s) for s in range(20))
    assert all(SweepConfig(methods=["3DGS+BEINGS"], map_changes=1.0).changes_map(s) for s in range(20))
    with pytest.raises(ValueError, match="map_changes"):
        SweepConfig(map_changes=1.5)
    with pytest.raises(ValueError, match="split"):
        SweepConfig(split="train")


def test_an_episode_in_a_changed_world_records_its_changes(field, one_device):
    changes = draw_changes(field, "easy", 5)
    cfg = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=3), view_width=32, view_height=24, prior_yaws=4, prediction_lod=2.0)
    rec = run_episode(field, "easy", cfg, device=one_device, seed=5, max_steps=2, map_changes=changes, actuation=ActuationNoise.realistic())
    assert rec.map_changes == changes.describe() and rec.actuation["translation_std"] == 0.03
    assert rec.complete and len(rec.poses) >= 2


def test_overrides_set_nested_navigator_fields_and_refuse_bad_names():
    from beings_warp.evaluation.evaluate import with_overrides

    rng = np.random.default_rng()
    w, eps = float(rng.uniform(100, 900)), float(rng.uniform(0.1, 0.4))
    cfg = with_overrides(NavigatorConfig(), {"mpc.goal_weight": str(w), "epsilon": eps, "belief_yaws": "4", "mpc.straight_lines": "false"})
    assert cfg.mpc.goal_weight == w and cfg.epsilon == eps and cfg.belief_yaws == 4 and cfg.mpc.straight_lines is False
    assert cfg.mpc.num_samples == NavigatorConfig().mpc.num_samples  # the rest as it was
    off = with_overrides(NavigatorConfig(), {"arrival_margin": "None", "prediction_lod": str(w / 100)})  # an optional field off, or set
    assert off.arrival_margin is None and off.prediction_lod == w / 100
    for bad, match in (({"mpc.nosuch": 1}, "no field 'nosuch'"), ({"mpc": 1}, "whole config"), ({"belief_yaws": "2.5"}, "not a int"),
                       ({"epsilon.x": 1}, "not a config"), ({"mpc.straight_lines": "maybe"}, "not a bool"), ({"epsilon": "none"}, "not a float")):
        with pytest.raises(ValueError, match=match):
            with_overrides(NavigatorConfig(), bad)
    with pytest.raises(ValueError, match="epsilon"):  # the config's own checks run on the result
        with_overrides(NavigatorConfig(), {"epsilon": 1.5})
    with pytest.raises(ValueError, match="no field"):
        SweepConfig(methods=["3DGS+BEINGS"], overrides={"mpc.goal_wieght": 600})


def test_a_resume_with_other_overrides_is_refused(tmp_path):
    import json

    from beings_warp.evaluation.evaluate import EPISODES_FILE, SETTINGS_KEY, check_resumable, sweep_settings

    cfg = SweepConfig(methods=["3DGS+BEINGS"], tasks=["easy"], trials=1, overrides={"mpc.goal_weight": "600"})
    row = {"method": "3DGS+BEINGS", "task": "easy", "seed": 0, "scene": "test-field", "success": True, "steps": 3, "spc": 1.0,
           "navigation_error": 0.1, "collisions": 0, SETTINGS_KEY: sweep_settings(cfg, True)}
    (tmp_path / EPISODES_FILE).write_text(json.dumps(row) + "\n")
    check_resumable(cfg, tmp_path, True)  # the same overrides: fine
    with pytest.raises(ValueError, match="overrides="):
        check_resumable(SweepConfig(methods=["3DGS+BEINGS"], tasks=["easy"], trials=1), tmp_path, True)
