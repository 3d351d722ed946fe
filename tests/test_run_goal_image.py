"""`beings run --goal-image photo --start x y z yaw` and `sim.run_goal_image`: a run to a photo with the map alone (no
task, no ground truth) on a small synthetic PLY scene; the photo's errors in one line naming the file."""

import json

import cv2
import numpy as np
import pytest

pytest.importorskip("tyro")

from beings_warp import Camera, MPCConfig, NavigatorConfig, Renderer
from beings_warp.cli import main
from beings_warp.render.images import save_image
from beings_warp.scene.synthetic import demo_room

GOAL = np.array([-1.6, 1.2, 1.1, -0.6])
START = GOAL + np.array([0.4, 0.4, 0.0, -0.5])  # 0.57 m and 0.5 rad from the photo's pose
MANIFEST = """name = "demo-capture"
[ply]
path = "room.ply"
[room]
min = [-3.0, -3.0, 0.0]
max = [3.0, 3.0, 2.5]
[search]
min = [-2.5, -2.5, 0.6]
max = [2.5, 2.5, 1.6]
[camera]
width = 64
height = 48
fov = 90.0
"""


@pytest.fixture
def capture(tmp_path, one_device):
    """A 9,624-splat room (the demo room at 0.12 m) wrapped in a manifest without tasks, and a goal photo rendered
    from GOAL."""
    folder = tmp_path / "capture"
    folder.mkdir()
    room = demo_room(seed=0, spacing=0.12)
    room.to_ply(folder / "room.ply")
    (folder / "room.toml").write_text(MANIFEST)
    rgb = Renderer(room, Camera.from_fov(64, 48, 90.0), device=one_device).render(GOAL[None]).rgb.numpy()[0]
    save_image(folder / "goal.png", rgb)
    return folder


def _run(capture, tmp_path, device, *extra) -> list[str]:
    args = [
        "run",
        "--scene",
        str(capture / "room.toml"),
        "--goal-image",
        str(capture / "goal.png"),
        "--start",
        *map(str, START),
        "--samples",
        "8",
        "--horizon",
        "3",
        "--max-steps",
        "12",
        "--no-camera-gap",
        "--exact-math",
        "--device",
        device,
    ]
    return args + list(extra)


def _yaw_error(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def test_a_goal_image_run_reaches_the_photos_pose(capture, tmp_path, capsys, one_device, monkeypatch):
    rerun = pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    out, rrd = tmp_path / "run" / "goal.json", tmp_path / "goal.rrd"
    assert main(_run(capture, tmp_path, one_device, "--json", str(out), "--save", str(rrd))) == 0
    rerun.disconnect()
    printed = capsys.readouterr()
    assert "with the map alone (no ground truth)" in printed.err and "step  0  D=" in printed.err
    assert printed.out.startswith("demo-capture goal image goal.png seed 0: REACHED") and "collisions 0" in printed.out
    rec = json.loads(out.read_text())
    assert rec["complete"] and rec["reached"] and rec["collisions"] == 0 and rec["goal_image"].endswith("goal.png")
    end = np.array(rec["poses"][-1])
    assert np.linalg.norm(end[:3] - GOAL[:3]) < 0.3 and _yaw_error(end[3], GOAL[3]) < 0.3, end
    n = len(rec["poses"])
    assert n == len(rec["dissimilarity"]) == len(rec["stages"]) == len(rec["belief_entropy"]) == len(rec["belief_peak"]) == rec["steps"] + 1
    assert rec["stages"][-1] == "reached" and rec["dissimilarity"][-1] < 0.3 and rec["start"] == pytest.approx(START.tolist())
    b = rec["belief"]
    assert b["shape"] == [10, 10] and len(b["prior"]) == len(b["final"]) == 100
    assert sum(b["prior"]) == pytest.approx(1.0) and sum(b["final"]) == pytest.approx(1.0)
    assert "room box" in rec["occupancy"] and rec["config"]["mpc"]["num_samples"] == 8
    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        if not chunk.is_static:
            rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + (chunk.num_rows() if callable(chunk.num_rows) else chunk.num_rows)
    for entity in ("/world/robot", "/world/trajectory", "/scalars/D", "/world/belief", "/images/observation"):
        assert rows.get(entity) == n, (entity, rows.get(entity))


@pytest.mark.parametrize("epsilon", [None, 0.35], ids=["default", "last-mile-from-start"])
def test_the_same_run_from_python(capture, tmp_path, one_device, monkeypatch, epsilon):
    """sim.run_goal_image with the photo as an array: the robot simulated over the splats, collisions from the map.
    With epsilon 0.35, D at START (0.57 m, 0.5 rad from the photo) is already under it, so the last mile starts at the
    first step from where it is: the case a GPU's D (just under 0.3 at START) gives at the default epsilon."""
    import beings_warp.evaluation.catalog as scenes
    from beings_warp.evaluation.sim import CameraGap, run_goal_image

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    field = scenes.load(capture / "room.toml")
    photo = cv2.imread(str(capture / "goal.png"))[..., ::-1]
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=3), prediction_lod=2.0, fast_math=False, **({} if epsilon is None else {"epsilon": epsilon}))
    steps = []
    rec = run_goal_image(
        field, photo, START, config, device=one_device, max_steps=12, camera_gap=CameraGap(), on_step=lambda step, robot, nav, info: steps.append(step)
    )
    assert rec.reached and rec.goal_image == "<array 48 x 64>" and steps == list(range(rec.steps + 1)) and rec.step_limit == 12
    assert np.linalg.norm(np.array(rec.poses[-1][:3]) - GOAL[:3]) < 0.3 and _yaw_error(rec.poses[-1][3], GOAL[3]) < 0.3, rec.poses[-1]
    if epsilon is not None:
        assert rec.stages[0] != "search" and rec.dissimilarity[0] < epsilon, (rec.stages, rec.dissimilarity[0])


def test_goal_image_errors_are_one_line(capture, tmp_path, capsys, one_device):
    data = (capture / "goal.png").read_bytes()
    cut = tmp_path / "cut.png"
    cut.write_bytes(data[: len(data) // 2])
    jpg = tmp_path / "photo.jpg"
    cv2.imwrite(str(jpg), cv2.imread(str(capture / "goal.png")))
    cut_jpg = tmp_path / "cut.jpg"
    cut_jpg.write_bytes(jpg.read_bytes()[:-40])
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    wide = tmp_path / "wide.png"
    cv2.imwrite(str(wide), np.zeros((30, 80, 3), np.uint8))
    base = _run(capture, tmp_path, one_device)
    at = base.index("--goal-image") + 1
    for path, message in (
        (cut, "cut.png: truncated PNG (no IEND chunk)"),
        (cut_jpg, "cut.jpg: truncated JPEG (no end-of-image marker"),
        (text, "notes.png: unreadable (not an image OpenCV can decode)"),
        (tmp_path / "none.png", "none.png: no such file"),
        (wide, "wide.png: 80x30 (aspect 2.667) does not have the camera's aspect"),
    ):
        args = list(base)
        args[at] = str(path)
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("beings: error: --goal-image ") and message in err, err
    assert main(base[: base.index("--start")] + ["--device", one_device]) == 2
    assert "--goal-image and --start go together" in capsys.readouterr().err
    assert main([*base, "--task", "door"]) == 2
    assert "give --start, not --task door" in capsys.readouterr().err
    blocked = list(base)
    i = blocked.index("--start") + 1
    blocked[i : i + 4] = ["1.2", "1.0", "0.8", "0.0"]  # inside the demo room's red box
    assert main(blocked) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("beings: error: start pose (1.20, 1.00, 0.80, 0.00) is in the planner's occupied space: voxel (42, 40, 8)") and "room box" in err
