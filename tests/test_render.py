"""The batched Warp rasteriser against the NumPy float64 reference compositor."""

from typing import Any

import numpy as np
import pytest
from reference_render import reference_project, reference_render

from beings_warp import (
    Camera,
    GaussianScene,
    RenderConfig,
    Renderer,
    as_view_matrices,
    look_at,
)
from beings_warp.kernels import composite, splat
from beings_warp.render.camera import invert_rigid
from beings_warp.scene.synthetic import random_scene

POSES = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [0.4, 0.3, 0.2, 0.25],
        [-0.6, -0.5, -0.3, -0.4],
    ]
)


def _views(extra_look_at: bool = True) -> np.ndarray:
    mats = as_view_matrices(POSES)
    if extra_look_at:  # a 6-DoF view: pitched and rolled
        wfc = look_at([0.2, 1.5, 1.2], [4.0, -0.5, -0.3], up=[0.2, 0.1, 1.0])
        mats = np.concatenate([mats, invert_rigid(wfc)[None]])
    return mats


def _check_against_reference(scene, camera, mats, device, config=RenderConfig()):
    out = Renderer(scene, camera, device=device, config=config).render(mats)
    rgb, alpha, depth = out.numpy()
    ref_rgb, ref_alpha, ref_depth = reference_render(scene, camera, mats, near=config.near, background=config.background)
    assert rgb.shape == ref_rgb.shape and alpha.shape == ref_alpha.shape and depth.shape == ref_depth.shape
    err = np.abs(rgb - ref_rgb)
    assert err.mean() < 1e-3, f"mean RGB error {err.mean():.2e}"
    assert err.max() < 0.02, f"max RGB error {err.max():.3f}"
    assert np.abs(alpha - ref_alpha).mean() < 1e-3 and np.abs(alpha - ref_alpha).max() < 0.02
    # depth = (sum w z) / alpha: where one faint splat at its 3-sigma edge counts in float64 and not in float32,
    # alpha differs (bounded above) and a thin pixel's normalised depth can move by more; compare depth where
    # the same splats contributed (alpha agrees), which is nearly every solid pixel
    solid = ref_alpha > 0.2
    same = solid & (np.abs(alpha - ref_alpha) < 2e-3)
    assert same.sum() >= 0.95 * solid.sum()
    rel = np.abs(depth - ref_depth)[same] / ref_depth[same]
    assert np.median(rel) < 1e-3 and rel.max() < 0.02
    return out, ref_rgb, ref_alpha


@pytest.mark.parametrize("sh_degree", [0, 1, 2, 3])
def test_matches_reference_every_sh_degree(device, sh_degree):
    seed = np.random.SeedSequence().entropy % (2**31)  # fresh inputs each run; the seed is in the failure report
    scene = random_scene(300, seed=seed, sh_degree=sh_degree, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(70, 45, 80.0)  # not a multiple of the 16-pixel tile
    out, ref_rgb, ref_alpha = _check_against_reference(scene, camera, _views(), device)
    # the test exercises what it claims: views see splats, some Gaussians are behind the camera or culled
    assert (ref_alpha > 0.5).mean() > 0.1, f"seed {seed}: views too empty to test"
    assert out.num_records < 4 * scene.num_gaussians


@pytest.mark.parametrize("tile_size", [8, 12])
def test_other_tile_sizes_match_reference(device, tile_size):
    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    out, _, _ = _check_against_reference(scene, Camera.from_fov(70, 45, 80.0), _views(), device, RenderConfig(tile_size=tile_size))
    default = Renderer(scene, Camera.from_fov(70, 45, 80.0), device=device).render(_views())
    # more, smaller tiles; a splat whose ellipse reaches one tiling's tile rectangle (over pixel centres) but
    # none of the other's covers no pixel centre (the image is the same) and is kept by the first alone: 8-px
    # tiles nest in 16-px ones (never more records), 12-px ones do not (either way, by a few)
    assert abs(out.num_records - default.num_records) <= 0.01 * default.num_records
    if 16 % tile_size == 0:
        assert out.num_records <= default.num_records
    assert out.num_intersections > default.num_intersections
    with pytest.raises(ValueError, match="tile_size"):
        RenderConfig(tile_size=3)


def test_off_centre_principal_point_and_non_square_pixels(device):
    scene = random_scene(200, seed=11, sh_degree=1)
    camera = Camera(64, 48, fx=40.0, fy=52.0, cx=27.3, cy=30.1)
    _check_against_reference(scene, camera, _views(False), device)


def test_large_splats_just_outside_the_view_match_the_published_clamp(device):
    """Large Gaussians near the camera whose means lie just outside the field of view (their direction's tangent
    between 1.3 and 1.6 tan(fov/2), so the Jacobian's clamp decides their footprint) render as the reference built
    from the published clamp, 1.3 tan(fov/2) (a clamp at 1.6 tan(fov/2) widens their footprints and fails this);
    and the reference's limits are the Inria code's 1.3 tan(fov/2) for a centred camera (fresh seed)."""
    from reference_render import published_frustum_limits

    seed = int(np.random.SeedSequence().entropy % (2**31))
    rng = np.random.default_rng(seed)
    camera = Camera.from_fov(64, 48, 90.0)  # tan(fov_x / 2) = 1, tan(fov_y / 2) = 0.75
    assert np.allclose(published_frustum_limits(camera), (1.3, 1.3, 0.975, 0.975))
    n = 60
    depth = rng.uniform(0.8, 1.6, n)  # along the body's +x, the camera's z
    side = rng.choice([-1.0, 1.0], n)
    tangent = rng.uniform(1.38, 1.55, n)  # outside the image (1.0) and past the published clamp (1.3)
    horizontal = rng.random(n) < 0.5  # beside the view, else above or below it (tan 0.75: past 0.975 -> 1.04 .. 1.16)
    y = np.where(horizontal, side * tangent * depth, rng.uniform(-0.5, 0.5, n) * depth)
    z = np.where(horizontal, rng.uniform(-0.4, 0.4, n) * depth, side * tangent * 0.75 * depth)
    means = np.column_stack([depth, y, z])
    scales = rng.uniform(0.25, 0.6, (n, 3))
    quats = rng.normal(size=(n, 4))
    scene = GaussianScene.from_arrays(means, scales, quats / np.linalg.norm(quats, axis=1, keepdims=True), rng.uniform(0.3, 0.9, n), rng.uniform(0, 1, (n, 3)))
    mats = as_view_matrices(np.zeros((1, 4)))
    out, _, ref_alpha = _check_against_reference(scene, camera, mats, device)
    assert (ref_alpha > 0.2).mean() > 0.2, f"seed {seed}: the splats should reach well into the view"


def test_buffers_grow_across_calls(device):
    scene = random_scene(250, seed=5)
    camera = Camera.from_fov(48, 32, 90.0)
    renderer = Renderer(scene, camera, device=device)
    small = renderer.render(POSES[:1])
    rgb, _, _ = renderer.render(_views()).numpy()  # more views than the buffers were sized for
    ref_rgb, _, _ = reference_render(scene, camera, _views())
    assert np.abs(rgb - ref_rgb).max() < 0.02
    assert renderer.render(POSES[:1]).num_records == small.num_records


def test_near_plane_and_background_config(device):
    scene = random_scene(200, seed=3, lo=(0.1, -1, -1), hi=(2.0, 1, 1))
    config = RenderConfig(near=0.6, background=(0.2, 0.5, 1.0))
    _check_against_reference(scene, Camera.from_fov(40, 30, 90.0), _views(False), device, config=config)


def test_empty_view_renders_background(device):
    scene = random_scene(100, seed=1)  # all in front of +x
    camera = Camera.from_fov(32, 24, 60.0)
    backwards = np.array([[0.0, 0.0, 0.0, np.pi]])
    rgb, alpha, depth = Renderer(scene, camera, device=device).render(backwards).numpy()
    assert rgb.shape == (1, 24, 32, 3)
    assert np.all(rgb == 0) and np.all(alpha == 0) and np.all(depth == 0)
    cfg = RenderConfig(background=(0.1, 0.2, 0.3))
    rgb, _, _ = Renderer(scene, camera, device=device, config=cfg).render(backwards).numpy()
    assert np.allclose(rgb, [0.1, 0.2, 0.3])


def test_splat_behind_camera_contributes_nothing(device):
    front = random_scene(80, seed=2)
    big_behind = GaussianScene.from_arrays(
        [[-0.5, 0.0, 0.0]], [[0.4, 0.4, 0.4]], [[1, 0, 0, 0]], [0.99], np.ones((1, 1, 3)), source="behind"
    )
    both = GaussianScene.concatenate([front, big_behind])
    camera = Camera.from_fov(32, 24, 90.0)
    a = Renderer(front, camera, device=device).render(POSES[:1]).numpy()
    b = Renderer(both, camera, device=device).render(POSES[:1]).numpy()
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    # and the same Gaussian in front of the camera does show
    in_front = GaussianScene.from_arrays([[1.5, 0, 0]], [[0.2, 0.2, 0.2]], [[1, 0, 0, 0]], [0.99], np.ones((1, 1, 3)))
    rgb, alpha, _ = Renderer(in_front, camera, device=device).render(POSES[:1]).numpy()
    assert alpha.max() > 0.9


def _dense_views(seed: int, n: int) -> tuple[GaussianScene, np.ndarray]:
    """3,000 random Gaussians in a slab 20 um thick 2 m ahead, and n random poses before it: overlapping pairs
    whose depths differ by less than the depth key's finer bits, so the sort's depth resolution decides their
    order."""
    scene = random_scene(3000, seed=seed, sh_degree=2, lo=(2.0, -3.0, -2.0), hi=(2.00002, 3.0, 2.0))
    rng = np.random.default_rng(seed)
    return scene, np.column_stack([rng.uniform(-0.5, 0.5, (n, 2)), np.zeros(n), rng.uniform(-0.4, 0.4, n)])


def test_batch_equals_one_view_at_a_time(device):
    scene = random_scene(300, seed=9, sh_degree=2)
    camera = Camera.from_fov(40, 30, 90.0)
    renderer = Renderer(scene, camera, device=device)
    batch = renderer.render(POSES).numpy()
    for v in range(len(POSES)):
        single = renderer.render(POSES[v : v + 1]).numpy()
        for x, y in zip(batch, single):
            np.testing.assert_array_equal(x[v : v + 1], y)


def test_pose_and_matrix_inputs_agree(device):
    scene = random_scene(150, seed=4)
    renderer = Renderer(scene, Camera.from_fov(32, 24, 90.0), device=device)
    a = renderer.render(POSES).numpy()[0]
    b = renderer.render(as_view_matrices(POSES)).numpy()[0]
    c = renderer.render(POSES[0]).numpy()[0]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[:1], c)


def test_render_is_identical_run_to_run(device):
    """No atomics decide the order: the same inputs give the same bits, on CPU and CUDA alike."""
    scene = random_scene(400, seed=7, sh_degree=3)
    camera = Camera.from_fov(48, 36, 90.0)
    first = Renderer(scene, camera, device=device).render(_views()).numpy()
    again = Renderer(scene, camera, device=device).render(_views()).numpy()
    for x, y in zip(first, again):
        np.testing.assert_array_equal(x, y)


def test_bad_poses_are_refused(one_device):
    renderer = Renderer(random_scene(10, seed=0), Camera.from_fov(16, 16, 90.0), device=one_device)
    with pytest.raises(ValueError, match="shape"):
        renderer.render(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="finite"):
        renderer.render([[0, 0, np.nan, 0]])
    with pytest.raises(ValueError, match="not rigid"):
        renderer.render(np.eye(4)[None] * 2)


def test_torch_view_is_zero_copy(device):
    renderer = Renderer(random_scene(50, seed=0), Camera.from_fov(16, 16, 90.0), device=device)
    out = renderer.render(POSES[:2])
    rgb_t, alpha_t, depth_t = out.torch()
    assert tuple(rgb_t.shape) == (2, 16, 16, 3)
    np.testing.assert_array_equal(rgb_t.cpu().numpy(), out.rgb.numpy())


def test_cpu_threads_give_the_same_bits(cpu_only):
    """The sort's depth bits follow the whole call's views, not each thread's share: the same bits on 1 or 3
    threads even where overlapping Gaussians' depths differ by less than the finer depth bits."""
    seed = np.random.SeedSequence().entropy % (2**31)
    scene, poses = _dense_views(seed, 33)
    camera = Camera.from_fov(64, 48, 80.0)
    one = Renderer(scene, camera, device="cpu", cpu_threads=1).render(poses)
    three = Renderer(scene, camera, device="cpu", cpu_threads=3).render(poses)
    for x, y in zip(one.numpy(), three.numpy()):
        np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")
    assert one.num_records == three.num_records and one.num_intersections == three.num_intersections
    with pytest.raises(ValueError, match="cpu_threads"):
        Renderer(scene, camera, device="cpu", cpu_threads=0)


def _edge_scene(camera: Camera, wfc: np.ndarray, n: int, seed: int) -> GaussianScene:
    """Gaussians whose means lie just inside and just outside the four image edges of one view."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.25, 5.0, n)
    tan_x, tan_y = camera.width / 2 / camera.fx, camera.height / 2 / camera.fy
    side = rng.integers(0, 4, n)
    x = rng.uniform(-tan_x, tan_x, n)
    y = rng.uniform(-tan_y, tan_y, n)
    edge = rng.uniform(0.85, 1.35, n)
    x = np.where(side == 0, -tan_x * edge, np.where(side == 1, tan_x * edge, x))
    y = np.where(side == 2, -tan_y * edge, np.where(side == 3, tan_y * edge, y))
    cam_pts = np.stack([x * z, y * z, z, np.ones(n)], axis=1)
    means = (wfc @ cam_pts.T).T[:, :3]
    scales = np.exp(rng.uniform(np.log(0.01), np.log(0.6), (n, 3)))
    quats = rng.normal(size=(n, 4))
    return GaussianScene.from_arrays(means, scales, quats / np.linalg.norm(quats, axis=1, keepdims=True), rng.uniform(0.05, 0.99, n), rng.uniform(0, 1, (n, 3)))


@pytest.mark.parametrize("compositor", ["pixels", "shared", "tiles"])
def test_both_compositors_match_reference_and_each_other(device, compositor):
    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(70, 45, 80.0)
    for tile in (8, 16) if compositor != "shared" else (5, 8, 12, 16):  # the shared one's warp rows also where 32 % tile != 0
        out, _, _ = _check_against_reference(scene, camera, _views(), device, RenderConfig(tile_size=tile, compositor=compositor))
        other = "tiles" if compositor != "tiles" else "pixels"
        ref = Renderer(scene, camera, device=device, config=RenderConfig(tile_size=tile, compositor=other)).render(_views())
        # GPUs: each compositor's own float contractions (FMA) in alpha, T and the depth sum; on an H100 (2026-12-21)
        # a few pixels of 12,600 differed by up to 1.8e-5 at depth 4.4 (4e-6 relative), hence 1e-5 relative there
        rtol = 0.0 if device == "cpu" else 1e-5
        for x, y in zip(out.numpy(), ref.numpy()):
            np.testing.assert_allclose(x, y, atol=2e-6, rtol=rtol, err_msg=f"seed {seed}, tile {tile}, {compositor} against {other}")
    with pytest.raises(ValueError, match="compositor"):
        RenderConfig(compositor="scanline")
    with pytest.raises(ValueError, match="composite_tiles: pixels must be a tile's pixel count"):
        composite.composite_tiles(50)
    assert composite.composite_tiles(64) is composite.composite_tiles(64)  # built once a tile size
    with pytest.raises(ValueError, match="at most 32x32"):
        Renderer(scene, camera, device=device, config=RenderConfig(tile_size=48, compositor="shared"))
    if device == "cpu":  # a CPU thread keeps a 32x32 tile in its stack frame
        assert Renderer(scene, camera, device=device, config=RenderConfig(tile_size=32, compositor="tiles")).compositor == "tiles"
    else:  # a GPU would reserve local memory for that tile for every resident thread (render.CUDA_TILES_MAX_SIDE)
        with pytest.raises(ValueError, match="'tiles' on cuda.* at most 16x16 pixels.*got tile_size 32"):
            Renderer(scene, camera, device=device, config=RenderConfig(tile_size=32, compositor="tiles"))
    auto = {t: Renderer(scene, camera, device=device, config=RenderConfig(tile_size=t)).compositor for t in (8, 48)}
    assert auto == ({8: "tiles", 48: "tiles"} if device == "cpu" else {8: "shared", 48: "pixels"})
    # the per-pixel compositor never reads a record's extent: its renderers write 10 floats a record, not 12
    assert Renderer(scene, camera, device=device, config=RenderConfig(compositor=compositor)).record_fields == (10 if compositor == "pixels" else 12)


def test_fast_math_builds_match_the_reference_and_the_exact_build(device):
    """RenderConfig.fast_math: the binning and blending kernels built with Warp's fast_math (the GPU default)
    render every compositor within the reference's tolerance and within a few 1e-3 of the
    exact build (fresh seed); CPUs build exactly unless asked (Warp's CPU builds change no bit with it here), and a
    bad value is refused."""
    from beings_warp.kernels import splat

    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(64, 48, 80.0)
    for compositor in ("shared", "pixels", "tiles"):
        fast, _, _ = _check_against_reference(scene, camera, _views(), device, RenderConfig(tile_size=8, compositor=compositor, fast_math=True))
        exact = Renderer(scene, camera, device=device, config=RenderConfig(tile_size=8, compositor=compositor, fast_math=False))
        assert not exact.fast_math
        diff = np.abs(fast.rgb.numpy() - exact.render(_views()).rgb.numpy())
        assert diff.max() < 0.02 and diff.mean() < 1e-4, f"seed {seed}, {compositor}: fast math moved the image by {diff.max():.3g} (mean {diff.mean():.2g})"
    assert Renderer(scene, camera, device=device).fast_math == (device != "cpu")
    with pytest.raises(ValueError, match="RenderConfig.fast_math must be True, False or None.*'yes'"):
        RenderConfig(fast_math="yes")
    with pytest.raises(ValueError, match="RenderConfig.fast_math must be True, False or None.*got 1"):
        RenderConfig(fast_math=1)
    # the builds: once each, the kernel itself where nothing changes, a generic kernel's key overloads kept
    assert splat.kernel_build(splat.count_splats) is splat.count_splats
    build = splat.kernel_build(splat.write_splats, fast_math=True)
    assert build is splat.kernel_build(splat.write_splats, fast_math=True) and build is not splat.write_splats
    assert build.module.options["fast_math"] and build.is_generic and len(build.overloads) == len(splat.KEY_DTYPES)
    assert composite.composite_tiles(64, fast_math=True) is not composite.composite_tiles(64)


def test_chunk_culling_keeps_every_splat_that_shows(device):
    """Chunks skipped as out of view hold no Gaussian that reaches the image: splats around all four
    edges render as the reference does, and the chunk size changes no bit and no count."""
    seed = np.random.SeedSequence().entropy % (2**31)
    camera = Camera.from_fov(48, 36, 90.0)
    mats = as_view_matrices(POSES[1:2])
    scene = _edge_scene(camera, invert_rigid(mats[0]), 400, seed)
    results = []
    for chunk in (1, 7, 64):
        out, _, ref_alpha = _check_against_reference(scene, camera, mats, device, RenderConfig(chunk_size=chunk))
        results.append(out)
    assert 0 < results[0].num_records < scene.num_gaussians, f"seed {seed}: the edge scene should be partly culled"
    for out in results[1:]:
        assert (out.num_records, out.num_intersections) == (results[0].num_records, results[0].num_intersections)
        for x, y in zip(out.numpy(), results[0].numpy()):
            np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="chunk_size"):
        RenderConfig(chunk_size=0)


def test_thin_diagonal_splat_bins_only_the_tiles_it_crosses(device):
    """A long thin splat at 45 degrees: its bounding box spans many tiles, the kept ones are those
    its ellipse reaches, and the image is the reference's."""
    camera = Camera.from_fov(64, 64, 90.0)
    angle = np.pi / 4  # about the camera's z (the world x axis for yaw 0)
    quat = np.array([[np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0]])
    scene = GaussianScene.from_arrays([[2.0, 0.0, 0.0]], [[0.01, 1.0, 0.01]], quat, [0.9], [[0.8, 0.2, 0.1]])
    mats = as_view_matrices(POSES[:1])
    out, _, ref_alpha = _check_against_reference(scene, camera, mats, device, RenderConfig(tile_size=8))
    box_tiles = len(np.unique(np.argwhere(ref_alpha[0] > 0)[:, 0] // 8)) ** 2  # a square box for a 45-degree line
    assert out.num_records == 1
    assert out.num_intersections < 0.5 * box_tiles
    touched = {(i // 8, j // 8) for i, j in np.argwhere(ref_alpha[0] > 1.0 / 255.0)}
    assert out.num_intersections >= len(touched)


def test_splats_whose_box_holds_no_pixel_centre_are_dropped(device):
    """Faint sub-pixel splats (alpha >= 1/255 only within 0.1-0.3 px of the mean) among solid ones: the renderer
    keeps exactly the Gaussians whose support box, widened by the compositors' margin, holds a pixel centre
    (float64: between the box as is and one widened twice as much), drops the rest, and renders as the reference."""
    seed = np.random.SeedSequence().entropy % (2**31)
    rng = np.random.default_rng(seed)
    camera = Camera.from_fov(48, 36, 90.0)
    n = 600
    depth = rng.uniform(2.0, 5.0, n)
    means = np.stack([depth, rng.uniform(-0.9, 0.9, n) * depth, rng.uniform(-0.7, 0.7, n) * depth], 1)
    scales = rng.uniform(0.001, 0.004, (n, 3))
    faint = GaussianScene.from_arrays(means, scales, rng.normal(size=(n, 4)), rng.uniform(0.004, 0.0045, n), rng.uniform(0, 1, (n, 3)))
    solid = random_scene(150, seed=seed, lo=(3.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    scene = GaussianScene.from_arrays(*(np.concatenate([getattr(faint, k), getattr(solid, k)]) for k in ("means", "scales", "quats", "opacities", "sh")))
    mats = as_view_matrices(POSES[:1])
    out, _, _ = _check_against_reference(scene, camera, mats, device, RenderConfig(tile_size=8))

    pr = reference_project(scene, camera, mats[0])
    r2 = np.minimum(9.0, 2.0 * np.log(255.0 * pr["opacity"]))
    a, _, c = pr["cov2"]

    def holds_centre(rel: float, pad: float) -> np.ndarray:
        inside = pr["keep"].copy()
        for mean, var, size in ((pr["u"], a, camera.width), (pr["v"], c, camera.height)):
            g = np.sqrt(r2 * var) * (1 + rel) + pad
            lo, hi = np.maximum(np.ceil(mean - g - 0.5), 0), np.minimum(np.floor(mean + g - 0.5), size - 1)
            inside &= lo <= hi
        return inside

    tight, loose = holds_centre(0.0, 0.0).sum(), holds_centre(0.02, 0.12).sum()
    in_image = (pr["keep"] & (pr["u"] > 0) & (pr["u"] < camera.width) & (pr["v"] > 0) & (pr["v"] < camera.height)).sum()
    assert loose < 0.85 * in_image, f"seed {seed}: too few sub-pixel splats between centres to test ({loose} of {in_image})"
    assert tight <= out.num_records <= loose, f"seed {seed}: {out.num_records} records, expected {tight}..{loose}"


def test_rect_min_quadratic_against_dense_sampling(device):
    import warp as wp

    from beings_warp.kernels import splat

    @wp.kernel
    def rect_min(q: wp.array(dtype=wp.vec3), box: wp.array(dtype=wp.vec4), out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = splat.rect_min_quadratic(q[i], box[i][0], box[i][1], box[i][2], box[i][3])

    rng = np.random.default_rng(np.random.SeedSequence().entropy % (2**31))
    n = 64
    a, c = rng.uniform(0.05, 3.0, n), rng.uniform(0.05, 3.0, n)
    b = rng.uniform(-0.95, 0.95, n) * np.sqrt(a * c)  # positive definite
    x0, y0 = rng.uniform(-6, 4, n), rng.uniform(-6, 4, n)
    x1, y1 = x0 + rng.uniform(0.5, 4, n), y0 + rng.uniform(0.5, 4, n)
    out = wp.empty(n, dtype=float, device=device)
    q = wp.array(np.stack([a, b, c], 1).astype(np.float32), dtype=wp.vec3, device=device)
    box = wp.array(np.stack([x0, x1, y0, y1], 1).astype(np.float32), dtype=wp.vec4, device=device)
    wp.launch(rect_min, dim=n, inputs=[q, box], outputs=[out], device=device)
    got = out.numpy()
    t = np.linspace(0.0, 1.0, 401)
    for k in range(n):
        xs, ys = np.meshgrid(x0[k] + t * (x1[k] - x0[k]), y0[k] + t * (y1[k] - y0[k]))
        sampled = (a[k] * xs**2 + 2 * b[k] * xs * ys + c[k] * ys**2).min()
        assert got[k] <= sampled + 1e-4 * (1 + sampled)  # never above a value the box attains
        assert got[k] >= sampled - 0.05 * (1 + sampled)  # and the grid comes close to the true minimum


def test_box_cover_word_against_the_box_test_in_float64(device):
    """`box_cover_word` (the per-pixel-mask compositor's rows and columns of a tile that a record's widened box
    reaches) against the widened box tested at every pixel centre in float64, on fresh random boxes: centres in
    and far outside the tile, extents from a tenth of a pixel to thousands. Every pixel whose centre the box holds
    by more than 1e-3 px has both bits set, and none whose centre it misses by more (the box's margin, 1 % +
    0.1 px, is what covers that rounding)."""
    import warp as wp

    from beings_warp.kernels import composite

    @wp.kernel
    def cover(box: wp.array(dtype=wp.vec4), corner: wp.array(dtype=wp.vec2i), side: int, out: wp.array(dtype=int)):
        i = wp.tid()
        b = box[i]
        out[i] = composite.box_cover_word(b[0], b[1], b[2], b[3], corner[i][0], corner[i][1], side)

    rng = np.random.default_rng(np.random.SeedSequence().entropy % (2**31))
    n = 4000
    left, top = rng.integers(0, 8, n) * 8, rng.integers(0, 6, n) * 8
    near = rng.random(n) < 0.8  # most centres within a few pixels of the tile, the rest anywhere to 1e5 px
    mx = np.where(near, left + rng.uniform(-6, 14, n), rng.uniform(-1e5, 1e5, n))
    my = np.where(near, top + rng.uniform(-6, 14, n), rng.uniform(-1e5, 1e5, n))
    ex, ey = np.exp(rng.uniform(np.log(0.1), np.log(3e3), n)), np.exp(rng.uniform(np.log(0.1), np.log(3e3), n))
    for side in (8, 5):
        out = wp.empty(n, dtype=int, device=device)
        boxes = wp.array(np.stack([mx, my, ex, ey], 1).astype(np.float32), dtype=wp.vec4, device=device)
        corners = wp.array(np.stack([left, top], 1).astype(np.int32), dtype=wp.vec2i, device=device)
        wp.launch(cover, dim=n, inputs=[boxes, corners, side], outputs=[out], device=device)
        word = out.numpy()
        t = np.arange(side)
        rows = (word[:, None] >> t) & 1
        cols = (word[:, None] >> (8 + t)) & 1
        assert not (word >> (8 + side)).any() and not ((word >> side) & ((1 << (8 - side)) - 1)).any()  # bits past the tile
        b32 = np.stack([mx, my, ex, ey], 1).astype(np.float32).astype(np.float64)
        for centre, half, first, got in ((b32[:, 0], b32[:, 2], left, cols), (b32[:, 1], b32[:, 3], top, rows)):
            reach = half * 1.01 + 0.1
            miss = np.abs(first[:, None] + t + 0.5 - centre[:, None]) - reach[:, None]  # < 0: the centre is held
            assert (got[miss < -1e-3] == 1).all() and (got[miss > 1e-3] == 0).all()
            assert 0.05 < got.mean() < 0.95  # both kinds of pixel drawn


def test_morton_order_and_chunk_bounds():
    from beings_warp.render.renderer import chunk_bounds, chunk_starts, morton_order

    rng = np.random.default_rng(5)
    pts = rng.uniform(-3, 7, (1000, 3)).astype(np.float32)
    order = morton_order(pts)
    assert sorted(order.tolist()) == list(range(1000))
    step = np.linalg.norm(np.diff(pts[order], axis=0), axis=1).mean()
    assert step < 0.5 * np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()  # neighbours in order are near in space
    s = rng.uniform(0.01, 0.2, 1000)
    starts = chunk_starts(np.zeros(1000, int), 64)
    assert starts.tolist() == [*range(0, 1000, 64), 1000]
    centre, radius, s_max = chunk_bounds(pts[order], s[order], starts)
    assert centre.shape == (16, 3) and radius.shape == (16,)
    for c in range(16):
        members = pts[order][c * 64 : (c + 1) * 64]
        assert np.all(np.linalg.norm(members - centre[c], axis=1) <= radius[c])
        assert s_max[c] == pytest.approx(s[order][c * 64 : (c + 1) * 64].max())
    # chunks never span two groups, and hold at most `chunk` items
    group = np.sort(rng.integers(0, 30, 1000))
    starts = chunk_starts(group, 8)
    assert starts[0] == 0 and starts[-1] == 1000 and np.all(np.diff(starts) >= 1) and np.all(np.diff(starts) <= 8)
    for a, b in zip(starts[:-1], starts[1:]):
        assert len(set(group[a:b].tolist())) == 1
    assert len(starts) - 1 == sum(-(-n // 8) for n in np.bincount(group) if n)


def test_sync_free_render_matches_and_reports_overflow(device):
    """sync=False sizes its buffers from the last counted call: same images and counts as a counted render;
    a reserve too small is reported by check(), and rendering again with sync=True gives the full images."""
    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(400, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(48, 32, 80.0)
    renderer = Renderer(scene, camera, device=device, cpu_threads=1)
    counted = renderer.render(_views())
    free = renderer.render(_views(), sync=False)
    assert free.num_records == -1 and free.check() and not free.overflowed
    assert (free.num_records, free.num_intersections) == (counted.num_records, counted.num_intersections)
    for x, y in zip(free.numpy(), counted.numpy()):
        np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")
    renderer._workspaces[0].reserve[len(_views())] = (counted.num_records // 3, counted.num_intersections // 3)  # from sparser views
    short = renderer.render(_views(), sync=False)
    assert not short.check() and short.overflowed, f"seed {seed}: a third of the buffers should not hold the render"
    assert np.abs(short.numpy()[1] - counted.numpy()[1]).max() > 0.01  # incomplete images, as reported
    again = renderer.render(_views(), sync=False)  # the reserve now holds what check() read
    assert again.check()
    np.testing.assert_array_equal(again.numpy()[0], counted.numpy()[0])


@pytest.mark.parametrize("compositor", ["pixels", "shared"])
def test_counted_render_reads_its_counts_while_write_splats_runs(device, monkeypatch, compositor):
    """A counted render of a batch size seen before launches write_splats into buffers sized from that call's
    counts (x headroom) before it reads its own (on a GPU it waits for the copy's event, not the stream): the same
    images and counts as the first call, which reads them first, the sort over exactly the counted pairs; a
    reserve too small (from sparser views) writes again at the counted size. Records, and keys of Gaussians for
    the gathering shared compositor; RenderConfig.binning="counted" on a CPU too."""
    import beings_warp.render.renderer as render_module

    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(400, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(48, 32, 80.0)
    config = RenderConfig(tile_size=8, compositor=compositor, binning="counted")
    written, sorted_counts = [], []
    write, sort = Renderer._write_splats, render_module.sort_pairs
    monkeypatch.setattr(Renderer, "_write_splats", lambda self, *a: written.append(a[4]) or write(self, *a))  # its pair_cap
    monkeypatch.setattr(render_module, "sort_pairs", lambda keys, values, count, *a: sorted_counts.append(count) or sort(keys, values, count, *a))
    renderer = Renderer(scene, camera, device=device, config=config, cpu_threads=1)
    assert renderer.binning == "counted" and renderer.gathers == (compositor == "shared")
    want = renderer.render(_views())  # no reserve yet: the counts read first
    records, pairs = want.num_records, want.num_intersections
    assert pairs > records > 0, f"seed {seed}: views too empty to test"
    got = [renderer.render(_views())]  # then written first
    ws = renderer._workspaces[0]
    ws.reserve[len(_views())] = (records // 3, pairs // 3)
    got.append(renderer.render(_views()))  # a reserve too small: written twice
    grown = renderer._reserved((records, pairs))[1]
    assert written == [pairs, grown, renderer._reserved((records // 3, pairs // 3))[1], pairs], f"seed {seed}"
    assert sorted_counts == [pairs] * 3 and ws.reserve[len(_views())] == (records, pairs)
    for result in got:
        assert (result.num_records, result.num_intersections) == (records, pairs)
        for x, y in zip(result.numpy(), want.numpy()):
            np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")
    serial = Renderer(scene, camera, device=device, config=RenderConfig(tile_size=8, compositor=compositor), cpu_threads=1) if device == "cpu" else None
    if serial is not None:  # the CPU's own binning: the same images
        assert serial.binning == "serial"
        for x, y in zip(serial.render(_views()).numpy(), want.numpy()):
            np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")
    else:
        with pytest.raises(ValueError, match="binning 'serial' runs on CPUs only"):
            Renderer(scene, camera, device=device, config=RenderConfig(binning="serial"))
    with pytest.raises(ValueError, match="RenderConfig.binning must be one of"):
        RenderConfig(binning="parallel")


@pytest.mark.parametrize("keys", ["uint32", "int64"])
@pytest.mark.parametrize("chunk_size", [7, 40])
def test_serial_bin_equals_the_two_counted_passes(cpu_only, chunk_size, keys):
    """The CPU's one-pass binning (bin_splats_serial) writes the same records, keys and values, in the same
    slots, as count_splats + scan + write_splats (which projects again only the members count_splats found
    shown, by a 32-bit mask: all of them past the 32nd of a chunk); with buffers too small (a reserve from
    sparser views) it counts, grows them and runs again, to the same result."""
    from beings_warp.render.renderer import _records_view, _StageClock, _Workspace

    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(500, seed=seed, sh_degree=2, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    renderer = Renderer(scene, Camera.from_fov(56, 40, 80.0), device="cpu", config=RenderConfig(tile_size=8, chunk_size=chunk_size), cpu_threads=1)
    mats = renderer.view_matrices(_views())
    clock = _StageClock(renderer.device, None)
    counted, serial = _Workspace(renderer.device), _Workspace(renderer.device)
    import warp as wp

    from beings_warp.render.renderer import KeyFormat

    fmt = renderer._key_format(len(_views())) if keys == "uint32" else KeyFormat(wp.int64, 32, 0)
    assert fmt.dtype.__name__ == keys
    records, pairs, _, _ = renderer._bin_counted(mats, counted, clock, True, fmt)
    assert 0 < records < scene.num_gaussians * len(_views()) and pairs > records, f"seed {seed}: views too empty to test"

    def same_buffers():
        as_records = lambda ws: _records_view(ws.bufs["records"], renderer.record_fields).numpy()[:, :records]  # noqa: E731 (capacities may differ)
        np.testing.assert_array_equal(as_records(serial), as_records(counted), err_msg=f"seed {seed}: records")
        for name in ("keys", "values"):
            np.testing.assert_array_equal(serial.bufs[name].numpy()[:pairs], counted.bufs[name].numpy()[:pairs], err_msg=f"seed {seed}: {name}")

    assert renderer._bin_serial(mats, serial, clock, fmt) == (records, pairs)  # first call: a counting pass, then a writing one
    same_buffers()
    serial.reserve[len(_views())] = (records // 3, pairs // 3)
    serial.bufs = {k: v for k, v in serial.bufs.items() if k == "totals"}
    serial.capacity = {k: v for k, v in serial.capacity.items() if k == "totals"}
    assert renderer._bin_serial(mats, serial, clock, fmt) == (records, pairs)
    same_buffers()
    assert serial.reserve[len(_views())] == (records, pairs)


def test_shared_compositor_with_real_blocks_on_cpu(cpu_only, tmp_path):
    """The shared-memory compositor's block logic (16 to 256 threads gathering each batch together, each lane
    projecting the Gaussian it loads, stopping when all are done), run on the CPU with Warp's cooperative CPU
    blocks in a fresh process: bit-equal to the per-pixel compositor with each lane's own mask (tiles up to 8x8;
    5x5, whose warps' rows do not start at a row's first pixel) and with the warp cull (16x16). (Without CPU
    blocks each thread is its own block; the other tests cover that.)"""
    import subprocess
    import sys
    import textwrap

    seed = np.random.SeedSequence().entropy % (2**31)
    script = textwrap.dedent(f"""
        import numpy as np, warp as wp
        wp.config.enable_cpu_blocks = True
        from beings_warp import Camera, RenderConfig, Renderer
        from beings_warp.scene.synthetic import random_scene
        scene = random_scene(600, seed={seed}, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
        cam = Camera.from_fov(70, 45, 80.0)
        poses = np.array([[0.0, 0, 0, 0], [0.4, 0.3, 0.2, 0.25]])
        for tile in (4, 5, 8, 16):
            a = Renderer(scene, cam, device="cpu", config=RenderConfig(tile_size=tile, compositor="pixels")).render(poses).numpy()
            b = Renderer(scene, cam, device="cpu", config=RenderConfig(tile_size=tile, compositor="shared")).render(poses).numpy()
            assert (a[1] > 0.5).mean() > 0.1
            for x, y in zip(a, b):
                np.testing.assert_array_equal(x, y, err_msg=str(tile))
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), f"seed {seed}: {out.stderr[-2000:]}"


def test_shared_compositor_gathering_gaussians_renders_the_records_images(device):
    """The shared compositor's sort values are Gaussians and it projects each one it gathers into its tile's view;
    the binning writes keys only, and no record buffer is held. The images are those of the per-pixel compositor,
    which reads records (bit for bit on a CPU, where both compute the same floats; within float rounding on a GPU,
    whose compiler may contract the two kernels' projections differently), counted and sync-free, with the
    view-dependent colours of SH degree 2, and the record and pair counts the same."""
    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(500, seed=seed, sh_degree=2, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(56, 40, 80.0)
    mats = _views()
    for tile in (8, 16):
        want = Renderer(scene, camera, device=device, config=RenderConfig(tile_size=tile, compositor="pixels")).render(mats)
        config = RenderConfig(tile_size=tile, compositor="shared")
        for sync in (True, False):
            renderer = Renderer(scene, camera, device=device, config=config, cpu_threads=1)
            got = renderer.render(mats, sync=True)
            if not sync:
                got = renderer.render(mats, sync=False)
                assert got.check()
            assert (got.num_records, got.num_intersections) == (want.num_records, want.num_intersections)
            assert renderer._workspaces[0].capacity["records"] == 1, "a gathering render holds no records"
            assert (want.numpy()[1] > 0.5).mean() > 0.1, f"seed {seed}: the views should be mostly covered"
            for x, y in zip(got.numpy(), want.numpy()):
                if device == "cpu":
                    np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}, tile {tile}, sync {sync}")
                else:  # the projection compiled into two kernels: FMA contractions differ (seen on an H200: 6 of 8,960 depths by 1.3e-5 at 2.19)
                    np.testing.assert_allclose(x, y, atol=1e-5, rtol=1e-5, err_msg=f"seed {seed}, tile {tile}, sync {sync}")


def test_shared_compositor_on_several_cpu_threads(cpu_only):
    """Warp's CPU tile kernels share one arena per process: the shared compositor's launches from the
    renderer's CPU threads take turns (without that, two threads corrupt each other's tiles and the process
    aborts in Warp's arena check). In a fresh process, 32 views over 2 threads, four times: bit-equal to the per-pixel
    compositor."""
    import subprocess
    import sys
    import textwrap

    seed = np.random.SeedSequence().entropy % (2**31)
    script = textwrap.dedent(f"""
        import numpy as np
        from beings_warp import Camera, RenderConfig, Renderer
        from beings_warp.scene.synthetic import random_scene
        scene = random_scene(3000, seed={seed}, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
        cam = Camera.from_fov(64, 48, 80.0)
        rng = np.random.default_rng({seed})
        poses = np.column_stack([rng.uniform(-0.5, 0.5, (32, 2)), np.zeros(32), rng.uniform(-0.4, 0.4, 32)])
        render = lambda c: Renderer(scene, cam, device="cpu", config=RenderConfig(tile_size=8, compositor=c), cpu_threads=2).render(poses).numpy()
        a = render("pixels")
        assert (a[1] > 0.5).mean() > 0.1
        for _ in range(4):  # the threads overlap at random: several tries
            for x, y in zip(a, render("shared")):
                np.testing.assert_array_equal(x, y)
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), f"seed {seed}: {out.stderr[-2000:]}"


def test_batches_over_the_pair_budget_render_in_view_sub_batches(device):
    """A batch whose tile intersections exceed RenderConfig.max_pairs is split into view sub-batches: the same
    images and counts as one pass; a single view over the budget is refused in one clear error."""
    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(48, 32, 80.0)
    mats = _views()
    whole = Renderer(scene, camera, device=device, cpu_threads=1).render(mats)
    per_view = max(Renderer(scene, camera, device=device).render(m[None]).num_intersections for m in mats)
    tight = Renderer(scene, camera, device=device, cpu_threads=1, config=RenderConfig(max_pairs=per_view + 1))
    assert whole.num_intersections > per_view + 1, f"seed {seed}: the batch should exceed the budget"
    split = tight.render(mats)
    assert (split.num_records, split.num_intersections) == (whole.num_records, whole.num_intersections)
    for x, y in zip(split.numpy(), whole.numpy()):
        np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")
    assert tight.render(mats, sync=False).check()  # a sync-free call of a batch that must split counts instead
    with pytest.raises(ValueError, match="max_pairs"):
        Renderer(scene, camera, device=device, config=RenderConfig(max_pairs=1)).render(mats[:1])
    with pytest.raises(ValueError, match="max_pairs"):
        RenderConfig(max_pairs=0)


def test_batches_whose_counts_would_not_fit_memory_split(device, monkeypatch):
    """The counted binning's per-(view, chunk) buffers take _PAIR_BYTES a pair: with (pretend) little free memory, a
    batch is rendered in view sub-batches sized to it, with the same images (on a CPU with RenderConfig.binning
    "counted": its serial binning holds no such buffers)."""
    import beings_warp.render.renderer as render_module

    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(48, 32, 80.0)
    mats = _views()
    whole = Renderer(scene, camera, device=device).render(mats)
    renderer = Renderer(scene, camera, device=device, config=RenderConfig(chunk_size=1, binning="counted"), cpu_threads=1)
    monkeypatch.setattr(render_module, "_BUDGET_CHECK_FROM", 1)
    # half of it: two views' buffers (one chunk a Gaussian)
    monkeypatch.setattr(Renderer, "_free_bytes", lambda self: 2 * render_module._PAIR_BYTES * scene.num_gaussians * 2)
    split = renderer.render(mats)
    assert max(renderer._workspaces[0].reserve) == 2
    for x, y in zip(split.numpy(), whole.numpy()):
        np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")


def test_batches_whose_record_buffer_would_pass_the_array_limit_split(device, monkeypatch):
    """The records buffer holds record_fields floats a record and Warp arrays stop at 2^31 - 1 elements: a batch
    that would need more (1,280 views of the 215k test field with a compositor that reads records; the GPU's default
    gathers and holds none) is split into view sub-batches, with the same images and counts (the limit is lowered
    here to a few views' records)."""
    import beings_warp.render.renderer as render_module

    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(48, 32, 80.0)
    mats = _views()
    # a compositor that reads records (the GPU default gathers: it holds no records buffer, and never splits for one)
    config = RenderConfig(compositor="tiles")
    first = Renderer(scene, camera, device=device, config=config, cpu_threads=1)
    whole, fields = first.render(mats), first.record_fields  # floats a record: 12 with the tile compositor
    assert fields == 12
    most = max(Renderer(scene, camera, device=device, config=config).render(m[None]).num_records for m in mats)
    # a limit the (view, Gaussian) pre-split lets through whole, under the whole batch's records, over one view's
    monkeypatch.setattr(render_module, "_MAX_PAIRS", max(scene.num_gaussians * len(mats), (most + 1) * fields))
    assert whole.num_records * fields > render_module._MAX_PAIRS, f"seed {seed}: the batch should pass the limit"
    for sync in (True, False):
        renderer = Renderer(scene, camera, device=device, config=config, cpu_threads=1)
        split = renderer.render(mats, sync=sync)
        assert split.check() and (split.num_records, split.num_intersections) == (whole.num_records, whole.num_intersections)
        assert max(renderer._workspaces[0].reserve) < len(mats), "rendered in sub-batches"
        for x, y in zip(split.numpy(), whole.numpy()):
            np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")


def test_shared_compositor_masked_exit_matches_the_per_pixel_break(cpu_only):
    """The shared compositor keeps a saturated pixel in its loop with the updates masked (no divergent exit);
    the per-pixel compositor leaves its loop at T < 1e-4. Bit-equal on a scene dense enough that most pixels
    saturate (fresh seed)."""
    from beings_warp.scene.synthetic import random_scene

    seed = int(np.random.SeedSequence().entropy % (2**31))
    scene = random_scene(3000, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    cam = Camera.from_fov(64, 48, 80.0)
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-0.5, 0.5, (4, 2)), np.zeros(4), rng.uniform(-0.4, 0.4, 4)])
    render = lambda c: Renderer(scene, cam, device="cpu", config=RenderConfig(tile_size=8, compositor=c), cpu_threads=1).render(poses).numpy()  # noqa: E731
    a = render("pixels")
    assert (a[1] > 0.99).mean() > 0.3, f"seed {seed}: too few saturated pixels to test the exit"
    for x, y in zip(a, render("shared")):  # a lane's own mask, on 8x8 tiles
        np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}")


def test_shared_compositor_cull_keeps_every_pixel_of_thin_long_splats(cpu_only):
    """The shared compositor's warp cull skips a record only where its support box (widened by 1 % + 0.1 px)
    misses the warp's pixel rows: on splats up to 10,000 times longer than wide, close to the camera (their
    conics the worst conditioned), the image stays bit-equal to the per-pixel compositor's (fresh seed), with
    as each lane's own mask (8x8 tiles, and 5x5 whose warps' rows do not start at a row's first pixel) and as the
    warp cull (16x16)."""
    from beings_warp.scene.synthetic import random_scene

    seed = int(np.random.SeedSequence().entropy % (2**31))
    scene = random_scene(800, seed=seed, sh_degree=0, lo=(0.3, -2.0, -1.5), hi=(4.0, 2.0, 1.5), scale_range=(0.0003, 3.0))
    cam = Camera.from_fov(64, 48, 80.0)
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-0.3, 0.3, (3, 2)), np.zeros(3), rng.uniform(-0.4, 0.4, 3)])
    render = lambda c, tile=8: Renderer(scene, cam, device="cpu", config=RenderConfig(tile_size=tile, compositor=c), cpu_threads=1).render(poses).numpy()  # noqa: E731
    for tile in (8, 5, 16):
        for x, y in zip(render("pixels", tile), render("shared", tile)):
            np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}, tile {tile}")


def test_key_formats_and_how_a_call_splits_for_them(device):
    """uint32 sort keys while a call's tile numbers fit 32 - depth_key_bits bits (with the config's 16 at 64x48 on
    8x8 tiles: 1,365 views), segments or passes of views that fit them past that, int64 keys where one view's
    tiles alone do not fit."""
    import warp as wp

    scene = random_scene(50, seed=0)
    cam = Camera.from_fov(64, 48, 80.0)
    r = Renderer(scene, cam, device=device, config=RenderConfig(tile_size=8))
    assert r.tiles_per_view == 48
    assert r._key_format(65535 // 48)[:2] == (wp.uint32, 16) and r._narrow_pass_views(65535 // 48) == 0
    assert r._key_format(65536 // 48 + 1)[:2] == (wp.uint32, 16) and r._narrow_pass_views(65536 // 48 + 1) == 65535 // 48
    fine = Renderer(scene, cam, device=device, config=RenderConfig(tile_size=8, depth_key_bits=26))  # 6 tile bits: one view
    assert fine._key_format(1)[:2] == (wp.uint32, 26) and fine._key_format(12)[:2] == (wp.uint32, 26) and fine._narrow_pass_views(12) == 1
    small_tiles = Renderer(scene, cam, device=device, config=RenderConfig(tile_size=4, depth_key_bits=26))  # 192 tiles a view > 63
    assert small_tiles._narrow_pass_views(12) == 0 and small_tiles._key_format(12)[:2] == (wp.int64, 32)
    with pytest.raises(ValueError, match="depth_key_bits must be an integer in 8..28"):
        RenderConfig(depth_key_bits=30)


def test_a_call_past_the_narrow_keys_tile_bits_renders_the_int64_keys_images(device):
    """A call whose tile numbers pass 32 - depth_key_bits bits: counted, in one pass whose keys sort segment by segment
    (a segment of views whose tiles fit the uint32 keys' tile bits, numbered from its first), composited in one launch;
    sync-free, and with the CPU's serial binning, in passes of such views. Each gives, bit for bit, the images
    of int64 keys reading the same depth bits (a view whose tiles alone pass the bits: 4x4 tiles, which do
    not change the image), on near-equal depths, with 1 and 2 views a segment (depth_key_bits 26, 25; the last
    segment short), counted (first, and again with a reserve: written before the counts are read), on two CPU
    threads where a CPU (fresh seed)."""
    seed = int(np.random.SeedSequence().entropy % (2**31))
    scene, poses = _dense_views(seed, 12)  # near-equal depths: the sort's finest depth bits decide the order
    poses = poses[:11]  # (segments of two views: the last one short, on the GPU and on the second CPU thread)
    cam = Camera.from_fov(64, 48, 80.0)  # 48 tiles a view of 8x8, 192 of 4x4
    binnings = ("counted", "serial") if device == "cpu" else ("counted",)
    for depth_bits, per_segment in ((26, 1), (25, 2)):  # 63, 127 tiles a segment at most
        images, counts = {}, {}
        for mode in ("int64",) + binnings:
            config = RenderConfig(tile_size=4 if mode == "int64" else 8, compositor="pixels", depth_key_bits=depth_bits, binning="auto" if mode == "int64" else mode)
            r = Renderer(scene, cam, device=device, config=config, cpu_threads=2)
            assert r._narrow_pass_views(11) == (0 if mode == "int64" else per_segment)
            counted = r.render(poses)
            segments, views = r._workspaces[0].segments, 5 if r.device.is_cpu else 11  # (the first CPU thread's part of the call: 5 of 11)
            assert (segments is not None and segments[0] == per_segment and len(segments[1]) == -(-views // per_segment) + 1) == (mode == "counted")
            if mode == "serial":  # passes of per_segment views each
                assert max(max(ws.reserve) for ws in r._workspaces if ws.reserve) == per_segment
            free = r.render(poses, sync=False)
            assert free.check()
            again = r.render(poses[::-1].copy())  # counted with a reserve: write_splats launched before the counts are read
            images[mode] = (counted.numpy(), free.numpy(), tuple(x[::-1] for x in again.numpy()))
            counts[mode] = (counted.num_records, counted.num_intersections, free.num_records, free.num_intersections, again.num_records, again.num_intersections)
        assert (images["int64"][0][1] > 0.5).mean() > 0.1, f"seed {seed}: views too empty"
        for mode in binnings:
            assert counts[mode] == counts[binnings[0]], f"seed {seed}, {mode}"  # (4x4 tiles bin other records and pairs: none that reach a pixel centre)
            for a, b in zip(images[mode], images["int64"]):
                for x, y in zip(a, b):
                    np.testing.assert_array_equal(x, y, err_msg=f"seed {seed}, {mode}, {per_segment} views a segment")


def test_sort_keys_of_both_types_sort_tile_then_the_top_depth_bits(device):
    """splat.sort_key and render.sort_pairs on fresh random (tile, depth key) pairs in record order, for a call
    of b tile bits: uint32 and int64 keys both give the stable order by (tile, depth_q >> b) with ties in record
    order (NumPy lexsort), whatever b up to 16, and past 16 the int64 keys sort the top 16 depth bits; among
    them same-tile pairs one lowest read bit apart in reverse record order, and pairs equal in the bits read."""
    import warp as wp

    from beings_warp.render.renderer import KeyFormat, sort_pairs

    @wp.kernel(module="unique")
    def make_keys(tiles: wp.array(dtype=int), depth_q: wp.array(dtype=wp.int64), depth_bits: int, keys: wp.array(dtype=Any)):
        i = wp.tid()
        keys[i] = splat.sort_key(keys, tiles[i], depth_q[i], depth_bits)

    for dtype in (wp.uint32, wp.int64):
        wp.overload(make_keys, {"keys": wp.array(dtype=dtype)})
    rng = np.random.default_rng()
    n = 20_000
    for call_bits, pass_bits in ((3, 3), (10, 9), (16, 16), (18, 17)):
        tiles = rng.integers(0, 2**pass_bits - 1, n).astype(np.int32)
        depth_q = rng.integers(0, 4_000_000_000, n).astype(np.int64)
        shift = min(call_bits, 32 - splat.DEPTH_KEY_BITS)
        # pairs (k, k + 1) of one tile whose depth keys differ only in the lowest bit the sort reads, the later
        # record nearer (a sort that read fewer bits would keep record order), and pairs that differ only below it
        k = np.arange(0, n - 1, 4)
        tiles[k + 1] = tiles[k]
        depth_q[k + 1] = (depth_q[k + 1] >> (shift + 2)) << (shift + 2)
        depth_q[k] = depth_q[k + 1] + (1 << shift)
        tiles[k + 3] = tiles[k + 2]
        depth_q[k + 3] = depth_q[k + 2] ^ rng.integers(0, 1 << shift, len(k))
        expected = np.lexsort((np.arange(n), depth_q >> shift, tiles))
        formats = [KeyFormat.for_call(call_bits, narrow=False)] + ([KeyFormat.for_call(call_bits)] if call_bits <= 16 else [])
        assert formats[0][:2] == (wp.int64, 32) and formats[-1][:2] == ((wp.uint32, 32 - call_bits) if call_bits <= 16 else (wp.int64, 32))
        assert KeyFormat.for_call(call_bits)[:2] == formats[-1][:2]
        for fmt in formats:
            dtype, depth_bits = fmt.dtype, fmt.depth_bits
            keys = wp.empty(2 * n, dtype=dtype, device=device)
            values = wp.array(np.r_[np.arange(n), np.zeros(n)].astype(np.int32), dtype=int, device=device)
            wp.launch(make_keys, dim=n, inputs=[wp.array(tiles, dtype=int, device=device), wp.array(depth_q, dtype=wp.int64, device=device), depth_bits],
                      outputs=[keys[:n]], device=device)
            sort_pairs(keys, values, n, fmt, pass_bits)
            np.testing.assert_array_equal(values.numpy()[:n], expected, err_msg=f"{dtype.__name__} keys, b = {call_bits}")


@pytest.mark.parametrize("s", [2, 3])
def test_a_supersampled_render_is_the_reference_at_s_times_the_size_averaged_over_blocks(device, s):
    """RenderConfig.supersample: the reference render through the camera at s times the width and height, each s x s
    block averaged (rgb, alpha; depth weighted by alpha), as INTER_AREA resizes by an integer factor."""
    seed = np.random.SeedSequence().entropy % (2**31)
    scene = random_scene(300, seed=seed, sh_degree=1, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    camera = Camera.from_fov(30, 22, 80.0)
    mats = _views()
    out = Renderer(scene, camera, device=device, config=RenderConfig(supersample=s)).render(mats)
    rgb, alpha, depth = out.numpy()
    big = camera.scaled(camera.width * s, camera.height * s)
    ref_rgb, ref_alpha, ref_depth = reference_render(scene, big, mats)
    v, h, w = len(mats), camera.height, camera.width
    blocks = lambda a: a.reshape(v, h, s, w, s, *a.shape[3:])  # noqa: E731
    want_rgb = blocks(ref_rgb).mean(axis=(2, 4))
    want_alpha = blocks(ref_alpha).mean(axis=(2, 4))
    weight = blocks(ref_alpha * ref_depth).sum(axis=(2, 4))
    want_depth = np.where(want_alpha > 0, weight / np.maximum(blocks(ref_alpha).sum(axis=(2, 4)), 1e-30), 0.0)
    assert rgb.shape == (v, h, w, 3) and alpha.shape == depth.shape == (v, h, w)
    assert np.abs(rgb - want_rgb).mean() < 1e-3 and np.abs(rgb - want_rgb).max() < 0.02, f"seed {seed}"
    assert np.abs(alpha - want_alpha).mean() < 1e-3
    solid = want_alpha > 0.3
    assert (want_alpha > 0.5).mean() > 0.1, f"seed {seed}: views too empty to test"
    assert np.median(np.abs(depth - want_depth)[solid] / want_depth[solid]) < 1e-3
    with pytest.raises(ValueError, match="supersample must be an integer in 1..8"):
        RenderConfig(supersample=0)
