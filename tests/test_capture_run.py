"""A trained capture end to end (issue 39): PLY -> `beings scene import` (the scale alone given) -> a goal photo rendered
by `beings scene render` in the imported manifest's world frame -> `beings run --goal-image --start`, for both fixture
kinds of tests/fixtures_capture.py: the object-centric capture (y-up frame, cameras.json, `--scale`) and the room with
floaters and oversized splats (y-down frame, transforms.json, `--camera-height`).

The photo's and the start's poses are places in the fixture's true world (metres, z up), mapped into the manifest's
frame by M = world_from_ply ply_from_world (the import's similarity after the fixture's), so they stay where they are
if the import's choice of yaw or centre changes. The run must end within ARRIVAL_M of the photo's position and
ARRIVAL_YAW of its heading. On the CPU at 432b27d, over seeds 0..2 and starts moved by 5 cm along x or y (9 runs
each), the room's runs end at most 0.02 m / 0.00 rad from the photo's pose, the object's at most 0.21 m / 0.17 rad
(`python tools/capture_spread.py`); without the localised arrival check (NavigatorConfig.arrival_margin = None) the
object's run seed 2 from the start as given is sent to a look-alike 2.4 m round the ring.

They are photos the VLAD can place; not every photo is: on the room a photo of a bare wall matches the same wall
seen from further away, and on the object every view of the figure from its ring looks alike to D, an orderless
aggregate, so the search stage may hand the last mile a pose beyond its reach. The object's run observes without the
camera-gap model (`--no-camera-gap`, as tests/test_run_goal_image.py): on its black background the model's pixel
noise alone lifts D at the photo's own pose from 0.00 to 0.17 (0.01 in the room).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fixtures_capture import Capture, object_capture, room_capture

pytest.importorskip("tyro")

from beings_warp.cli import main
from beings_warp.evaluation import catalog

ARRIVAL_M, ARRIVAL_YAW = 0.35, 0.3
RUN = ["--samples", "16", "--horizon", "4", "--max-steps", "15", "--exact-math"]


def manifest_from_true(manifest, cap: Capture) -> np.ndarray:
    """M (4, 4): the manifest's world from the fixture's true world, world_from_ply ply_from_world."""
    return np.asarray(manifest.world_from_ply, dtype=np.float64) @ cap.ply_from_world


def to_manifest(m: np.ndarray, pose) -> np.ndarray:
    """A true pose (x, y, z, yaw) in the manifest's frame: position M p, yaw the heading of R (cos yaw, sin yaw, 0)."""
    pose = np.asarray(pose, dtype=np.float64)
    heading = m[:3, :3] @ np.array([math.cos(pose[3]), math.sin(pose[3]), 0.0])
    return np.array([*(m[:3, :3] @ pose[:3] + m[:3, 3]), math.atan2(heading[1], heading[0])])


def yaw_error(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def run_chain(cap: Capture, cameras: Path, scale: list[str], goal_true, start_true, tmp_path: Path, device: str, capsys, extra=()) -> tuple[dict, np.ndarray]:
    """Import the capture with `scale` alone, render the photo at goal_true through the manifest, run to it from
    start_true; returns the run's JSON record and the photo's pose in the manifest's frame."""
    out = tmp_path / "scene" / "room.toml"
    assert main(["scene", "import", str(cap.ply), "--cameras", str(cameras), *scale, "--out", str(out)]) == 0
    field = catalog.load(out)
    m = field.manifest
    frame = manifest_from_true(m, cap)
    goal, start = to_manifest(frame, goal_true), to_manifest(frame, start_true)
    lo, hi = np.array(m.search_min), np.array(m.search_max)
    occupancy = field.occupancy()
    for what, pose in (("photo", goal), ("start", start)):
        assert np.all(pose[:3] >= lo) and np.all(pose[:3] <= hi), (what, pose, lo, hi)
        assert not occupancy.occupied(pose[None, :3])[0], occupancy.explain(pose[:3])
    assert 0.5 <= np.linalg.norm(goal[:3] - start[:3]) <= 1.0
    photo = tmp_path / "goal.png"
    assert main(["scene", "render", str(out), "--view", " ".join(f"{v:.6f}" for v in goal), "--out", str(photo), "--device", device]) == 0
    record = tmp_path / "run" / "out.json"
    args = ["run", "--scene", str(out), "--goal-image", str(photo), "--start", *(f"{v:.6f}" for v in start), *RUN, "--device", device,
            "--json", str(record), *extra]
    capsys.readouterr()
    assert main(args) == 0
    printed = capsys.readouterr()
    assert "REACHED" in printed.out and "NOT REACHED" not in printed.out, printed.err[-2000:]
    return json.loads(record.read_text()), goal


def check_arrival(rec: dict, goal: np.ndarray) -> None:
    end = np.array(rec["poses"][-1])
    assert rec["complete"] and rec["reached"] and rec["stages"][-1] == "reached" and rec["collisions"] == 0, rec["stages"]
    assert rec["dissimilarity"][-1] < 0.3
    distance, heading = float(np.linalg.norm(end[:3] - goal[:3])), yaw_error(end[3], goal[3])
    assert distance < ARRIVAL_M and heading < ARRIVAL_YAW, (end.round(3).tolist(), goal.round(3).tolist(), distance, heading)
    assert rec["config"]["near"] == 0.2 and rec["config"]["far"] == 1000.0  # the manifest's [camera] near and far


@pytest.mark.parametrize("seed", [0, 2])
def test_an_object_capture_runs_to_the_photos_pose(tmp_path, capsys, one_device, monkeypatch, seed):
    """The figure on its ground disc, imported with --scale (1/37 m per PLY unit): the photo 1.2 m from the figure
    looking at it, the start 0.62 m further out and 0.2 rad off. With the run's seed 2 the last mile stops 0.06 m /
    0.09 rad from the photo, where D's grids rank a look-alike 2.4 m round the ring better; the localised comparison
    (NavigatorConfig.arrival_margin) keeps the arrival."""
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "capture").mkdir()
    cap = object_capture(tmp_path / "capture", seed=5)
    goal_true, start_true = (-0.849, 0.849, 1.10, -0.785), (-1.394, 1.139, 1.05, -0.585)
    rec, goal = run_chain(cap, cap.cameras["inria"], ["--scale", repr(1.0 / cap.units_per_metre)], goal_true, start_true, tmp_path, one_device,
                          capsys, ["--no-camera-gap", "--seed", str(seed)])
    check_arrival(rec, goal)


def test_a_room_capture_runs_to_the_photos_pose(tmp_path, capsys, one_device, monkeypatch):
    """The room with floaters and oversized splats, imported with --camera-height 1.5 (its cameras at 1.45..1.55 m):
    the photo looking into the room's +x +y corner, the start 0.72 m away and 0.3 rad off; observed through the
    camera-gap model (the command's default)."""
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "capture").mkdir()
    cap = room_capture(tmp_path / "capture", seed=11)
    goal_true, start_true = (-1.0, 2.0, 1.5, 0.84), (-1.6, 1.6, 1.45, 1.14)
    rec, goal = run_chain(cap, cap.cameras["transforms"], ["--camera-height", "1.5"], goal_true, start_true, tmp_path, one_device, capsys)
    check_arrival(rec, goal)


def test_the_manifests_near_and_far_reach_every_renderer(tmp_path, capsys, one_device, monkeypatch):
    """[camera] near = 0.5, far = 2.5 (metres) clip the goal images, the robot's observations, the navigator's views
    (its own, the rollouts', the last mile's: NavigatorConfig.near, far from the manifest), `beings render` and
    `beings scene render` of the manifest; the VLAD's caches are keyed by them; a config's own planes are kept."""
    import cv2

    from beings_warp import Camera, NavigatorConfig, RenderConfig, Renderer
    from beings_warp.evaluation.sim import CameraGap, run_goal_image, with_scene_clip
    from beings_warp.navigation.mpc import MPCConfig
    from beings_warp.navigation.similarity import VladConfig, vocabulary_cache_path

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "capture").mkdir()
    cap = room_capture(tmp_path / "capture", seed=11)
    out = tmp_path / "scene" / "room.toml"
    assert main(["scene", "import", str(cap.ply), "--cameras", str(cap.cameras["transforms"]), "--camera-height", "1.5", "--out", str(out)]) == 0
    text = out.read_text()
    assert "near = 0.2\n" in text and "far = 1000.0\n" in text
    out.write_text(text.replace("near = 0.2\n", "near = 0.5\n").replace("far = 1000.0\n", "far = 2.5\n"))
    field = catalog.load(out)
    clip = RenderConfig(near=0.5, far=2.5)
    assert (field.render_config.near, field.render_config.far) == (0.5, 2.5)
    pose = to_manifest(manifest_from_true(field.manifest, cap), (-1.0, 2.0, 1.5, 0.84))
    scene = field.splats().scene
    clipped = Renderer(scene, field.camera, one_device, clip).render(pose[None]).rgb.numpy()[0]
    full = Renderer(scene, field.camera, one_device).render(pose[None]).rgb.numpy()[0]
    assert np.abs(clipped - full).mean() > 0.05  # the corner lies past 2.5 m
    np.testing.assert_array_equal(field.render(None, pose, device=one_device), clipped)

    def png(rgb: np.ndarray) -> np.ndarray:
        return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    view = " ".join(f"{v:.6f}" for v in pose)
    printed = np.array([float(v) for v in view.split()])  # the pose as the command line reads it
    assert main(["scene", "render", str(out), "--view", view, "--out", str(tmp_path / "scene.png"), "--device", one_device]) == 0
    assert np.array_equal(cv2.imread(str(tmp_path / "scene.png"))[..., ::-1], png(field.render(None, printed, device=one_device)))
    small = Camera.from_fov(64, 48, 70.0)
    args = ["render", "--scene", str(out), "--pose", *view.split(), "--width", "64", "--height", "48", "--fov", "70", "--out", str(tmp_path / "render.png")]
    assert main([*args, "--device", one_device]) == 0
    assert "clipped to 0.5..2.5 m" in capsys.readouterr().err
    expected = Renderer(scene, small, one_device, clip).render(printed[None]).rgb.numpy()[0]
    assert np.array_equal(cv2.imread(str(tmp_path / "render.png"))[..., ::-1], png(expected))

    seen = []
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=2), prediction_lod=2.0, fast_math=False)
    start = to_manifest(manifest_from_true(field.manifest, cap), (-1.6, 1.6, 1.45, 1.14))
    rec = run_goal_image(field, full, start, config, device=one_device, max_steps=1, camera_gap=CameraGap(),
                         on_step=lambda step, robot, nav, info: seen.append((robot.renderer, nav.renderer, nav.rollout_renderer, nav.last_mile.renderer)))
    assert rec.config["near"] == 0.5 and rec.config["far"] == 2.5
    assert all((r.config.near, r.config.far) == (0.5, 2.5) for r in seen[0])
    kept = with_scene_clip(NavigatorConfig(near=0.1, far=50.0), field)
    assert (kept.near, kept.far) == (0.1, 50.0) and with_scene_clip(NavigatorConfig(far=9.0), field).clip == (0.5, 9.0)
    cam, vlad = small, VladConfig()
    assert vocabulary_cache_path(scene, cam, vlad, clip=(0.2, 1000.0)) == vocabulary_cache_path(scene, cam, vlad)  # the old keys stay
    assert vocabulary_cache_path(scene, cam, vlad, clip=(0.5, 2.5)) != vocabulary_cache_path(scene, cam, vlad)
    for bad, message in (({"near": 0.0}, "NavigatorConfig.near must be a finite number > 0"), ({"near": 5.0, "far": 2.0}, "need near < far"),
                         ({"near": 2000.0}, "need near < far")):
        with pytest.raises(ValueError, match=message):
            NavigatorConfig(**bad)
