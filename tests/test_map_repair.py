"""Map repair from the robot's depth (map_repair.py): the voxels rays pass and hit against a plain enumeration, a
grid less some splats against the grid built from the others, and a floater in front of a wall seen through."""

import numpy as np
import pytest

from beings_warp.navigation.map_repair import SeeThroughConfig, SeeThroughRepair, box_sums, ray_voxels, seen_through
from beings_warp.render.camera import Camera
from beings_warp.scene.gaussians import GaussianScene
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
    # a depth image that stops at the floater (the world has it) drops nothing
    fresh = SeeThroughRepair(occ, SeeThroughConfig(enabled=True, stride=2))
    assert fresh.observe(np.full((48, 64), 1.4), pose, camera) is None and not fresh.dropped.any()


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
