"""Map repair from the robot's depth (map_repair.py): the voxels rays pass and hit against a plain enumeration, a
grid less some splats against the grid built from the others, and a floater in front of a wall seen through."""

import numpy as np
import pytest

from beings_warp.navigation.map_repair import SeeThroughConfig, SeeThroughRepair, box_sums, hits_on, ray_passes, ray_voxels, seen_through, whitening
from beings_warp.render.camera import Camera
from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat
from beings_warp.scene.occupancy import Occupancy, OccupancyConfig

ROOM = (np.array([-1.0, -3.0, -0.5]), np.array([4.0, 3.0, 2.5]))


def _scene(means, sigma, opacity) -> GaussianScene:
    g = len(means)
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (g, 1))
    return GaussianScene.from_arrays(np.asarray(means, float), np.repeat(np.asarray(sigma, float)[:, None], 3, 1), quats,
                                     np.asarray(opacity, float), np.full((g, 3), 0.5))


def _wall_and_floater():
    """A wall of small opaque splats in the plane x = 2 (y in [-1.5, 1.5], z in [0.2, 2.0]) and one floater at
    (1, 0, 1) of sigma 0.15 and opacity 0.6."""
    ys, zs = np.meshgrid(np.arange(-1.5, 1.51, 0.05), np.arange(0.2, 2.01, 0.05), indexing="ij")
    wall = np.stack([np.full(ys.size, 2.0), ys.ravel(), zs.ravel()], 1)
    means = np.concatenate([wall, [[1.0, 0.0, 1.0]]])
    sigma = np.r_[np.full(len(wall), 0.03), 0.15]
    opacity = np.r_[np.full(len(wall), 0.98), 0.6]
    return _scene(means, sigma, opacity), len(wall)


def test_ray_voxels_match_an_enumeration_of_the_points_every_half_voxel():
    rng = np.random.default_rng()
    shape, voxel, origin = (12, 10, 8), 0.1, np.array([-0.6, -0.5, -0.4])
    o = rng.uniform(-0.2, 0.2, 3)
    d = rng.normal(size=(40, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = rng.uniform(0.05, 1.2, 40)
    h[::7] = 0.0  # no surface
    max_range, margin = 0.9, 0.15
    passed, hit = ray_voxels(o, d, h, origin, voxel, shape, max_range, margin)
    want_pass, want_hit = {}, []
    for n in range(len(d)):
        end = (h[n] if 0 < h[n] <= max_range else max_range) - margin
        seen = set()
        k = 0
        while k * voxel / 2 <= end + 1e-12:
            ijk = tuple(int(v) for v in np.floor((o + k * voxel / 2 * d[n] - origin) / voxel))
            if all(0 <= a < b for a, b in zip(ijk, shape)):
                seen.add(np.ravel_multi_index(ijk, shape))
            k += 1
        for f in seen:
            want_pass[f] = want_pass.get(f, 0) + 1
        if 0 < h[n] <= max_range:
            ijk = tuple(int(v) for v in np.floor((o + h[n] * d[n] - origin) / voxel))
            if all(0 <= a < b for a, b in zip(ijk, shape)):
                want_hit.append(np.ravel_multi_index(ijk, shape))
    got = np.bincount(passed, minlength=int(np.prod(shape)))
    want = np.zeros_like(got)
    for f, c in want_pass.items():
        want[f] = c
    np.testing.assert_array_equal(got, want)
    assert sorted(hit.tolist()) == sorted(want_hit)
    assert seen_through(np.array([3, 3, 2, 5]), np.array([0, 1, 0, 1]), 3, 0).tolist() == [True, False, False, False]
    assert seen_through(np.array([3, 3, 2, 5]), np.array([0, 1, 0, 2]), 3, 1).tolist() == [True, True, False, False]
    for bad in ({"stride": 0}, {"margin": -1.0}, {"hit_sigmas": 0.0}, {"max_range": float("nan")}):
        with pytest.raises(ValueError, match="SeeThroughConfig"):
            SeeThroughConfig(**bad)


def test_ray_passes_and_hits_match_a_dense_walk_along_each_ray():
    """The least Mahalanobis distance of a ray's line to a splat, and where along it, against the ray sampled every
    millimetre; hits against the definition |S^-1 R^T (x - mu)| <= k."""
    rng = np.random.default_rng()
    k, n = 10, 24
    means = rng.uniform(-1.0, 1.0, (k, 3)) + np.array([2.5, 0.0, 0.0])
    scales = rng.uniform(0.05, 0.4, (k, 3))
    quats = rng.normal(size=(k, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    o = np.zeros(3)
    d = rng.normal(size=(n, 3)) * np.array([0.3, 1.0, 1.0]) + np.array([1.0, 0.0, 0.0])
    d[:k] = means + rng.normal(0.0, 0.1, (k, 3))  # some rays at the splats, so that some pass
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ends = rng.uniform(0.5, 5.0, n)
    near = 0.2
    whiten = whitening(scales, quats)
    got = ray_passes(o, d, ends, means, whiten, near)
    t = np.arange(-2.0, 8.0, 0.001)
    want, close = np.zeros(k, int), np.zeros(k, bool)
    for i in range(k):
        r = quat_to_rotmat(quats[i])
        for j in range(n):
            m2 = np.sum(((o + t[:, None] * d[j] - means[i]) @ r / scales[i]) ** 2, axis=1)  # |S^-1 R^T x|^2, rows
            b = int(np.argmin(m2))
            close[i] |= abs(m2[b] - 1.0) < 1e-3 or min(abs(t[b] - near), abs(t[b] - ends[j])) < 2e-3  # beyond the walk's resolution
            want[i] += m2[b] <= 1.0 and near <= t[b] <= ends[j]
    np.testing.assert_array_equal(got[~close], want[~close])
    assert want[~close].sum() > 0
    pts = means[0] + rng.normal(size=(50, 3)) * scales[0] * 2.0
    r = quat_to_rotmat(quats[0])
    want_hits = int(np.sum(np.sum((((pts - means[0]) @ r) / scales[0]) ** 2, axis=1) <= 9.0))
    assert hits_on(pts, means[:1], whiten[:1], 3.0)[0] == want_hits


def test_the_candidates_miss_no_splat_a_ray_passes(one_device):
    """One image's passes through the repair (candidates by voxel) against every splat tested against every ray."""
    from beings_warp.baselines.observed_grid import back_project

    rng = np.random.default_rng()
    g = 400
    means = rng.uniform(ROOM[0] + 0.3, ROOM[1] - 0.3, (g, 3))
    scene = _scene(means, rng.uniform(0.02, 0.3, g), np.full(g, 0.9))
    occ = Occupancy.from_splats(scene, 0.25, 0.1, device=one_device, config=OccupancyConfig.exact(bound="room"), room=ROOM)
    camera = Camera.from_fov(64, 48, 90.0)
    pose = np.array([-0.8, 0.0, 1.0, rng.uniform(-0.5, 0.5)])
    depth = rng.uniform(0.5, 6.0, (48, 64))
    cfg = SeeThroughConfig(enabled=True, stride=2)
    repair = SeeThroughRepair(occ, cfg)
    repair.observe(depth, pose, camera)
    o, d, dist = back_project(depth, camera, pose, cfg.stride)
    hit = (dist > 0) & (dist <= cfg.max_range)
    want = ray_passes(o, d, np.where(hit, dist, cfg.max_range) - cfg.margin, repair.means, repair.whiten, cfg.near)
    np.testing.assert_array_equal(repair.passes, want)
    assert want.sum() > 0


def test_box_sums_add_the_neighbourhood_of_every_voxel():
    rng = np.random.default_rng()
    counts = rng.integers(0, 5, (7, 6, 5))
    for c in (0, 1, 2):
        got = box_sums(counts, c)
        for i, j, k in np.ndindex(counts.shape):
            assert got[i, j, k] == counts[max(i - c, 0):i + c + 1, max(j - c, 0):j + c + 1, max(k - c, 0):k + c + 1].sum()


def test_a_grid_less_some_splats_is_the_grid_of_the_others(device):
    rng = np.random.default_rng()
    g = 60
    means = rng.uniform(ROOM[0] + 0.5, ROOM[1] - 0.5, (g, 3))
    scene = _scene(means, rng.uniform(0.02, 0.2, g), rng.uniform(0.55, 1.0, g))
    cfg = OccupancyConfig.exact(bound="room")
    occ = Occupancy.from_splats(scene, 0.25, 0.1, device=device, config=cfg, room=ROOM)
    drop = rng.random(g) < 0.4
    kept = _scene(means[~drop], scene.scales[~drop, 0], scene.opacities[~drop])
    want = Occupancy.from_splats(kept, 0.25, 0.1, device=device, config=cfg, room=ROOM)
    less = occ.without(drop)
    np.testing.assert_array_equal(less.host_grid(), want.host_grid())
    assert less.dropped == int(drop.sum()) and len(less.obstacle_means) == g - int(drop.sum())
    assert occ.host_grid().sum() >= less.host_grid().sum() and occ.dropped == 0  # the first grid is left as it was
    with pytest.raises(ValueError, match="obstacle splats"):
        occ.without(np.zeros(g + 1, dtype=bool))
    # a carved grid's bound (outside the room box, no camera ray through it) stays occupied however many splats go
    cams = np.array([[ROOM[1][0] + 1.0, 0.0, 1.0], [ROOM[0][0] - 1.0, 0.5, 1.2]])  # outside the room: the grid grows to hold them
    carved = Occupancy.from_splats(scene, 0.25, 0.1, device=device, config=OccupancyConfig.exact(bound="room"), room=ROOM, camera_centres=cams)
    bound = carved.bound_grid
    assert bound.any() and (carved.without(np.ones(g, dtype=bool)).host_grid() > 0)[bound].all()


def test_a_floater_the_robot_sees_through_is_dropped_and_the_wall_behind_it_stays(device):
    scene, walls = _wall_and_floater()
    occ = Occupancy.from_splats(scene, 0.25, 0.1, device=device, config=OccupancyConfig.exact(bound="room"), room=ROOM)
    floater, wall_point = np.array([[1.0, 0.0, 1.0]]), np.array([[2.0, 0.3, 1.1]])
    assert occ.occupied(floater)[0] and occ.occupied(wall_point)[0]
    camera = Camera.from_fov(64, 48, 90.0)
    pose = np.array([-0.5, 0.0, 1.0, 0.0])  # looking along +x at the wall 2.5 m ahead: camera depth 2.5 at every pixel
    depth = np.full((48, 64), 2.5)
    repair = SeeThroughRepair(occ, SeeThroughConfig(enabled=True, stride=2, min_passes=3))
    repaired = repair.observe(depth, pose, camera)
    assert repaired is not None and repair.dropped[walls:].all() and not repair.dropped[:walls].any()
    assert not repaired.occupied(floater)[0] and repaired.occupied(wall_point)[0]
    assert occ.occupied(floater)[0]  # the map's own grid is unchanged
    assert repair.observe(depth, pose, camera) is None  # nothing new dropped
    # the floater there after all (the depth now ends on it): it comes back
    back = repair.observe(np.full((48, 64), 1.5), pose, camera)
    assert back is not None and not repair.dropped.any() and back.occupied(floater)[0]
    # a depth image that stops at the floater (the world has it) drops nothing
    fresh = SeeThroughRepair(occ, SeeThroughConfig(enabled=True, stride=2))
    assert fresh.observe(np.full((48, 64), 1.5), pose, camera) is None and not fresh.dropped.any()


def test_a_navigator_with_see_through_drops_a_floater_ahead_and_keeps_its_blocked_marks(one_device, tmp_path, monkeypatch):
    """The test field (0.3 m splats) mapped with one opaque-enough floater 1.2 m ahead of the Easy start: the robot,
    which sees the world (no floater), reports depth, and the floater leaves every planner's occupancy."""
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    import beings_warp.evaluation.catalog as scenes
    from beings_warp.evaluation.sim import SimulatedRobot
    from beings_warp.navigation.navigator import Navigator, NavigatorConfig
    from beings_warp.navigation.similarity import VladConfig

    field = scenes.load("test-field", spacing=0.3)
    m, start = field.manifest, np.array(field.task("easy").start, dtype=np.float64)
    ahead = start[:3] + 1.2 * np.array([np.cos(start[3]), np.sin(start[3]), 0.0])
    world = field.splats("easy").scene
    floater = _scene(ahead[None], np.array([0.15]), np.array([0.6]))
    sh = np.zeros((1, world.sh.shape[1], 3))
    floater = GaussianScene.from_arrays(floater.means, floater.scales, floater.quats, floater.opacities, sh)
    map_splats = GaussianScene.concatenate([world, floater])
    config = NavigatorConfig(vlad=VladConfig(fit_views=16, words=4), prior_yaws=4, see_through=SeeThroughConfig(enabled=True))
    occupancy = field.occupancy("easy", config.robot_radius, config.occupancy_voxel, device=one_device, scene=map_splats)
    assert occupancy.occupied(ahead[None])[0] and not field.occupancy("easy", device=one_device).occupied(ahead[None])[0]
    nav = Navigator(map_splats, field.goal_image("easy", one_device), field.camera, m.search_min, m.search_max, config, device=one_device,
                    occupancy=occupancy)
    robot = SimulatedRobot(field, "easy", device=one_device)
    image = robot.observe()
    assert nav.wants_depth
    with pytest.raises(ValueError, match="depth image"):
        nav.step(image, robot.pose)
    mark = start[:3] + np.array([0.0, 0.0, 0.3])
    nav.mpc.mark_blocked(mark[None], start)
    nav.step(image, robot.pose, depth=robot.last_depth)
    assert nav.repair.dropped[-1] and not nav.repair.dropped[:-1].any()
    for occ in (nav.occupancy, nav.last_mile.occupancy, nav.mpc.occupancy):
        assert not occ.occupied(ahead[None])[0]
    assert nav.mpc.occupancy.occupied(mark[None])[0] and not nav.occupancy.occupied(mark[None])[0]  # the MPC's mark made again
    assert occupancy.occupied(ahead[None])[0]  # the grid it was given is unchanged


def _box_depth(camera, pose, boxes, floor: bool):
    """Camera depth of axis-aligned boxes (lo, hi) and the floor z = 0, by ray-box slabs: a depth sensor's exact
    geometry, not the splats'."""
    from beings_warp.baselines.observed_grid import back_project

    o, d, norm = back_project(np.ones((camera.height, camera.width)), camera, pose, 1)
    t = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in boxes:
            t1, t2 = (lo - o) / d, (hi - o) / d
            tn, tf = np.nanmax(np.minimum(t1, t2), 1), np.nanmin(np.maximum(t1, t2), 1)
            ok = (tn <= tf) & (tn > 0) & (tn < t)
            t[ok] = tn[ok]
        if floor:
            tz = -o[2] / d[:, 2]
            ok = (d[:, 2] < 0) & (tz < t)
            t[ok] = tz[ok]
    return np.where(np.isfinite(t), t / norm, 0.0).reshape(camera.height, camera.width)


def _surface_splats(lo, hi, step=0.05, skip_bottom=True):
    g = np.stack(np.meshgrid(*[np.arange(lo[i], hi[i] + 1e-9, step) for i in range(3)], indexing="ij"), -1).reshape(-1, 3)
    s = g[np.any(np.isclose(g, lo) | np.isclose(g, hi), axis=1)]
    return s[~np.isclose(s[:, 2], lo[2])] if skip_bottom else s


def test_a_map_that_is_the_world_keeps_its_obstacles_against_exact_geometry(one_device):
    """A 1.5 m box of 0.03 m splats on a floor, seen from 2 m at 1.1 m from five places, and a wall 0.3 m beside the
    robot seen along its length: depth from the exact boxes (rays graze the splats' fringes). The box's occupied
    cells at the robot's height shrink by at most a few, the wall and the floor lose nothing."""
    room = (np.array([-1.0, -3.0, -0.5]), np.array([6.0, 3.0, 2.5]))
    lo, hi = np.array([2.0, -0.25, 0.0]), np.array([2.5, 0.25, 1.5])
    box = _surface_splats(lo, hi)
    fx, fy = np.meshgrid(np.arange(-0.5, 5.5, 0.05), np.arange(-2.0, 2.01, 0.05), indexing="ij")
    floor = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], 1)
    means = np.concatenate([box, floor])
    scene = _scene(means, np.full(len(means), 0.03), np.full(len(means), 0.98))
    occ = Occupancy.from_splats(scene, 0.25, 0.1, device=one_device, config=OccupancyConfig.exact(bound="room"), room=room)
    camera = Camera.from_fov(160, 120, 90.0)
    dense = SeeThroughConfig(enabled=True, stride=2)  # 80 x 60 rays: more grazing rays than the default's 1,200
    repair = SeeThroughRepair(occ, dense)
    for y in np.linspace(-0.5, 0.5, 5):
        pose = np.array([0.0, y, 1.1, 0.0])
        repair.observe(_box_depth(camera, pose, [(lo, hi)], floor=True), pose, camera)
    assert not repair.dropped[len(box):].any()  # the floor
    after = occ.without(repair.dropped)
    cells = np.array([[x, y, 1.1] for x in np.arange(1.65, 2.96, 0.1) for y in np.arange(-0.65, 0.66, 0.1)])
    before_n, after_n = int(occ.occupied(cells).sum()), int(after.occupied(cells).sum())
    assert before_n == 120 and after_n >= 115, (before_n, after_n)
    wlo, whi = np.array([1.0, 0.3, 0.0]), np.array([4.0, 0.35, 2.0])
    wall = _surface_splats(wlo, whi, skip_bottom=False)
    wocc = Occupancy.from_splats(_scene(wall, np.full(len(wall), 0.03), np.full(len(wall), 0.98)), 0.25, 0.1, device=one_device,
                                 config=OccupancyConfig.exact(bound="room"), room=room)
    wrepair = SeeThroughRepair(wocc, dense)
    pose = np.array([0.0, 0.0, 1.1, 0.0])
    wrepair.observe(_box_depth(camera, pose, [(wlo, whi)], floor=False), pose, camera)
    assert not wrepair.dropped.any()
