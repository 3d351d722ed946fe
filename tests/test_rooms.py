"""The seeded room family (scene/rooms.py) and its task rules (evaluation/instances.py).

Every generated instance is checked against the published rules with references written here: distances, a dense
point-to-box test of the start-goal segment, the partitions' doorways found from the boxes, and the ground truth's
shortest path and goal-in-view re-run from the loaded manifest.
"""

import itertools
import os

import numpy as np
import pytest

from beings_warp.evaluation.ground_truth import GroundTruth
from beings_warp.render.camera import Camera
from beings_warp.scene import rooms
from beings_warp.scene.manifest import WALLS, ManifestError, load_manifest

SMALL = rooms.RoomFamilyConfig(size=(6.0, 8.0))  # smaller rooms: the same rules, faster shortest paths
CASES = [("dev", 0, rooms.RoomFamilyConfig()), ("dev", 6, rooms.RoomFamilyConfig()), ("test", 2, SMALL), ("test", 3, SMALL), ("test", 4, SMALL)]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """{(split, index): (GeneratedRoom, loaded Manifest)} for CASES, written to one folder."""
    folder = tmp_path_factory.mktemp("rooms")
    out = {}
    for split, index, cfg in CASES:
        room = rooms.write_room(split, index, folder, cfg, picture=False)
        out[(split, index)] = (room, load_manifest(folder / f"{room.name}.toml"))
    return out


# ------------------------------------------------------------------ plain references
def point_box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Euclidean distance from points (N, 3) to the box [lo, hi] (0 inside)."""
    return np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)


def segment_points(a, b, step: float = 0.002) -> np.ndarray:
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = int(np.ceil(np.linalg.norm(b - a) / step)) + 1
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def box_bounds(m, box):
    c = np.array([box.centre[0], box.centre[1], m.room_min[2] + box.size[2] / 2])
    return c - np.array(box.size) / 2, c + np.array(box.size) / 2


def task_boxes(m, name):
    ids = set(m.tasks[name].obstacles)
    return list(m.boxes) + [b for b in m.obstacles if b.id in ids]


def free(m, name, points) -> np.ndarray:
    """Whether a ball of the robot radius at each point stays inside the room and off every box of the task."""
    p = np.atleast_2d(points)
    r = m.robot_radius
    ok = np.all((p >= np.array(m.room_min) + r) & (p <= np.array(m.room_max) - r), axis=1)
    for b in task_boxes(m, name):
        ok &= point_box_distance(p, *box_bounds(m, b)) >= r
    return ok


def gaps(m) -> list[tuple[int, float, float, float]]:
    """(thin axis, plane, along lo, along hi) between neighbouring partition boxes on one plane."""
    planes = {}
    for b in m.boxes:
        if b.cls == "partition":
            axis = int(np.argmin(b.size[:2]))
            lo, hi = box_bounds(m, b)
            planes.setdefault((axis, round(b.centre[axis], 4)), []).append((lo[1 - axis], hi[1 - axis]))
    out = []
    for (axis, plane), spans in planes.items():
        spans.sort()
        out += [(axis, plane, spans[k][1], spans[k + 1][0]) for k in range(len(spans) - 1) if spans[k + 1][0] > spans[k][1]]
    return out


def passes_doorway(m, waypoints) -> bool:
    for axis, plane, lo, hi in gaps(m):
        for a, b in itertools.pairwise(waypoints):
            if (a[axis] - plane) * (b[axis] - plane) < 0:
                t = (plane - a[axis]) / (b[axis] - a[axis])
                if lo <= a[1 - axis] + t * (b[1 - axis] - a[1 - axis]) <= hi:
                    return True
    return False


def turning(pose, k: int = 72) -> np.ndarray:
    return np.array([[pose[0], pose[1], pose[2], pose[3] + 2 * np.pi * i / k] for i in range(k)])


# ------------------------------------------------------------------ seeds
def test_seeds_are_disjoint_per_split_and_checked():
    dev = {rooms.split_seed("dev", i) for i in range(rooms.SPLIT_SIZE)}
    test = {rooms.split_seed("test", i) for i in range(rooms.SPLIT_SIZE)}
    assert len(dev) == len(test) == rooms.SPLIT_SIZE and not dev & test
    assert rooms.room_name("dev", 3) == "dev-003" and rooms.room_name("test", 1234) == "test-1234"
    for split, index in (("train", 0), ("dev", -1), ("dev", rooms.SPLIT_SIZE), ("dev", 1.5), ("dev", True)):
        with pytest.raises(ValueError, match="split|index"):
            rooms.split_seed(split, index)
    with pytest.raises(ValueError, match="RoomFamilyConfig.size"):
        rooms.RoomFamilyConfig(size=(8.0, 6.0))
    with pytest.raises(ValueError, match="RoomFamilyConfig.door_width"):
        rooms.RoomFamilyConfig(door_width=0.4)


def test_generator_is_deterministic_per_seed(generated):
    room, _ = generated[("test", 2)]
    again = rooms.room_manifest("test", 2, SMALL)
    assert again == room.text  # byte for byte
    texts = [r.text for r, _ in generated.values()]
    assert len(set(texts)) == len(texts)  # different seeds (of both splits), different rooms


def test_unsampleable_rooms_are_redrawn_a_bounded_number_of_times():
    cfg = rooms.RoomFamilyConfig(size=(6.0, 6.5), rules=rooms.TaskRules(hard_path=50.0), max_attempts=2, tries=2, path_checks=1)
    with pytest.raises(ValueError, match="after 2 attempts"):
        rooms.generate_room("dev", 0, cfg)


# ------------------------------------------------------------------ the family
def test_manifest_loads_to_the_generated_room(generated):
    for (split, index), (room, m) in generated.items():
        g = room.manifest
        for f in ("name", "room_min", "room_max", "floor", "ceiling", "walls", "pictures", "boxes", "obstacles", "search_min", "search_max",
                  "search_cell", "robot_radius", "camera", "tasks", "description", "seed", "splat_spacing", "occupancy"):
            assert getattr(m, f) == getattr(g, f), f
        assert m.seed == rooms.split_seed(split, index) and m.name == f"{split}-{index:03d}"


@pytest.mark.parametrize("key", [(s, i) for s, i, _ in CASES])
def test_layout_follows_the_family(generated, key):
    room, m = generated[key]
    cfg = next(c for s, i, c in CASES if (s, i) == key)
    size = np.array(m.room_max) - np.array(m.room_min)
    assert cfg.size[0] <= size[0] <= cfg.size[1] and cfg.size[0] <= size[1] <= cfg.size[1] and size[2] == cfg.height
    assert cfg.obstacles[0] <= len(m.obstacles) <= cfg.obstacles[1]
    assert all(b.size == (0.5, 0.5, 1.5) and b.cls == "obstacle" for b in m.obstacles)
    partitions = [b for b in m.boxes if b.cls == "partition"]
    assert all(b.size[2] == size[2] for b in partitions)  # full height
    doors = gaps(m)
    assert len(doors) == room.sub_rooms - 1
    assert all(hi - lo == pytest.approx(cfg.door_width) for _, _, lo, hi in doors)
    if room.sub_rooms == 1:
        assert len(m.obstacles) >= 3
    if max(size[:2]) < cfg.small_room:
        assert room.sub_rooms >= 2
    walls = {}
    for p in m.pictures:
        walls.setdefault(p.image, set()).add(p.wall)
    assert max(len(w) for w in walls.values()) >= 2  # one picture on several walls
    plain = [w for w in WALLS if m.walls[w].texture is None]
    assert cfg.plain_walls[0] <= len(plain) <= cfg.plain_walls[1]
    assert set(m.tasks) == {"easy", "medium", "hard"}
    assert all(t.obstacles == tuple(b.id for b in m.obstacles) for t in m.tasks.values())


@pytest.mark.parametrize("key", [(s, i) for s, i, _ in CASES])
def test_every_instance_obeys_its_difficulty(generated, key):
    from beings_warp.evaluation.instances import difficulty_violations

    _, m = generated[key]
    camera = Camera.from_fov(m.camera.width, m.camera.height, m.camera.fov)
    for name, task in m.tasks.items():
        gt = GroundTruth(m, name, camera)
        s, g = np.array(task.start), np.array(task.goal)
        assert free(m, name, s[:3])[0] and free(m, name, g[:3])[0], name
        assert 1.0 - 1e-9 <= s[2] <= 1.2 + 1e-9 and 1.0 - 1e-9 <= g[2] <= 1.2 + 1e-9
        # the goal faces a textured surface: over half its view on pictures or textured walls / boxes
        labels = gt.semantic_render(g, 40, 30).ravel()
        textured = {p.id for p in m.pictures} | {f"wall_{w}" for w in WALLS if m.walls[w].texture is not None}
        textured |= {b.id for b in task_boxes(m, name) if b.material.texture is not None}
        assert np.mean([gt.names[k] in textured for k in labels]) >= 0.5, name
        views = gt.goal_in_view(turning(s))
        path = gt.shortest_path()
        assert f"C* = {path.cost:.1f}" in task.description and f"shortest path {path.length:.2f} m" in task.description
        if name == "easy":
            assert np.linalg.norm(g[:3] - s[:3]) <= 2.0
            assert free(m, name, segment_points(s[:3], g[:3])).all()  # nothing between
            assert not views[0] and views.any()  # out of view at the start yaw, in view after turning
        elif name == "medium":
            assert 3.0 <= path.length <= 6.0
            between = [b.id for b in task_boxes(m, name) if b.cls != "partition" and point_box_distance(segment_points(s[:3], g[:3]), *box_bounds(m, b)).min() < m.robot_radius]
            assert between, "no obstacle between start and goal"
        else:
            assert path.length > 8.0
            assert not views.any()
            assert len(task.obstacles) >= 3 or passes_doorway(m, path.waypoints)
        assert difficulty_violations(gt, path=path) == []


def test_rule_checks_report_broken_instances(generated):
    """difficulty_violations names what a moved start breaks: easy from far away, hard from its own goal."""
    from dataclasses import replace

    from beings_warp.evaluation.instances import difficulty_violations

    _, m = generated[("test", 3)]
    camera = Camera.from_fov(m.camera.width, m.camera.height, m.camera.fov)
    easy = m.tasks["easy"]
    hard = m.tasks["hard"]
    swapped = replace(m, tasks={"easy": replace(easy, start=hard.start), "hard": replace(hard, start=hard.goal)})
    v = difficulty_violations(GroundTruth(swapped, "easy", camera))
    assert any("distance" in x for x in v)
    v = difficulty_violations(GroundTruth(swapped, "hard", camera))
    assert any("shortest path" in x for x in v) and any("in view" in x for x in v)
    with pytest.raises(ValueError, match="difficulty"):
        difficulty_violations(GroundTruth(m, "easy", camera), "trivial")


def test_room_builds_and_has_its_labels(generated, tmp_path, monkeypatch):
    from beings_warp.evaluation import catalog

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    _, m = generated[("dev", 6)]
    field = catalog.load(m.path, spacing=0.2)
    splats = field.splats("hard")
    assert splats.scene.num_gaussians > 1000
    present = {splats.names[k] for k in np.unique(splats.labels)}
    assert {b.id for b in m.boxes + m.obstacles} <= present and {p.id for p in m.pictures} <= present
    assert "partition" in set(splats.classes)


# ------------------------------------------------------------------ files, catalog, CLI
def test_cli_generate_writes_refuses_and_forces(tmp_path, monkeypatch):
    import cv2

    from beings_warp.cli import main
    from beings_warp.evaluation import catalog

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    folder = rooms.default_folder()
    assert folder == tmp_path / "cache" / "rooms"
    with pytest.raises(ManifestError, match="beings scene generate --split dev --start 0 --count 1"):
        catalog.load("dev-000")
    assert main(["scene", "generate", "--split", "dev", "--count", "1"]) == 0
    toml, png = folder / "dev-000.toml", folder / "dev-000.png"
    text = toml.read_text()
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 300
    assert (folder / "assets" / "hubble.jpg").is_file()
    assert catalog.load("dev-000").manifest.text == text  # found by name
    stamp = (toml.stat().st_mtime_ns, png.stat().st_mtime_ns)
    assert main(["scene", "generate", "--split", "dev", "--count", "1"]) == 2  # refuses to overwrite
    assert (toml.stat().st_mtime_ns, png.stat().st_mtime_ns) == stamp
    assert main(["scene", "generate", "--split", "dev", "--count", "1", "--force"]) == 0
    assert toml.read_text() == text and toml.stat().st_mtime_ns != stamp[0]
    assert main(["scene", "generate", "--split", "train"]) == 2
    assert main(["scene", "generate", "--count", "0"]) == 2
    assert not [p for p in os.listdir(folder) if p.startswith(".")]  # no drafts left
    before = toml.stat().st_mtime_ns
    assert rooms.ensure_rooms("dev", [0]) == [toml] and toml.stat().st_mtime_ns == before  # kept as it is


def test_ensure_rooms_writes_missing(generated, tmp_path):
    paths = rooms.ensure_rooms("test", [4], tmp_path, SMALL)
    assert paths == [tmp_path / "test-004.toml"] and not (tmp_path / "test-004.png").exists()
    assert load_manifest(paths[0]).text == generated[("test", 4)][0].text
