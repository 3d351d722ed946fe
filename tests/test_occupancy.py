"""The planner's occupancy: the published rule on the test field and fresh random scenes (checked against plain
NumPy), floaters and oversized splats that do not block, free space carved along capture cameras' rays, the
room box as the unknown space's bound, the [occupancy] table, and one clear error for a blocked start, goal or
search box (never NaN weights)."""

import math

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.navigation.belief import GridBelief
from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.manifest import ManifestError
from beings_warp.scene.occupancy import (
    BlockedError,
    FreeSpaceRule,
    Occupancy,
    OccupancyConfig,
    OccupancyLayer,
    RelativeSigma,
    camera_rays,
    lower_sigmas,
    opaque_sigma_percentile,
    relative_max_sigma,
)
from beings_warp.scene.synthetic import BIG_SPLAT_ROOM_SIZE, big_splat_room, random_scene

R = 0.25  # robot radius
VOXEL = 0.1


def published_grid(scene: GaussianScene, keep=None, radius=R, voxel=VOXEL, margin=0.5, sigmas=2.0):
    """The rule as published, in plain NumPy float64: on the splats' box + margin, a voxel is occupied where its
    centre lies within r + 2 sigma_max of the mean of a Gaussian of opacity >= 0.5 (or of the `keep` ones).
    Also returns the voxels within 1e-5 m of some splat's reach, where the kernel's float32 may round either way."""
    lo, hi = (b.astype(np.float64) for b in scene.bounds())
    origin = lo - margin
    shape = tuple(int(n) for n in np.ceil((hi + margin - origin) / voxel))
    keep = scene.opacities >= 0.5 if keep is None else keep
    mu = scene.means[keep].astype(np.float64)
    reach = radius + sigmas * scene.scales[keep].astype(np.float64).max(axis=1)
    grid, edge = np.zeros(shape, bool), np.zeros(shape, bool)
    span = np.ceil(2 * reach / voxel).astype(int) + 2
    for n in np.unique(span):  # splats whose voxel box has the same side, in chunks
        offsets = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
        idx = np.flatnonzero(span == n)
        for part in np.array_split(idx, max(1, len(idx) * len(offsets) // 400_000)):
            m, r = mu[part], reach[part]
            ijk = np.floor((m - r[:, None] - origin) / voxel).astype(int)[:, None, :] + offsets[None]
            dist = np.linalg.norm(origin + (ijk + 0.5) * voxel - m[:, None, :], axis=2)
            inside = np.all((ijk >= 0) & (ijk < np.array(shape)), axis=2)
            grid[tuple(ijk[inside & (dist <= r[:, None])].T)] = True
            edge[tuple(ijk[inside & (np.abs(dist - r[:, None]) < 1e-5)].T)] = True
    return grid, edge, origin


def assert_published(occ: Occupancy, scene: GaussianScene, keep=None, **rule):
    grid, edge, origin = published_grid(scene, keep, **rule)
    ours = occ.host_grid() > 0
    assert ours.shape == grid.shape
    np.testing.assert_allclose(occ.origin, origin, atol=1e-9)
    wrong = (ours != grid) & ~edge
    assert not wrong.any(), f"{wrong.sum()} voxels differ from the published rule, e.g. {np.argwhere(wrong)[:3].tolist()}"
    assert edge.sum() <= 0.01 * grid.sum() + 10  # the float32 band is thin


def scene_of(means, scales, opacities=0.95) -> GaussianScene:
    means = np.asarray(means, dtype=np.float64).reshape(-1, 3)
    g = len(means)
    scales = np.broadcast_to(np.asarray(scales, dtype=np.float64), (g, 3)) if np.ndim(scales) < 2 else np.asarray(scales, float)
    rng = np.random.default_rng(0)
    return GaussianScene.from_arrays(means, scales, rng.normal(size=(g, 4)), np.broadcast_to(opacities, (g,)).astype(np.float64), rng.normal(0, 0.5, (g, 1, 3)))


def box_surface(lo, hi, spacing) -> np.ndarray:
    """Points on the faces of the box [lo, hi], about `spacing` apart."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    axes = [np.linspace(a, b, max(2, round((b - a) / spacing) + 1)) for a, b in zip(lo, hi)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on_face = np.any(np.isclose(g, lo) | np.isclose(g, hi), axis=1)
    return g[on_face]


def room_walls(size=6.0, height=2.5, spacing=0.1) -> np.ndarray:
    h = size / 2
    return box_surface([-h, -h, 0.0], [h, h, height], spacing)


def test_the_published_rule_on_fresh_random_scenes(device):
    """OccupancyConfig.exact() is the rule as published; the default applies it to the splats that pass its
    filters (opacity, sigma_max, isolation: brute force here)."""
    rng = np.random.default_rng()
    for _ in range(2):
        seed = int(rng.integers(1 << 30))
        scene = random_scene(300, seed=seed, lo=(-1.0, -1.5, 0.0), hi=(1.5, 1.5, 1.2), scale_range=(0.02, 0.4))
        assert_published(Occupancy.from_splats(scene, R, VOXEL, device=device, config=OccupancyConfig.exact()), scene)
        cfg = OccupancyConfig()
        sigma = scene.scales.max(axis=1).astype(np.float64)
        cand = (scene.opacities >= 0.5) & (sigma <= cfg.max_sigma)
        d = np.linalg.norm(scene.means[:, None].astype(np.float64) - scene.means[None].astype(np.float64), axis=2)
        neighbours = ((d <= (cfg.isolation_sigmas * sigma + cfg.isolation_distance)[:, None]) & cand[None]).sum(axis=1) - 1
        keep = cand & (neighbours >= cfg.min_neighbours)
        occ = Occupancy.from_splats(scene, R, VOXEL, device=device)
        assert occ.counts["obstacles"] == keep.sum(), seed
        assert_published(occ, scene, keep)


def test_the_test_field_occupancy_is_the_published_rule(one_device):
    """The test field's grid, by its manifest (as run_episode builds it) and by the Navigator's default from Python,
    is the published rule voxel for voxel (at the coarsest test spacing, to keep the NumPy reference short)."""
    field = scenes.load("test-field", spacing=0.3)
    scene = field.splats("hard").scene
    by_manifest = field.occupancy("hard", R, VOXEL, device=one_device)
    by_default = Occupancy.from_splats(scene, R, VOXEL, device=one_device)
    assert field.manifest.occupancy == OccupancyConfig.exact()
    np.testing.assert_array_equal(by_manifest.host_grid(), by_default.host_grid())
    assert by_default.counts["obstacles"] == scene.num_gaussians  # no splat filtered
    assert_published(by_manifest, scene)


def test_floaters_and_oversized_splats_do_not_block(device):
    """A room of small splats, with isolated opaque floaters and oversized (sigma 0.44 m) splats where the robot
    stands: the default filters drop them; the unfiltered rule is blocked there."""
    rng = np.random.default_rng(3)
    walls = room_walls()
    spots = np.array([[0.03, 0.03, 1.23], [1.53, -0.97, 1.03], [-1.17, 1.43, 1.43]])
    floaters = spots + rng.normal(0, 0.05, spots.shape)
    blobs = np.concatenate([s + rng.normal(0, 0.3, (6, 3)) for s in spots])  # big blurry splats near each spot
    scales = np.concatenate([np.full((len(walls), 3), 0.04), np.full((len(floaters), 3), 0.06), np.full((len(blobs), 3), 0.44)])
    scene = scene_of(np.concatenate([walls, floaters, blobs]), scales)
    room = ([-3.0, -3.0, 0.0], [3.0, 3.0, 2.5])
    occ = Occupancy.from_splats(scene, R, VOXEL, device=device, room=room)
    assert not occ.occupied(spots).any()
    assert occ.counts["isolated"] == len(floaters) and occ.counts["oversized"] == len(blobs)
    assert occ.occupied([[2.95, 0.0, 1.2], [0.0, 0.0, 0.1], [3.5, 0.0, 1.0]]).all()  # walls, floor, outside the room
    occ.check_free_space([-2.5, -2.5, 0.6], [2.5, 2.5, 1.6])
    blocked = Occupancy.from_splats(scene, R, VOXEL, device=device, room=room, config=OccupancyConfig.exact(bound="room"))
    assert blocked.occupied(spots).all()
    with pytest.raises(
        BlockedError,
        match=r"start pose \(0\.03, 0\.03, 1\.23\) is in the planner's occupied space: voxel \(30, 30, 12\) "
        r"\(centre \(0\.05, 0\.05, 1\.25\)\) is within r \+ 2 sigma_max of \d+ obstacle splat.*opacity >= 0\.5, any sigma_max",
    ):
        blocked.check_free(spots[0], "start pose")


def test_a_shop_of_large_splats_leaves_free_cells_and_without_the_limit_is_one_error(one_device):
    """Median sigma 0.44 m among the opaque splats: every search cell is occupied by the unfiltered rule (which gave
    NaN weights), free by the default; a Navigator on the blocked map stops at once with BlockedError."""
    from beings_warp import Camera, Navigator

    rng = np.random.default_rng(5)
    walls = room_walls(spacing=0.15)
    big = rng.uniform([-2.8, -2.8, 0.1], [2.8, 2.8, 2.4], (3 * len(walls), 3))
    scene = scene_of(np.concatenate([walls, big]), np.concatenate([np.full((len(walls), 3), 0.05), np.full((len(big), 3), 0.44)]))
    assert np.median(scene.scales.max(axis=1)) == pytest.approx(0.44, rel=1e-3)
    room, lo, hi = ([-3.0, -3.0, 0.0], [3.0, 3.0, 2.5]), np.array([-2.5, -2.5, 0.6]), np.array([2.5, 2.5, 1.6])
    occ = Occupancy.from_splats(scene, R, VOXEL, device=one_device, room=room)
    centres = GridBelief.uniform(lo, hi, 0.5).cell_centres()
    assert (~occ.occupied(np.column_stack([centres, np.full(len(centres), 1.1)]))).mean() > 0.9
    blocked = Occupancy.from_splats(scene, R, VOXEL, device=one_device, room=room, config=OccupancyConfig(max_sigma=math.inf))
    with pytest.raises(BlockedError, match=r"search box \(x -2\.50\.\.2\.50.*has no free voxel.*sigma_max.*\[occupancy\]"):
        Navigator(scene, np.zeros((48, 64, 3)), Camera.from_fov(64, 48), lo, hi, device=one_device, occupancy=blocked)


def plain_percentile(values, q: float) -> float:
    """The q-th percentile by its definition with linear interpolation between order statistics: v_(i) + f (v_(i+1) -
    v_(i)) at rank q / 100 (n - 1) = i + f over the sorted values v_(0..n-1)."""
    v = sorted(float(x) for x in values)
    rank = q / 100.0 * (len(v) - 1)
    i = math.floor(rank)
    j = min(i + 1, len(v) - 1)
    return v[i] + (rank - i) * (v[j] - v[i])


def test_the_relative_max_sigma_rule_on_fresh_random_sigmas():
    """relative_max_sigma = max(floor, factor x P_q{sigma_max_i : opacity_i >= min_opacity}), against a plain loop on
    fresh log-normal sigmas and uniform opacities under fresh rules; the defaults are max(0.25, 3 x the median)."""
    rng = np.random.default_rng()
    for _ in range(25):
        g = int(rng.integers(1, 300))
        sigmas = np.exp(rng.normal(math.log(rng.uniform(0.01, 1.0)), rng.uniform(0.1, 1.5), g))
        opacities = rng.uniform(0.0, 1.0, g)
        rule = RelativeSigma(floor=rng.uniform(0.05, 0.5), factor=rng.uniform(1.0, 6.0), percentile=rng.uniform(0.0, 100.0), min_opacity=rng.uniform(0.1, 0.9))
        opaque = [s for s, o in zip(sigmas, opacities) if o >= rule.min_opacity]
        expected = rule.floor if not opaque else max(rule.floor, rule.factor * plain_percentile(opaque, rule.percentile))
        assert relative_max_sigma(sigmas, opacities, rule) == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert opaque_sigma_percentile(sigmas, opacities, rule)[1] == len(opaque)
    # the defaults: 3 x the median of the opaque ones (a translucent giant not counted), never below 0.25 m
    assert RelativeSigma() == RelativeSigma(floor=0.25, factor=3.0, percentile=50.0, min_opacity=0.5)
    assert relative_max_sigma([0.5, 0.1, 0.3, 9.0], [0.9, 0.6, 0.5, 0.2]) == pytest.approx(0.9)
    assert relative_max_sigma([0.5, 0.1, 0.3, 0.7], [0.9, 0.6, 0.5, 0.5]) == pytest.approx(1.2)  # even count: (0.3 + 0.5) / 2
    assert relative_max_sigma([0.02, 0.03, 0.04], [0.9, 0.9, 0.9]) == 0.25
    assert relative_max_sigma([5.0], [0.1]) == 0.25  # nothing opaque: the floor
    for sigmas, opacities, message in (([0.1, 0.2], [0.9], "two 1-D arrays of one length"), ([0.1, np.nan], [0.9, 0.9], "finite numbers >= 0"),
                                       ([-0.1], [0.9], "finite numbers >= 0")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            relative_max_sigma(sigmas, opacities)
    for bad, message in (({"factor": 0.0}, r"RelativeSigma\.factor must be a finite number > 0, got 0\.0"),
                         ({"percentile": 101}, r"RelativeSigma\.percentile must be a finite number in \[0, 100\], got 101"),
                         ({"floor": math.inf}, r"RelativeSigma\.floor must be a finite number > 0, got inf")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            RelativeSigma(**bad)


def test_a_capture_of_large_splats_keeps_its_walls_under_the_relative_limit(one_device):
    """`big_splat_room` (opaque median sigma 0.42..0.46 m, fresh seed): max_sigma 0.25 m drops nearly all its opaque
    splats, and the lines across the room at 2.2 m (above the shelves) meet no occupied voxel by the walls that a
    remaining small splat does not explain; the
    relative limit (3 x the median) keeps most of them (the rest: those larger than it, and floaters), and the lines
    are occupied at every wall."""
    seed = int(np.random.default_rng().integers(1 << 20))
    scene = big_splat_room(seed=seed)
    sigma, opacity = scene.scales.max(axis=1).astype(np.float64), scene.opacities
    opaque = sigma[opacity >= 0.5]
    limit = relative_max_sigma(sigma, opacity)
    assert limit == pytest.approx(max(0.25, 3.0 * plain_percentile(opaque, 50.0)), rel=1e-12) and limit > 1.0, seed
    lx, ly, lz = BIG_SPLAT_ROOM_SIZE
    room = ([-lx / 2, -ly / 2, 0.0], [lx / 2, ly / 2, lz])
    along_x = np.column_stack([np.linspace(-lx / 2 + 0.05, lx / 2 - 0.05, 80), np.zeros(80), np.full(80, 2.2)])
    along_y = np.column_stack([np.full(60, -2.0), np.linspace(-ly / 2 + 0.05, ly / 2 - 0.05, 60), np.full(60, 2.2)])
    by_walls = np.concatenate([along_x[np.abs(along_x[:, 0]) > lx / 2 - 0.3], along_y[np.abs(along_y[:, 1]) > ly / 2 - 0.3]])
    kept = Occupancy.from_splats(scene, R, VOXEL, device=one_device, config=OccupancyConfig(max_sigma=limit), room=room)
    assert kept.counts["oversized"] == np.sum(opaque > limit) and kept.counts["obstacles"] >= 0.85 * len(opaque), (seed, kept.counts)
    assert kept.occupied(by_walls).all(), seed
    absolute = Occupancy.from_splats(scene, R, VOXEL, device=one_device, config=OccupancyConfig(), room=room)
    assert absolute.counts["obstacles"] <= 0.1 * len(opaque), (seed, absolute.counts)
    # a wall point is occupied only where an opaque splat under the 0.25 m limit reaches it (r + 2 sigma_max of its mean,
    # plus the voxel's half diagonal): the large splats leave none (seed 729335 kept one small splat by a wall)
    small = (opacity >= 0.5) & (sigma <= 0.25)
    gap = np.linalg.norm(by_walls[:, None, :] - scene.means[small][None].astype(np.float64), axis=2)
    reach = gap <= R + 2.0 * sigma[small][None] + VOXEL * math.sqrt(3) / 2
    assert not (absolute.occupied(by_walls) & ~reach.any(axis=1)).any(), seed


def layer_cells(origin, voxel, shape, lo, hi, z):
    """By the definition: the x and y indices of the voxels whose centres origin + (i + 1/2) voxel lie in [lo, hi],
    and the z index of the voxel holding z."""
    cols = [np.array([i for i in range(shape[a]) if lo[a] <= origin[a] + (i + 0.5) * voxel <= hi[a]]) for a in (0, 1)]
    return cols[0], cols[1], math.floor((z - origin[2]) / voxel)


def test_a_layer_is_the_published_rule_at_any_sigmas(one_device):
    """OccupancyLayer (the import's free-space check): the voxels at height z over a box's columns under a fresh
    [occupancy] sigmas are those of the published rule (plain NumPy, `published_grid`) on fresh random scenes, and its
    free share is their free fraction."""
    rng = np.random.default_rng()
    for _ in range(2):
        seed = int(rng.integers(1 << 30))
        scene = random_scene(300, seed=seed, lo=(-1.0, -1.5, 0.0), hi=(1.5, 1.5, 1.2), scale_range=(0.02, 0.4))
        lo, hi = rng.uniform([-1.2, -1.6, 0.0], [0.0, 0.0, 0.5]), rng.uniform([0.3, 0.3, 0.6], [1.8, 1.8, 1.2])
        z = float(rng.uniform(lo[2], hi[2]))
        layer = OccupancyLayer.from_splats(scene, R, lo, hi, z, VOXEL, one_device, OccupancyConfig.exact(), reach_sigmas=3.0)
        for sigmas in (3.0, float(rng.uniform(0.3, 3.0)), 0.5):
            grid, edge, origin = published_grid(scene, sigmas=sigmas)
            ii, jj, k = layer_cells(origin, VOXEL, grid.shape, lo, hi, z)
            want, band = grid[np.ix_(ii, jj, [k])], edge[np.ix_(ii, jj, [k])]
            ours = layer.grid(sigmas) > 0
            assert ours.shape == want.shape and not ((ours != want) & ~band).any(), (seed, sigmas)
            assert layer.free_share(sigmas) == pytest.approx(1.0 - ours.mean(), abs=1e-12)
            assert abs(layer.free_share(sigmas) - (1.0 - want.mean())) <= band.mean() + 1e-12, (seed, sigmas)
    with pytest.raises(ValueError, match=r"OccupancyLayer\.sigmas must be a finite number in \[0, 3\], got 4"):
        layer.grid(4)


def test_a_layer_is_the_planners_grid_with_its_filters_room_and_cameras(one_device):
    """With the capture filters (floaters among all candidates, oversized splats), a room box and capture cameras
    that grow the grid (so shift its voxels off the room's corner), the layer is the full grid's (Occupancy.from_splats:
    the same voxels, `Occupancy.free_share`) at every sigmas up to reach_sigmas; past the room box, where the grid
    is free along capture cameras' rays, the layer (which does not carve) counts it occupied; z outside the grid
    leaves no free voxel; a box thinner than a voxel is the column at its middle."""
    rng = np.random.default_rng()
    seed = int(rng.integers(1 << 30))
    scene = random_scene(400, seed=seed, lo=(-2.0, -2.0, 0.0), hi=(2.0, 2.0, 2.5), scale_range=(0.02, 0.5))
    room = (np.array([-2.0, -2.0, 0.0]) + rng.uniform(-0.05, 0.05, 3), np.array([2.0, 2.0, 2.5]) + rng.uniform(-0.05, 0.05, 3))
    cams = np.column_stack([rng.uniform(-2.4, 2.4, 6), rng.uniform(-2.4, 2.4, 6), rng.uniform(1.0, 1.6, 6)])
    cams[0, :2] = [-2.3, -2.2]  # within the margin of the room's corner: the grid grows
    lo, hi = room[0] + [0.25, 0.25, 0.8], room[1] - [0.25, 0.25, 0.9]
    cfg = OccupancyConfig(max_sigma=0.4)
    shares = []
    for z in (float(rng.uniform(lo[2], hi[2])), 1.05):
        layer = OccupancyLayer.from_splats(scene, R, lo, hi, z, VOXEL, one_device, cfg, room, cams, reach_sigmas=2.0)
        for sigmas in (2.0, float(rng.uniform(0.5, 2.0)), 0.5):
            full = Occupancy.from_splats(scene, R, VOXEL, device=one_device, config=OccupancyConfig(max_sigma=0.4, sigmas=sigmas), room=room,
                                         camera_centres=cams)  # fmt: skip
            assert np.any(full.origin < room[0] - 1e-6), "the cameras grow the grid"
            assert full.counts["isolated"] > 0 and full.counts["oversized"] > 0, full.counts
            ii, jj, k = layer_cells(full.origin, VOXEL, full.host_grid().shape, lo, hi, z)
            want = full.host_grid()[np.ix_(ii, jj, [k])] > 0
            ours = layer.grid(sigmas) > 0
            assert ours.shape == want.shape and np.mean(ours != want) <= 1e-3, (seed, z, sigmas)  # the float32 voxel centres alone may differ
            assert layer.free_share(sigmas) == pytest.approx(full.free_share(lo, hi, z), abs=1e-3) == pytest.approx(1.0 - want.mean(), abs=1e-3)
            shares.append(full.free_share(lo, hi, z))
    assert any(0.05 < v < 0.95 for v in shares) and shares[2] > shares[0], (seed, shares)  # some voxels free, more at smaller sigmas
    # past the room box the grid is occupied but where capture cameras saw through; the layer does not carve
    walls = scene_of(room_walls(4.0, 2.5, 0.1), 0.03)
    square = (np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 2.5]))
    yaws = rng.uniform(-np.pi, np.pi) + np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = np.column_stack([2.6 * np.cos(yaws), 2.6 * np.sin(yaws), np.full(8, 1.3)])
    wide_lo, wide_hi = square[0] - [0.5, 0.5, 0.0], square[1] + [0.5, 0.5, 0.0]
    full = Occupancy.from_splats(walls, R, VOXEL, device=one_device, config=cfg, room=square, camera_centres=ring)
    ours = OccupancyLayer.from_splats(walls, R, wide_lo, wide_hi, 1.3, VOXEL, one_device, cfg, square, ring).grid(cfg.sigmas) > 0
    ii, jj, k = layer_cells(full.origin, VOXEL, full.host_grid().shape, wide_lo, wide_hi, 1.3)
    want = full.host_grid()[np.ix_(ii, jj, [k])] > 0
    centres = full.origin[:2] + (np.stack(np.meshgrid(ii, jj, indexing="ij"), -1) + 0.5) * VOXEL
    in_room = np.all((centres > square[0][:2] + VOXEL) & (centres < square[1][:2] - VOXEL), axis=-1)
    out_room = np.any((centres < square[0][:2] - VOXEL) | (centres > square[1][:2] + VOXEL), axis=-1)
    assert ours.shape == want.shape and np.mean((ours != want)[in_room]) <= 1e-3 and (~ours[in_room]).any()
    assert ours[out_room].all() and (~want[out_room]).mean() > 0.05, "the cameras carve some of it; the layer keeps it occupied"
    full = Occupancy.from_splats(scene, R, VOXEL, device=one_device, config=cfg, room=room)
    assert full.free_share(lo, hi, room[1][2] + 0.5) == 0.0 == full.free_share(lo, hi, room[0][2] - 0.05)  # outside the grid: occupied
    assert OccupancyLayer.from_splats(scene, R, lo, hi, room[1][2] + 0.5, VOXEL, one_device, cfg, room).free_share(1.0) == 0.0
    thin_lo, thin_hi = np.array([0.31, -1.0, 1.0]), np.array([0.33, 1.0, 1.5])  # thinner than a voxel in x
    i = math.floor((0.32 - full.origin[0]) / VOXEL)
    _, jj, k = layer_cells(full.origin, VOXEL, full.host_grid().shape, thin_lo, thin_hi, 1.2)
    want = 1.0 - np.mean(full.host_grid()[i, jj, k] > 0)
    assert full.free_share(thin_lo, thin_hi, 1.2) == pytest.approx(want, abs=1e-12)
    thin = OccupancyLayer.from_splats(scene, R, thin_lo, thin_hi, 1.2, VOXEL, one_device, cfg, room)
    assert thin.shape == (1, len(jj), 1) and thin.free_share(2.0) == pytest.approx(want, abs=1.01 / len(jj))  # a float32 voxel centre at most


def test_lower_sigmas_takes_the_first_step_that_leaves_enough_free_space():
    """lower_sigmas against a plain reading of its rule on fresh non-increasing shares: the first step whose share
    reaches min_free; else the first of the largest share where it is > 0; else the first step. The steps after
    the chosen one are not tried."""
    rng = np.random.default_rng()
    for _ in range(200):
        n = int(rng.integers(1, 6))
        steps = tuple(sorted(rng.choice([3.0, 2.0, 1.5, 1.0, 0.75, 0.5, 0.25], n, replace=False), reverse=True))
        shares = np.sort(rng.choice([0.0, 0.0, 0.05, 0.1, 0.19, 0.2, 0.4, 0.9], n))  # one share per step, rising as sigmas falls
        rule = FreeSpaceRule(min_free=float(rng.choice([0.0, 0.1, 0.2, 0.5])), steps=steps)
        asked = []
        share_of = dict(zip(steps, shares))
        sigmas, tried, met = lower_sigmas(lambda k, asked=asked, share_of=share_of: asked.append(k) or share_of[k], rule)
        enough = [k for k in steps if share_of[k] >= rule.min_free]
        if enough:
            want, want_met = enough[0], True
        elif max(shares) > 0:
            want, want_met = next(k for k in steps if share_of[k] == max(shares)), False
        else:
            want, want_met = steps[0], False
        assert (sigmas, met) == (want, want_met), (steps, shares, rule)
        stop = steps.index(enough[0]) + 1 if enough else n
        assert asked == list(steps[:stop]) and tried == tuple((k, share_of[k]) for k in steps[:stop])
    assert FreeSpaceRule() == FreeSpaceRule(min_free=0.2, steps=(2.0, 1.5, 1.0, 0.75, 0.5), voxel=0.1)
    assert FreeSpaceRule().steps[0] == OccupancyConfig().sigmas  # the first value tried is the default
    for bad, message in (({"min_free": 1.5}, r"FreeSpaceRule\.min_free must be a finite number in \[0, 1\], got 1\.5"),
                         ({"steps": ()}, r"FreeSpaceRule\.steps must be one or more finite numbers >= 0"),
                         ({"steps": (2.0, -1.0)}, r"FreeSpaceRule\.steps must be one or more finite numbers >= 0 .*got \(2\.0, -1\.0\)"),
                         ({"steps": (1.0, 2.0)}, r"FreeSpaceRule\.steps must decrease .*got \(1\.0, 2\.0\)"),
                         ({"voxel": 0}, r"FreeSpaceRule\.voxel must be a finite number > 0, got 0")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            FreeSpaceRule(**bad)


def test_carving_frees_voxels_along_camera_rays(device):
    """An object-centric capture: the splats are the object alone, the cameras stand on a ring 2.5 m around it,
    outside the splats' box + 0.5 m. Without the cameras the start is blocked; with them the voxels between the
    cameras and the object are free, the object's own stay occupied and those beyond the ring too."""
    obj = box_surface([-0.3, -0.3, 0.8], [0.3, 0.3, 1.4], 0.05)
    scene = scene_of(obj, 0.03)
    yaws = np.linspace(-np.pi, np.pi, 24, endpoint=False)
    ring = np.column_stack([2.5 * np.cos(yaws), 2.5 * np.sin(yaws), np.full(24, 1.1)])
    poses = np.column_stack([ring, yaws + np.pi])  # each looking at the object
    start = np.array([2.0, 0.0, 1.1, np.pi])
    plain = Occupancy.from_splats(scene, R, VOXEL, device=device)
    with pytest.raises(BlockedError, match=r"start pose \(2\.00, 0\.00, 1\.10, 3\.14\).*lies outside the splats' box \+ 0\.5 m"):
        plain.check_free(start, "start pose")
    for cams in (ring, poses):
        occ = Occupancy.from_splats(scene, R, VOXEL, device=device, camera_centres=cams)
        assert occ.cameras == 24
        line = np.linspace([2.5, 0.0, 1.1], [0.65, 0.0, 1.1], 20)  # from a camera toward the object, short of its reach
        assert not occ.occupied(line).any()
        occ.check_free(start, "start pose")
        assert occ.occupied([[0.3, 0.0, 1.1], [0.45, 0.0, 1.1], [0.0, 0.0, 1.1]]).all()  # the object and its reach
        assert occ.occupied([[3.4, 0.0, 1.1], [0.0, 0.0, 2.8]]).all()  # beyond the ring, above: no camera saw there
    away = Occupancy.from_splats(scene, R, VOXEL, device=device, camera_centres=np.column_stack([ring, yaws]))  # facing out
    assert away.occupied([[2.0, 0.0, 1.1]]).all()
    room = ([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0])  # a room box that leaves the cameras out: they still carve what they saw
    boxed = Occupancy.from_splats(scene, R, VOXEL, device=device, room=room, camera_centres=poses)
    assert boxed.occupied([start[:3], [3.4, 0.0, 1.1]]).tolist() == [False, True]
    assert Occupancy.from_splats(scene, R, VOXEL, device=device, room=room).occupied([start[:3]]).all()
    for bad in (np.zeros((3, 2)), np.full((2, 3), np.nan)):
        with pytest.raises(ValueError, match="camera_centres"):
            camera_rays(bad)


def test_the_room_box_bounds_the_unknown_space(one_device):
    """bound "room": free inside the room box unless a splat marks it, occupied outside, whatever the splats' box."""
    obj = box_surface([-0.3, -0.3, 0.0], [0.3, 0.3, 1.0], 0.05)
    scene = scene_of(obj, 0.03)
    occ = Occupancy.from_splats(scene, R, VOXEL, device=one_device, room=([-3.0, -2.0, 0.0], [3.0, 2.0, 2.0]))
    assert not occ.occupied([[2.5, 1.5, 1.5], [-2.9, -1.9, 0.1]]).any()
    assert occ.occupied([[3.05, 0.0, 1.0], [0.0, 0.0, 0.5], [0.0, 0.0, 2.05]]).all()
    with pytest.raises(ValueError, match="bound 'room' needs the room box"):
        Occupancy.from_splats(scene, R, VOXEL, device=one_device, config=OccupancyConfig(bound="room"))


MANIFEST = """name = "capture"
[ply]
path = "capture.ply"
[room]
min = [-3.0, -3.0, 0.0]
max = [3.0, 3.0, 2.5]
[search]
min = [-2.5, -2.5, 0.6]
max = [2.5, 2.5, 1.6]
[camera]
width = 64
height = 48
[tasks.t]
start = [0.0, 0.0, 1.2, 0.0]
goal = [1.5, -1.0, 1.0, 0.0]
"""


def test_the_occupancy_table_in_a_manifest(tmp_path):
    scene_of(room_walls(), 0.04).to_ply(tmp_path / "capture.ply")
    path = tmp_path / "capture.toml"
    path.write_text(MANIFEST)
    assert scenes.load(path).manifest.occupancy == OccupancyConfig()  # a trained PLY: the capture defaults
    path.write_text(MANIFEST + '[occupancy]\nmin_opacity = 0.3\nmax_sigma = inf\nsigmas = 1.5\nmin_neighbours = 2\nmargin = 0.2\nbound = "splats"\n')
    cfg = scenes.load(path).manifest.occupancy
    assert cfg == OccupancyConfig(min_opacity=0.3, max_sigma=math.inf, sigmas=1.5, min_neighbours=2, margin=0.2, bound="splats")
    for bad, message in (
        ("max_sigma = -1", "occupancy.max_sigma: expected a number > 0"),
        ('bound = "sky"', "occupancy.bound: expected one of"),
        ("radius = 2", r"unknown key\(s\) \['radius'\] in \[occupancy\]"),
        ("min_opacity = 2.0", "min_opacity must be a finite number in"),
    ):
        path.write_text(MANIFEST + f"[occupancy]\n{bad}\n")
        with pytest.raises(ManifestError, match=message):
            scenes.load(path)


def test_a_blocked_start_or_goal_is_one_clear_error(tmp_path, capsys, one_device):
    """A task whose start (then goal) lies among oversized splats the manifest keeps (max_sigma = inf): one
    BlockedError naming the pose, the voxel and the thresholds, before any work; `beings run` prints it in one line."""
    from beings_warp.cli import main
    from beings_warp.evaluation.sim import run_episode

    rng = np.random.default_rng(0)
    blob = np.array([0.0, 0.0, 1.2]) + rng.normal(0, 0.2, (8, 3))
    walls = room_walls()
    scene_of(np.concatenate([walls, blob]), np.concatenate([np.full((len(walls), 3), 0.04), np.full((8, 3), 0.44)])).to_ply(tmp_path / "capture.ply")
    path = tmp_path / "capture.toml"
    path.write_text(MANIFEST + "[occupancy]\nmax_sigma = inf\n")
    with pytest.raises(BlockedError, match=r"capture t start \(0\.00, 0\.00, 1\.20, 0\.00\) is in the planner's occupied space: voxel \(30, 30, 1[12]\)"):
        run_episode(scenes.load(path), "t", device=one_device)
    assert main(["run", "--scene", str(path), "--task", "t", "--device", one_device]) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("beings: error: capture t start (0.00, 0.00, 1.20, 0.00) is in the planner's occupied space") and "Traceback" not in err
    assert "opacity >= 0.5, any sigma_max" in last and "[occupancy]" in last and "step " not in err  # refused before any step
    path.write_text(
        MANIFEST.replace("start = [0.0, 0.0, 1.2, 0.0]", "start = [1.5, 1.0, 1.2, 0.0]").replace("goal = [1.5, -1.0, 1.0, 0.0]", "goal = [0.1, 0.0, 1.2, 0.0]")
        + "[occupancy]\nmax_sigma = inf\n"
    )
    with pytest.raises(BlockedError, match=r"capture t goal \(0\.10, 0\.00, 1\.20, 0\.00\) is in the planner's occupied space"):
        run_episode(scenes.load(path), "t", device=one_device)


def test_the_priors_refuse_a_search_box_without_a_free_cell():
    """The baselines' priors: every cell impossible is BlockedError (was p / p.sum() = NaN, or drawing forever)."""
    from beings_warp.navigation.priors import _cell_scores_to_probabilities, _free_poses

    belief = GridBelief.uniform([0, 0, 0], [2, 2, 1], 0.5)
    with pytest.raises(BlockedError, match="none of the belief's 16 cells"):
        _cell_scores_to_probabilities(belief, np.zeros((4, 3)), np.full(4, -np.inf), 0.05)

    class Full:
        def occupied(self, p):
            return np.ones(len(p), bool)

    with pytest.raises(BlockedError, match="no free position"):
        _free_poses(Full(), [0, 0, 0], [2, 2, 2], 10, np.random.default_rng(0))


def test_a_search_box_whose_cells_are_all_occupied_is_one_error_not_nan(one_device):
    """Free voxels in the search box but none at the belief's cell centres (mid height): the similarity prior,
    which gave p / p.sum() = NaN, raises BlockedError naming the cells; a first pose in occupied space too."""
    import warp as wp

    from beings_warp import Camera, Navigator, NavigatorConfig

    class MeanColour:  # a cheap descriptor: no vocabulary to fit
        device = wp.get_device(one_device)

        def describe(self, rgb):
            v = rgb.numpy().mean(axis=(1, 2)) + 0.1
            return wp.array((v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32), dtype=float, device=one_device)

    scene = scene_of(room_walls(spacing=0.3), 0.1)
    lo, hi = np.array([-2.0, -2.0, 0.6]), np.array([2.0, 2.0, 1.6])
    grid = np.ones((60, 60, 25), np.uint8)
    grid[:, :, 15] = 0  # free only at z 1.5..1.6
    occ = Occupancy(wp.array(grid, dtype=wp.uint8, device=one_device), np.array([-3.0, -3.0, 0.0]), 0.1, R)
    cfg = NavigatorConfig(prior_yaws=2)
    with pytest.raises(BlockedError, match=r"none of the belief's 64 cell centres \(z = 1\.10\) is free.*a grid given as is"):
        Navigator(scene, np.zeros((48, 64, 3)), Camera.from_fov(64, 48), lo, hi, cfg, device=one_device, extractor=MeanColour(), occupancy=occ)
    grid[:, :, 11] = 0  # now free at mid height as well
    occ = Occupancy(wp.array(grid, dtype=wp.uint8, device=one_device), np.array([-3.0, -3.0, 0.0]), 0.1, R)
    nav = Navigator(scene, np.zeros((48, 64, 3)), Camera.from_fov(64, 48), lo, hi, cfg, device=one_device, extractor=MeanColour(), occupancy=occ)
    assert np.isfinite(nav.belief.masses).all() and nav.belief.masses.sum() == pytest.approx(1.0)
    with pytest.raises(BlockedError, match=r"start pose \(0\.00, 0\.00, 1\.33, 0\.00\) is in the planner's occupied space: voxel \(30, 30, 13\)"):
        nav.step(np.zeros((48, 64, 3)), [0.0, 0.0, 1.33, 0.0])


def test_a_manifests_capture_cameras_carve_its_occupancy(tmp_path):
    """`[ply] cameras` (here an Inria cameras.json) reaches the occupancy: FieldScene.occupancy carves along those
    cameras' rays, so the space around them is free though it lies outside the room box; `capture_cameras` set on
    the scene takes their place."""
    import json

    from beings_warp.render.camera import look_at

    scene_of(box_surface([-0.3, -0.3, 0.8], [0.3, 0.3, 1.4], 0.05), 0.03).to_ply(tmp_path / "object.ply")
    yaws = np.linspace(-np.pi, np.pi, 16, endpoint=False)
    ring = np.column_stack([2.5 * np.cos(yaws), 2.5 * np.sin(yaws), np.full(16, 1.1)])
    cams = [look_at(c, [0.0, 0.0, 1.1]) for c in ring]
    (tmp_path / "cameras.json").write_text(json.dumps([
        {"id": i, "img_name": f"{i:03d}", "width": 64, "height": 48, "position": m[:3, 3].tolist(), "rotation": m[:3, :3].tolist(), "fx": 40.0, "fy": 40.0}
        for i, m in enumerate(cams)
    ]))  # fmt: skip
    text = ('name = "object"\n[ply]\npath = "object.ply"\ncameras = "cameras.json"\n[room]\nmin = [-0.8, -0.8, 0.0]\nmax = [0.8, 0.8, 2.0]\n'
            "[search]\nmin = [-0.7, -0.7, 0.5]\nmax = [0.7, 0.7, 1.5]\n")  # fmt: skip
    (tmp_path / "object.toml").write_text(text)
    field = scenes.load(tmp_path / "object.toml")
    occ = field.occupancy()
    assert occ.cameras == 16 and "the room box" in occ.rule()
    assert not occ.occupied([[2.0, 0.0, 1.1], [2.5, 0.0, 1.1]]).any() and occ.occupied([[3.4, 0.0, 1.1]]).all()
    (tmp_path / "bare.toml").write_text(text.replace('cameras = "cameras.json"\n', ""))
    bare = scenes.load(tmp_path / "bare.toml")
    assert bare.occupancy().occupied([[2.0, 0.0, 1.1]]).all()
    bare.capture_cameras = ring
    assert not bare.occupancy().occupied([[2.0, 0.0, 1.1]]).any()
