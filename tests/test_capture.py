"""`beings scene import`: camera files, the up axis, floor and scale of a capture, the manifest it writes, bad input.

The captures are synthetic (tests/fixtures_capture.py): metric scenes moved into trainers' frames by a known
similarity, so every recovered quantity has a truth. Tolerances: the up axis within 1 degree, the floor within 2 cm
(4 cm on an object with no ground, whose floor is its lowest splats), the scale within 1 % (2 % on the object).
"""

import json
import math

import cv2
import numpy as np
import pytest
from fixtures_capture import ROOM, big_splat_capture, object_capture, room_capture, write_colmap_text, write_transforms_json

from beings_warp.scene.capture import (
    CaptureError,
    ImportConfig,
    angle_between,
    apply,
    import_capture,
    read_cameras,
    read_colmap_model,
    world_cameras,
)
from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.manifest import ManifestError, load_manifest
from beings_warp.scene.occupancy import FreeSpaceRule

UP_DEG, FLOOR_M = 1.0, 0.02
ROOM_X, ROOM_Y = (ROOM[0][0], ROOM[1][0]), (ROOM[0][1], ROOM[1][1])


def metres(result, cap, world_points: np.ndarray) -> np.ndarray:
    """True world points (metres) through the PLY frame into the import's world frame, in metres (its units are
    s_rec PLY units: metres = its coordinates / (s_rec S), S the PLY's units per metre)."""
    return apply(result.world_from_ply, cap.to_ply(world_points)) / (result.scale * cap.units_per_metre)


def floor_error(result, cap, half=(2.9, 3.9)) -> float:
    """The largest |z| (metres) of the true floor's corners in the import's world frame."""
    corners = np.array([[x, y, 0.0] for x in (-half[0], half[0]) for y in (-half[1], half[1])])
    return float(np.abs(metres(result, cap, corners)[:, 2]).max())


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    return room_capture(tmp_path_factory.mktemp("room"), seed=11)


@pytest.fixture(scope="module")
def figure(tmp_path_factory):
    return object_capture(tmp_path_factory.mktemp("figure"), seed=5)


# ------------------------------------------------------------------ camera files
def _check_poses(poses, cap, intrinsics=True):
    assert tuple(n.rsplit("/", 1)[-1] for n in poses.names) == cap.names  # transforms.json keeps its file_path
    scale = cap.units_per_metre
    np.testing.assert_allclose(poses.ply_from_camera[:, :3, :3], cap.ply_cameras[:, :3, :3], atol=1e-9)
    np.testing.assert_allclose(poses.centres, cap.ply_cameras[:, :3, 3], atol=1e-9 * scale * 100)
    if intrinsics:
        np.testing.assert_allclose(poses.fx, cap.fx)
        np.testing.assert_allclose(poses.fy, cap.fy)
        np.testing.assert_allclose(poses.cx, cap.width / 2)
        np.testing.assert_allclose(poses.width, cap.width)
        np.testing.assert_allclose(poses.height, cap.height)


def test_each_camera_format_gives_the_poses_it_was_written_with(room, figure, tmp_path):
    _check_poses(read_cameras(figure.cameras["inria"]), figure)
    _check_poses(read_cameras(room.cameras["transforms"]), room)
    _check_poses(read_cameras(write_transforms_json(tmp_path / "per_frame.json", room, per_frame=True)), room)
    _check_poses(read_cameras(room.cameras["colmap_txt"]), room)
    _check_poses(read_cameras(room.cameras["colmap_txt"] / "images.txt"), room)  # a file of the model works too
    _check_poses(read_cameras(room.cameras["colmap_bin"]), room)
    for model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "OPENCV"):
        poses = read_colmap_model(write_colmap_text(tmp_path / model, room, model=model))
        _check_poses(poses, room, intrinsics=False)
        np.testing.assert_allclose(poses.fx, room.fx)
        np.testing.assert_allclose(poses.cy, room.height / 2)
    # the OpenCV axes: a camera's -y is the world's up (within the hand-held roll and pitch), +z its view
    ups = read_cameras(room.cameras["transforms"]).ups
    assert np.all(np.degrees(np.arccos(np.clip(ups @ room.up_ply, -1, 1))) < 11.0)


def test_the_cameras_world_poses_follow_the_manifest(room, tmp_path):
    result = import_capture(room.ply, tmp_path / "room.toml", room.cameras["colmap_txt"], ImportConfig(camera_height=1.5))
    m = load_manifest(result.manifest)
    assert m.ply_cameras is not None and m.ply_cameras.resolve() == room.cameras["colmap_txt"].resolve()
    wc = world_cameras(m)
    true_heights = room.world_cameras[:, 2, 3] * 1.5 / np.median(room.world_cameras[:, 2, 3])  # the scale makes the median 1.5 m
    np.testing.assert_allclose(wc[:, 2, 3], true_heights, atol=FLOOR_M)
    assert np.all(np.abs(wc[:, :3, :3].transpose(0, 2, 1) @ wc[:, :3, :3] - np.eye(3)) < 1e-9)  # rigid, metric


# ------------------------------------------------------------------ up, floor, scale
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_up_and_floor_of_a_room_with_and_without_cameras(tmp_path, seed):
    cap = room_capture(tmp_path, seed=seed)
    for cameras in (None, cap.cameras["transforms"]):
        result = import_capture(cap.ply, tmp_path / f"r{cameras is None}.toml", cameras)
        assert angle_between(result.floor.up, cap.up_ply) < UP_DEG, result.floor.how
        assert floor_error(result, cap) < FLOOR_M, result.floor.how
        assert result.floor.plane
        assert any("assuming the PLY is in metres" in w for w in result.warnings)  # no scale given
        assert result.sigmas == 2 and len(result.free_space.tried) == 1 and result.free_space.assumed_units  # measured, never lowered


@pytest.mark.parametrize("seed", [0, 1])
def test_up_and_floor_of_an_object_with_and_without_cameras(tmp_path, seed):
    cap = object_capture(tmp_path, seed=seed, ground=True)
    for cameras in (None, cap.cameras["inria"]):
        result = import_capture(cap.ply, tmp_path / f"o{cameras is None}.toml", cameras)
        assert angle_between(result.floor.up, cap.up_ply) < UP_DEG, result.floor.how
        assert floor_error(result, cap, half=(0.8, 0.8)) < FLOOR_M


def test_an_object_with_no_ground_needs_cameras_or_up(tmp_path):
    cap = object_capture(tmp_path, seed=3, ground=False)
    for cameras, up in ((cap.cameras["inria"], None), (None, "+y")):
        result = import_capture(cap.ply, tmp_path / f"n{up}.toml", cameras, ImportConfig(up=up))
        assert angle_between(result.floor.up, cap.up_ply) < UP_DEG
        assert floor_error(result, cap, half=(0.05, 0.05)) < 0.04  # its feet (the lowest 1 % of its splats: 3 cm at worst over 25 seeds)
        assert not result.floor.plane
    guess = import_capture(cap.ply, tmp_path / "guess.toml")  # splats alone: no floor plane, and it says so
    assert any("no floor plane" in w for w in guess.warnings)


def test_camera_height_sets_the_scale(room, figure, tmp_path):
    for cap, cams, tol in ((room, room.cameras["transforms"], 0.01), (figure, figure.cameras["inria"], 0.02)):
        true_median = float(np.median(cap.world_cameras[:, 2, 3]))
        result = import_capture(cap.ply, tmp_path / "s.toml", cams, ImportConfig(camera_height=true_median))
        assert result.scale * cap.units_per_metre == pytest.approx(1.0, rel=tol)
        assert not any("assuming" in w for w in result.warnings)
        assert result.sigmas == 2 and result.free_space.met and len(result.free_space.tried) == 1  # small splats: the default kept
    result = import_capture(room.ply, tmp_path / "given.toml", None, ImportConfig(scale=1 / room.units_per_metre))
    assert result.scale == pytest.approx(1 / room.units_per_metre)
    with pytest.raises(CaptureError, match="--camera-height needs --cameras"):
        import_capture(room.ply, tmp_path / "x.toml", None, ImportConfig(camera_height=1.5))
    with pytest.raises(CaptureError, match="not both"):
        ImportConfig(scale=2.0, camera_height=1.5)


# ------------------------------------------------------------------ the manifest
def test_the_written_manifest_loads_and_its_room_box_holds_the_room(room, tmp_path):
    out = tmp_path / "scenes" / "room.toml"
    result = import_capture(room.ply, out, room.cameras["transforms"], ImportConfig(camera_height=float(np.median(room.world_cameras[:, 2, 3]))))
    m = load_manifest(out)
    assert m.ply_path.resolve() == room.ply.resolve() and m.name == "room"
    assert (m.camera.near, m.camera.far) == (0.2, 1000.0)
    assert m.camera.width == 320 and m.camera.height == 180 and m.camera.fov == pytest.approx(math.degrees(2 * math.atan(960 / 1400)), abs=1e-3)
    lo, hi = np.array(m.room_min), np.array(m.room_max)
    corners = np.array([[x, y, z] for x in ROOM_X for y in ROOM_Y for z in (0.0, 2.6)])
    world = metres(result, room, corners)
    assert np.all(world >= lo - 0.1) and np.all(world <= hi + 0.1)  # the room box holds the room ...
    size, true = np.sort(hi[:2] - lo[:2]), np.sort(world.max(axis=0)[:2] - world.min(axis=0)[:2])
    assert np.all(size <= true + 0.3) and hi[2] - lo[2] == pytest.approx(2.6, abs=0.1)  # ... and little more (walls lined up with x, y)
    slo, shi = np.array(m.search_min), np.array(m.search_max)
    assert np.all(slo >= lo) and np.all(shi <= hi) and slo[2] < 1.5 < shi[2]
    text = out.read_text()
    assert "# [tasks.capture]" in text and "world_from_ply" in text
    assert m.occupancy.max_sigma == pytest.approx(3 * 0.12, rel=0.02)  # 3 x the surfaces' 0.12 m (the scale within 1 %)
    free = result.free_space  # the room of 0.12 m splats leaves most of its search box free at the default sigmas
    assert m.occupancy.sigmas == 2 == result.sigmas and free.met and free.tried == ((2.0, free.share),) and free.share > 0.6
    assert f"# sigmas: 2 leaves {100 * free.share:.3g} % of the search box's voxels (0.1 m) at z = " in text and "sigmas = 2\n" in text
    assert next(t for t in result.summary() if t.startswith("free space ")).endswith("free at [occupancy] sigmas 2")
    assert "# max_sigma: max(0.25 m, 3 x 0.12" in text and "the median sigma_max of the 3781 splats of opacity >= 0.5" in text
    picture = cv2.imread(str(result.picture))
    assert picture is not None and picture.shape[1] > 400 and result.picture == out.with_suffix(".png")


def test_a_ply_manifest_may_leave_out_room_and_search(room, tmp_path):
    m = np.eye(4) / room.units_per_metre
    m[3, 3] = 1.0
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in m)
    (tmp_path / "bare.toml").write_text(f'name = "bare"\n[ply]\npath = "{room.ply.as_posix()}"\nworld_from_ply = [{rows}]\n')
    bare = load_manifest(tmp_path / "bare.toml")
    assert np.all(np.array(bare.search_min) >= bare.room_min) and np.all(np.array(bare.search_max) <= bare.room_max)
    assert np.prod(np.array(bare.room_max) - bare.room_min) > 50.0  # the 6 x 8 x 2.6 m room, tilted in this frame
    (tmp_path / "nosuch.toml").write_text('name = "x"\n[ply]\npath = "nope.ply"\n')
    with pytest.raises(ManifestError, match=r"nosuch\.toml: ply: \[room\] and \[search\] left out come from the splats.*nope\.ply: no such file"):
        load_manifest(tmp_path / "nosuch.toml")
    (tmp_path / "clip.toml").write_text(f'name = "c"\n[ply]\npath = "{room.ply.as_posix()}"\n[camera]\nnear = 5.0\nfar = 1.0\n')
    with pytest.raises(ManifestError, match=r"clip\.toml: camera\.far: must exceed camera\.near \(5\.0\), got 1\.0"):
        load_manifest(tmp_path / "clip.toml")
    (tmp_path / "nocams.toml").write_text(f'name = "c"\n[ply]\npath = "{room.ply.as_posix()}"\ncameras = "gone.json"\n')
    with pytest.raises(ManifestError, match=r"ply\.cameras: no such file or folder"):
        load_manifest(tmp_path / "nocams.toml")
    with pytest.raises(ManifestError, match=r"missing field room"):  # a built room still needs its [room]
        (tmp_path / "built.toml").write_text('name = "b"\n[search]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n')
        load_manifest(tmp_path / "built.toml")


def test_a_capture_of_large_surface_splats_keeps_its_walls(tmp_path, one_device):
    """The room with its surface splats 3 times larger (sigma 0.36 m, the ceiling's 0.45 m; the 5 oversized splats
    3..6 m), imported with --camera-height: [occupancy] max_sigma is max(0.25 m, 3 x the median sigma_max of the
    opaque splats) in the manifest's metres (computed here from the PLY and the import's scale), its derivation in a
    comment and in the summary; the planner's map keeps the walls (lines across the room at 1.5 m are occupied
    within 0.3 m of each wall) and drops the 5 oversized splats, where max_sigma 0.25 m drops every surface."""
    from beings_warp.evaluation import catalog

    cap = room_capture(tmp_path / "capture", seed=11, surface_scale=3.0)
    out = tmp_path / "big.toml"
    result = import_capture(cap.ply, out, cap.cameras["transforms"], ImportConfig(camera_height=1.5))
    ply = GaussianScene.from_ply(cap.ply)
    opaque = np.sort(ply.scales.max(axis=1)[ply.opacities >= 0.5].astype(np.float64) * result.scale)
    n = len(opaque)
    median = (opaque[(n - 1) // 2] + opaque[n // 2]) / 2
    assert 0.34 < median < 0.38  # the walls' 0.36 m
    field = catalog.load(out)
    assert field.manifest.occupancy.max_sigma == pytest.approx(max(0.25, 3 * median), rel=1e-3) == result.max_sigma
    assert f"max_sigma = {result.max_sigma:g}\n" in out.read_text() and f"3 x {median:.4g} m" in out.read_text()
    line = next(t for t in result.summary() if t.startswith("occupancy  "))
    assert f"max_sigma {result.max_sigma:g} m" in line and "median sigma_max" in line and "ignores the 5 opaque splats" in line

    frame = np.asarray(field.manifest.world_from_ply) @ cap.ply_from_world  # the true room's metres into the manifest's
    along_x = np.column_stack([np.linspace(-2.9, 2.9, 59), np.full(59, 2.5), np.full(59, 1.5)])
    along_y = np.column_stack([np.full(79, -2.0), np.linspace(-3.9, 3.9, 79), np.full(79, 1.5)])
    by_walls = np.concatenate([along_x[np.abs(along_x[:, 0]) > 2.7], along_y[np.abs(along_y[:, 1]) > 3.7]])
    points = by_walls @ frame[:3, :3].T + frame[:3, 3]
    lo, hi = np.array(field.manifest.room_min), np.array(field.manifest.room_max)
    assert np.all((points > lo) & (points < hi))  # inside the room box: occupied only where a splat marks them
    occ = field.occupancy(device=one_device)
    assert occ.counts["oversized"] == 5 and occ.counts["obstacles"] > 0.9 * n
    assert occ.occupied(points).all(), occ.explain(points[~occ.occupied(points)][0])
    text = out.read_text()
    (tmp_path / "absolute.toml").write_text(text.replace(f"max_sigma = {result.max_sigma:g}\n", "max_sigma = 0.25\n"))
    absolute = catalog.load(tmp_path / "absolute.toml").occupancy(device=one_device)
    assert absolute.counts["obstacles"] == 0 and not absolute.occupied(points).any()


def plain_free_share(occupancy, lo, hi, z: float, sigmas: float) -> float:
    """The free share by its definition, in float64: of the voxel centres c = origin + (i + 1/2) voxel with x, y in
    [lo, hi] in the layer holding z, those farther than r + sigmas sigma_max from every obstacle splat's mean."""
    o, v = occupancy.origin, occupancy.voxel
    axes = [o[a] + (np.arange(occupancy.host_grid().shape[a]) + 0.5) * v for a in (0, 1)]
    xs, ys = (c[(c >= lo[a]) & (c <= hi[a])] for a, c in enumerate(axes))
    zc = o[2] + (math.floor((z - o[2]) / v) + 0.5) * v
    centres = np.stack(np.meshgrid(xs, ys, [zc], indexing="ij"), -1).reshape(-1, 3)
    d = np.linalg.norm(centres[:, None, :] - occupancy.obstacle_means[None].astype(np.float64), axis=2)
    reach = occupancy.radius + sigmas * occupancy.obstacle_sigma.astype(np.float64)
    return float(np.mean(~np.any(d <= reach[None], axis=1)))


def test_a_capture_whose_large_splats_fill_the_room_gets_a_smaller_sigmas(tmp_path, one_device):
    """Issue 39's shop aisle (`big_splat_capture`, a fresh seed: opaque splats of median sigma 0.44 m): at the default
    2 sigma their reach fills the search box, so the import lowers [occupancy] sigmas to the first of 1.5, 1, 0.75,
    0.5 that leaves >= 20 % of the search box's voxels at camera height free, writes it with the share at each value
    tried, and says so; the planner's map of the written manifest (FieldScene.occupancy, the whole grid) has those
    shares (and the plain definition's), keeps the shelves and walls occupied and the aisle free."""
    from dataclasses import replace

    from beings_warp.evaluation import catalog

    seed = int(np.random.default_rng().integers(1 << 20))
    cap = big_splat_capture(tmp_path / "capture", seed=seed)
    out = tmp_path / "aisle.toml"
    result = import_capture(cap.ply, out, cap.cameras["transforms"], ImportConfig(camera_height=1.2, device=one_device))
    free, rule = result.free_space, FreeSpaceRule()
    assert free.met and free.sigmas < 2 and free.share >= rule.min_free, (seed, free)
    steps = [k for k, _ in free.tried]
    assert steps == list(rule.steps[: len(steps)]) and steps[-1] == free.sigmas, (seed, free)
    assert all(v < rule.min_free for _, v in free.tried[:-1]) and free.tried[0] == (2.0, 0.0), (seed, free)  # none free at the default
    assert free.z == pytest.approx(1.2, abs=0.02) and free.z_how == "the cameras' median height"
    field = catalog.load(out)
    m = field.manifest
    assert m.occupancy.sigmas == free.sigmas and m.occupancy.max_sigma == result.max_sigma
    text = out.read_text()
    shares = ", ".join(f"{k:g}: {'0 %' if v == 0 else f'{100 * v:.3g} %'}" for k, v in free.tried)
    assert f"# sigmas: lowered from 2 to {free.sigmas:g}" in text and f"at sigmas {shares} (wanted >= 20 %)" in text and f"sigmas = {free.sigmas:g}\n" in text
    line = next(t for t in result.summary() if t.startswith("free space "))
    assert f"free at [occupancy] sigmas {free.sigmas:g}: lowered from 2 (sigmas {shares}; wanted >= 20 %)" in line
    assert not any("free voxel" in w or "free at [occupancy]" in w for w in result.warnings)

    for k, share in free.tried:  # the whole grid, as a run builds it, at each value tried
        occ = catalog.FieldScene(replace(m, occupancy=replace(m.occupancy, sigmas=k))).occupancy(device=one_device)
        assert occ.free_share(m.search_min, m.search_max, free.z) == pytest.approx(share, abs=1e-3), (seed, k)
        assert plain_free_share(occ, m.search_min, m.search_max, free.z, k) == pytest.approx(share, abs=2e-3), (seed, k)
    occ = field.occupancy(device=one_device)
    frame = np.asarray(m.world_from_ply) @ cap.ply_from_world  # the true shop's metres into the manifest's
    (x0, y0, _), (x1, y1, _) = cap.room_lo, cap.room_hi
    line_along = lambda a, b, n, fixed, axis: np.insert(np.column_stack([np.linspace(a, b, n), np.full(n, 1.2)]), axis, fixed, axis=1)
    walls = [line_along(y0 + 0.1, y1 - 0.1, 59, x, 0) for x in (x0 + 0.1, x1 - 0.1)] + [line_along(x0 + 0.1, x1 - 0.1, 79, y, 1) for y in (y0 + 0.1, y1 - 0.1)]
    shelves = [line_along(-2.9, 2.9, 59, y, 1) for y in (-1.5, 1.5)]  # the shelf rows' middles (synthetic.BIG_SPLAT_SHELVES)
    aisle = line_along(-2.5, 2.5, 51, 0.0, 1)
    held = lambda p: occ.occupied(p @ frame[:3, :3].T + frame[:3, 3])
    # Holes where no opaque splat lies within r + sigmas sigma_max; a fresh seed's walls and shelves hold at least
    # (1,301 seeds: the least of the four walls 0.47, the walls' mean 0.71, the lesser shelf 0.75, the shelves' 0.87)
    wall_share = [held(w).mean() for w in walls]
    assert np.mean(np.concatenate([held(w) for w in walls])) >= 0.6 and min(wall_share) >= 0.3, (seed, wall_share)
    assert np.mean(np.concatenate([held(s) for s in shelves])) >= 0.75 and min(held(s).mean() for s in shelves) >= 0.55, (seed, free)
    assert held(aisle).mean() <= 0.1, seed


def test_an_import_whose_map_has_no_free_voxel_writes_it_and_warns_once(tmp_path, capsys):
    """Splats of median sigma 2 m: no sigmas tried frees a voxel of the search box at camera height; `beings scene
    import` still writes the manifest (sigmas kept at 2, the comment saying why) and prints one warning naming the
    values, no traceback; a narrower rule (one step) gives the same through the API."""
    pytest.importorskip("tyro")
    from beings_warp.cli import main

    cap = big_splat_capture(tmp_path / "capture", seed=1, median_sigma=2.0)
    out = tmp_path / "fog.toml"
    assert main(["scene", "import", str(cap.ply), "--cameras", str(cap.cameras["transforms"]), "--camera-height", "1.2", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "Traceback" not in printed.err + printed.out
    lines = [t for t in printed.err.splitlines() if "free voxel" in t]
    assert len(lines) == 1 and lines[0].startswith("warning: the planner's map has no free voxel among the search box's voxels (0.1 m) at z = 1.2"), printed.err
    assert "[occupancy] sigmas 2: 0 %, 1.5: 0 %, 1: 0 %, 0.75: 0 %, 0.5: 0 %; max_sigma " in lines[0] and "BlockedError" in lines[0]
    m = load_manifest(out)
    assert m.occupancy.sigmas == 2 and "# sigmas: kept at 2: no value tried frees any of" in out.read_text()
    assert "free space 0 % of the search box's voxels" in printed.out and "kept, no value tried frees any" in printed.out
    result = import_capture(cap.ply, tmp_path / "one.toml", cap.cameras["transforms"], ImportConfig(camera_height=1.2, free_space=FreeSpaceRule(steps=(2.0,))))
    assert result.sigmas == 2 and result.free_space.tried == ((2.0, 0.0),) and sum("no free voxel" in w for w in result.warnings) == 1


# ------------------------------------------------------------------ bad input
def test_bad_camera_files_get_one_clear_error(room, figure, tmp_path):
    with pytest.raises(CaptureError, match=r"nope\.json: no such file"):
        read_cameras(tmp_path / "nope.json")
    bad = tmp_path / "broken.json"
    bad.write_text('[{"id": 0, "position": [1, 2')
    with pytest.raises(CaptureError, match=r"broken\.json: not valid JSON \(.* at line 1 column \d+\)"):
        read_cameras(bad)
    cams = json.loads(figure.cameras["inria"].read_text())
    cams[3]["rotation"][0] = [1.0, 0.5, 0.0]
    (tmp_path / "skew.json").write_text(json.dumps(cams))
    with pytest.raises(CaptureError, match=r"skew\.json: \[3\]\.rotation: not a rotation: not orthonormal \(max \|R\^T R - I\| = .*\), got \[\[1\.0, 0\.5, 0\.0\]"):
        read_cameras(tmp_path / "skew.json")
    del cams[3]["rotation"]
    (tmp_path / "lacks.json").write_text(json.dumps(cams))
    with pytest.raises(CaptureError, match=r"lacks\.json: \[3\]\.rotation: missing"):
        read_cameras(tmp_path / "lacks.json")
    frames = json.loads(room.cameras["transforms"].read_text())
    frames["frames"][2]["transform_matrix"][0][0] *= 2.0
    (tmp_path / "transforms.json").write_text(json.dumps(frames))
    with pytest.raises(CaptureError, match=r"transforms\.json: frames\[2\]\.transform_matrix: not a rotation"):
        read_cameras(tmp_path / "transforms.json")
    model = write_colmap_text(tmp_path / "model", room)
    lines = (model / "images.txt").read_text().splitlines()
    lines[6] = " ".join(lines[6].split()[:8])  # the second image's pose line, its CAMERA_ID and NAME lost
    (model / "images.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(CaptureError, match=r"images\.txt: line 7: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME \(10 fields\), got 8"):
        read_cameras(model)
    (model / "images.txt").write_text("1 2 0 0 0 0 0 0 1 a.png\n\n")
    with pytest.raises(CaptureError, match=r"images\.txt: line 1: QW QX QY QZ is not a unit quaternion \(norm 2\)"):
        read_cameras(model)
    (model / "cameras.txt").write_text("1 PINHOLE 640 480 500 500 320\n")
    with pytest.raises(CaptureError, match=r"cameras\.txt: line 1: PINHOLE takes 4 parameters, got 3"):
        read_cameras(model)
    (model / "cameras.txt").unlink()
    with pytest.raises(CaptureError, match=r"cameras\.txt: no such file"):
        read_cameras(model)
    (tmp_path / "other.json").write_text('{"poses": []}')
    with pytest.raises(CaptureError, match=r"other\.json: neither a cameras\.json .* nor a transforms\.json"):
        read_cameras(tmp_path / "other.json")


# ------------------------------------------------------------------ the command line
def test_scene_import_end_to_end(room, tmp_path, capsys, one_device):
    pytest.importorskip("tyro")
    from beings_warp.cli import main

    out = tmp_path / "mine" / "room.toml"
    args = ["scene", "import", str(room.ply), "--cameras", str(room.cameras["colmap_bin"]), "--camera-height", "1.5", "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr()
    assert "room       " in printed.out and f"wrote      {out}" in printed.out
    assert "sigma over 1 m" in printed.err  # the fixture's oversized splats
    assert out.is_file() and out.with_suffix(".png").is_file()
    assert main(["scene", "info", str(out)]) == 0
    assert "clipped to 0.2..1000 m" in capsys.readouterr().out
    view = tmp_path / "view.png"
    assert main(["scene", "render", str(out), "--view", "0 0 1.5 0", "--out", str(view), "--device", one_device]) == 0
    assert cv2.imread(str(view)).shape == (180, 320, 3)
    capsys.readouterr()
    for bad, message in (
        (args, "exists (it may hold your edits); pass --force"),
        ([*args[:3], "--cameras", str(tmp_path / "none.json"), "--out", str(tmp_path / "a.toml")], "--cameras"),
        ([*args[:2], str(tmp_path / "none.ply"), "--out", str(tmp_path / "b.toml")], "none.ply: no such file"),
        ([*args, "--force", "--scale", "2"], "give --scale or --camera-height, not both"),
        ([*args[:3], "--up", "sideways", "--out", str(tmp_path / "c.toml")], "--up must be one of"),
        ([*args[:3], "--camera-height", "1.5", "--out", str(tmp_path / "d.toml")], "--camera-height needs --cameras"),
    ):
        assert main(bad) == 2, bad
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("beings: error: ") and message in err[0], err
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    assert main([*args[:3], "--cameras", str(broken), "--out", str(tmp_path / "e.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "broken.json: not valid JSON" in err[0]
    assert not (tmp_path / "e.toml").exists() and not [p.name for p in tmp_path.glob(".e.toml*")]  # no manifest, no draft left
    out.unlink()  # the picture alone stays: a new import there would overwrite it
    assert main(args) == 2 and "its picture" in capsys.readouterr().err and not out.exists()
    assert main([*args, "--force"]) == 0 and out.is_file()


def test_a_blender_style_transforms_json_takes_its_size_from_the_images(tmp_path):
    """A transforms.json with camera_angle_x but no w / h (Blender-style): the size comes from the first frame's image
    (its file_path without an extension), f_x = w / (2 tan(angle / 2)) (fresh size and angle)."""
    import json

    import cv2

    from beings_warp.scene.capture import read_transforms_json

    rng = np.random.default_rng()
    w, h, angle = int(rng.integers(40, 120)), int(rng.integers(30, 90)), float(rng.uniform(0.4, 1.6))
    (tmp_path / "train").mkdir()
    cv2.imwrite(str(tmp_path / "train" / "r_0.png"), np.zeros((h, w, 3), np.uint8))
    frames = [{"file_path": f"./train/r_{i}", "transform_matrix": np.eye(4).tolist()} for i in range(3)]
    (tmp_path / "transforms.json").write_text(json.dumps({"camera_angle_x": angle, "frames": frames}))
    poses = read_transforms_json(tmp_path / "transforms.json")
    assert np.all(poses.width == w) and np.all(poses.height == h)
    np.testing.assert_allclose(poses.fx, w / (2 * np.tan(angle / 2)), rtol=1e-12)
