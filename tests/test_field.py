"""The test field: manifest validation, deterministic splats, tasks and ground truth."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.evaluation.ground_truth import GroundTruth
from beings_warp.render.camera import Camera
from beings_warp.scene.builder import build_cached, build_splats
from beings_warp.scene.manifest import ManifestError, load_manifest

FIELD = Path(__file__).resolve().parents[1] / "scenes" / "test-field.toml"
COARSE = 0.12  # splat spacing for tests: ~20k splats instead of ~200k


@pytest.fixture(scope="module")
def field():
    return scenes.load("test-field", spacing=COARSE)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def test_builtin_scene_is_listed_and_loads(field):
    assert "test-field" in scenes.list_scenes()
    m = field.manifest
    assert np.allclose(np.array(m.room_max) - np.array(m.room_min), [10, 10, 2])
    assert set(field.tasks) == {"easy", "medium", "hard"}
    for ob in m.obstacles:
        assert ob.size == (0.5, 0.5, 1.5)


def test_obstacle_counts_per_task(field):
    counts = {t: field.ground_truth(t).num_obstacles for t in ("easy", "medium", "hard")}
    assert counts == {"easy": 0, "medium": 1, "hard": 3}
    n = {t: field.splats(t).scene.num_gaussians for t in ("easy", "medium", "hard")}
    assert n["easy"] < n["medium"] < n["hard"]


def test_start_and_goal_are_free_space(field):
    for t in field.tasks:
        gt = field.ground_truth(t)
        assert not gt.collides(np.array([gt.start[:3], gt.goal[:3]])).any()


def test_goal_in_view_at_goal_and_not_from_start(field):
    for t in field.tasks:
        gt = field.ground_truth(t)
        assert gt.view_overlap(gt.goal)[0] == pytest.approx(1.0)
        assert gt.goal_in_view(gt.goal)[0]
        assert not gt.goal_in_view(gt.start)[0], t  # Easy faces away; Medium and Hard are far or occluded
    gt = field.ground_truth("medium")
    turned = gt.goal + np.array([0, 0, 0, math.pi])
    assert not gt.goal_in_view(turned)[0]


def test_hard_task_is_long_and_obstacles_lie_between(field):
    gt = field.ground_truth("hard")
    assert np.linalg.norm(gt.goal[:3] - gt.start[:3]) >= 7.0
    straight = np.linspace(gt.start[:3], gt.goal[:3], 200)
    assert gt.collides(straight).any()  # the straight line is blocked
    gt_m = field.ground_truth("medium")
    assert gt_m.collides(np.linspace(gt_m.start[:3], gt_m.goal[:3], 200)).any()
    gt_e = field.ground_truth("easy")
    assert not gt_e.collides(np.linspace(gt_e.start[:3], gt_e.goal[:3], 200)).any()


def test_goal_images_are_distinctive(field, one_device):
    for t in field.tasks:
        img = field.goal_image(t, device=one_device)
        assert img.shape == (field.camera.height, field.camera.width, 3)
        assert np.isfinite(img).all()
        assert img.std() > 0.1  # not a blank wall
        labels = field.ground_truth(t).semantic_render(field.task(t).goal, 80, 60)
        names = np.asarray(field.ground_truth(t).names)[labels]
        assert any(n.startswith("picture_") for n in np.unique(names)), t


def test_build_is_deterministic_and_cached(tmp_path, monkeypatch):
    m = load_manifest(FIELD)
    a = build_splats(m, m.task_boxes("medium"), spacing=0.25)
    b = build_splats(m, m.task_boxes("medium"), spacing=0.25)
    np.testing.assert_array_equal(a.scene.means, b.scene.means)
    np.testing.assert_array_equal(a.scene.sh, b.scene.sh)
    np.testing.assert_array_equal(a.labels, b.labels)
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path))
    first, path, cached = build_cached(m, m.task_boxes("medium"), spacing=0.25)
    assert not cached and path.is_file()
    again, path2, cached2 = build_cached(m, m.task_boxes("medium"), spacing=0.25)
    assert cached2 and path2 == path
    np.testing.assert_array_equal(again.scene.means, a.scene.means)
    np.testing.assert_array_equal(again.labels, a.labels)


def test_per_splat_labels_match_geometry():
    m = load_manifest(FIELD)
    built = build_splats(m, m.task_boxes("hard"), spacing=0.2)
    classes = built.class_of()
    means = built.scene.means
    assert set(classes) >= {"floor", "ceiling", "wall", "picture", "obstacle", "cabinet"}
    np.testing.assert_allclose(means[classes == "floor", 2], 0.0, atol=0.02)
    np.testing.assert_allclose(means[classes == "ceiling", 2], 2.0, atol=0.02)
    h1 = built.names.index("h1")
    pts = means[built.labels == h1]
    assert np.all(np.abs(pts[:, :2] - [-2.2, 2.0]) <= 0.26) and pts[:, 2].max() == pytest.approx(1.5, abs=0.02)


def test_built_scene_renders_without_nan(field, device):
    rgb = field.render("hard", np.array([field.task("hard").start, [0.0, -3.0, 1.0, 1.0]]), device=device)
    assert rgb.shape[0] == 2 and np.isfinite(rgb).all() and rgb.mean() > 0.1


def test_semantic_map(field):
    gt = field.ground_truth("hard")
    sm = gt.semantic_map(0.2)
    assert sm.labels.shape == (50, 50)
    names = np.asarray(sm.names)
    i, j = int((-2.2 + 5) / 0.2), int((2.0 + 5) / 0.2)
    assert names[sm.labels[i, j]] == "h1"
    assert names[sm.labels[25, 25 + 3]] in ("floor", "h2")
    assert names[sm.labels[49, int((1.0 + 5) / 0.2)]] == "picture_astronaut"
    assert names[sm.labels[10, 10]] == "floor"


# --------------------------------------------------------------- shortest path
HAND = """
name = "hand"
[room]
min = [-3.0, -2.0, 0.0]
max = [3.0, 2.0, 1.0]
[[obstacles]]
id = "block"
centre = [0.0, 0.0]
size = [1.0, 1.0, 1.0]
[search]
min = [-2.9, -1.9, 0.1]
max = [2.9, 1.9, 0.9]
[robot]
radius = 0.05
[tasks.free]
start = [-2.0, 1.5, 0.5, 0.0]
goal = [2.0, 1.5, 0.5, 0.0]
[tasks.around]
start = [-2.0, 0.0, 0.5, 0.0]
goal = [2.0, 0.0, 0.5, 0.0]
obstacles = ["block"]
"""


def _hand(tmp_path, text=HAND, name="hand.toml"):
    (tmp_path / name).write_text(text)
    return load_manifest(tmp_path / name)


def test_shortest_path_hand_case(tmp_path):
    m = _hand(tmp_path)
    cam = Camera.from_fov(32, 24, 90.0)
    free = GroundTruth(m, "free", cam).shortest_path(cell=0.05)
    assert free.length == pytest.approx(4.0, rel=0.005)
    # Around a full-height 1 m block, robot radius r = 0.05: two tangents from S to the rounded corners,
    # two arcs and the block's top edge. |SA| = sqrt(1.5^2 + 0.5^2); tangent angle = atan(1/3) + asin(r/|SA|).
    r, sa = 0.05, math.hypot(1.5, 0.5)
    theta = math.atan2(0.5, 1.5) + math.asin(r / sa)
    exact = 2 * (math.sqrt(sa**2 - r**2) + r * theta) + 1.0
    around = GroundTruth(m, "around", cam).shortest_path(cell=0.05)
    assert exact == pytest.approx(4.196, abs=1e-3)
    assert around.length == pytest.approx(exact, rel=0.015)
    assert around.length >= exact - 1e-6  # a collision-free path cannot beat the optimum
    gt = GroundTruth(m, "around", cam)
    for a, b in zip(around.waypoints[:-1], around.waypoints[1:]):
        assert not gt.segment_collides(a, b)


def test_collision_and_raycast_hand_case(tmp_path):
    gt = GroundTruth(_hand(tmp_path), "around", Camera.from_fov(32, 24, 90.0))
    assert gt.collides([[0.0, 0.0, 0.5]])[0] and gt.collides([[0.0, 0.53, 0.5]])[0]
    assert not gt.collides([[0.0, 0.56, 0.5]])[0]
    assert gt.collides([[2.97, 1.0, 0.5]])[0]  # within r of the wall
    t, lab = gt.raycast([[-2.0, 0.0, 0.5]], [[1.0, 0.0, 0.0]])
    assert t[0] == pytest.approx(1.5) and gt.names[lab[0]] == "block"
    t, lab = gt.raycast([[-2.0, 1.0, 0.5]], [[0.0, 0.0, -1.0]])
    assert t[0] == pytest.approx(0.5) and gt.names[lab[0]] == "floor"
    t, lab = gt.raycast([[-2.0, 1.0, 0.5]], [[-1.0, 0.0, 0.0]])
    assert t[0] == pytest.approx(1.0) and gt.names[lab[0]] == "wall_nx"


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda s: s.replace('name = "hand"', 'name = "hand"\ncolour = 3'), r"unknown key\(s\) \['colour'\] at the top level"),
        (lambda s: s.replace("radius = 0.05", "radius = 0.05\nheight = 1"), r"unknown key\(s\) \['height'\] in \[robot\]"),
        (lambda s: s.replace("start = [-2.0, 1.5, 0.5, 0.0]", "start = [-3.5, 1.5, 0.5, 0.0]"), r"tasks.free.start: position .* outside the room"),
        (lambda s: s.replace("start = [-2.0, 0.0, 0.5, 0.0]", "start = [0.1, 0.0, 0.5, 0.0]"), r"tasks.around.start: .* inside box 'block'"),
        (lambda s: s.replace('obstacles = ["block"]', 'obstacles = ["nope"]'), r"unknown obstacle 'nope'"),
        (lambda s: s.replace("size = [1.0, 1.0, 1.0]", "size = [1.0, 1.0]"), r"obstacles\[0\].size: expected 3 finite numbers"),
        (lambda s: s.replace("radius = 0.05", 'radius = "big"'), r"robot.radius: expected a finite number"),
        (lambda s: s.replace("max = [3.0, 2.0, 1.0]", "max = [3.0, 2.0, -1.0]"), r"room.max: must exceed room.min"),
        (lambda s: s.replace('name = "hand"\n', ""), r"missing field name"),
        (lambda s: s + "\n[oops", r"not valid TOML"),
    ],
)
def test_invalid_manifests_are_refused(tmp_path, edit, message):
    with pytest.raises(ManifestError, match=message) as info:
        _hand(tmp_path, edit(HAND), "bad.toml")
    assert "bad.toml" in str(info.value)


def test_unknown_scene_and_texture(tmp_path):
    with pytest.raises(ManifestError, match="unknown scene 'no-such-room'"):
        scenes.load("no-such-room")
    with pytest.raises(ManifestError, match=r"room\.ply: a PLY is not a scene manifest; make one with `beings scene import .*room\.ply --out room\.toml`"):
        scenes.load(tmp_path / "room.ply")  # a user's splats passed where `beings run` wants a scene
    shutil.copytree(FIELD.parent / "assets", tmp_path / "assets")
    text = FIELD.read_text().replace('texture = "gravel", colour = [0.80', 'texture = "marble", colour = [0.80')
    (tmp_path / "f.toml").write_text(text)
    with pytest.raises(ManifestError, match=r"room.floor.texture: no asset 'marble'"):
        load_manifest(tmp_path / "f.toml")


def test_scene_search_path(tmp_path, monkeypatch):
    (tmp_path / "mine.toml").write_text(HAND.replace('name = "hand"', 'name = "mine"'))
    monkeypatch.setenv("BEINGS_SCENES_PATH", str(tmp_path))
    assert "mine" in scenes.list_scenes()
    assert scenes.load("mine").name == "mine"


def test_scene_wrapping_a_ply(tmp_path):
    from beings_warp.scene.synthetic import random_scene

    random_scene(50, seed=0).to_ply(tmp_path / "room.ply")
    text = HAND.replace('name = "hand"', 'name = "wrapped"\n[ply]\npath = "room.ply"\nworld_from_ply = [[1,0,0,0],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]')
    (tmp_path / "wrapped.toml").write_text(text)
    field = scenes.load(tmp_path / "wrapped.toml")
    splats = field.splats("around")
    assert splats.scene.num_gaussians == 50
    assert field.ground_truth("around").num_obstacles == 1


def test_task_obstacles_must_be_a_list_of_ids(tmp_path):
    with pytest.raises(ManifestError, match=r"tasks.around.obstacles: expected a list of ids"):
        _hand(tmp_path, HAND.replace('obstacles = ["block"]', 'obstacles = "block"'), "bad.toml")
