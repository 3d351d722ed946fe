"""The speed benchmark's pure parts: the render floor's arithmetic and the tables."""

import numpy as np
import pytest

import beings_warp.evaluation.bench as bench
from beings_warp.scene.synthetic import random_scene


def test_render_floor_counts_bytes_and_flops_by_hand():
    scene = random_scene(1000, seed=0, sh_degree=1)  # 4 SH coefficients: 48 bytes of colour per Gaussian
    fl = bench.render_floor(scene, num_views=10, pixels=64 * 48, tile_pixels=64, tile_pairs=5000, bandwidth=1e12, flop_rate=1e13)
    want_bytes = 1000 * (12 + 12 + 16 + 4 + 48) + 10 * 3072 * 20
    want_flops = 10 * 1000 * 90.0 + 5000 * 64 * 12.0
    assert fl["bytes"] == want_bytes and fl["flops"] == pytest.approx(want_flops)
    assert fl["floor_memory_ms"] == pytest.approx(want_bytes / 1e12 * 1e3)
    assert fl["floor_arithmetic_ms"] == pytest.approx(want_flops / 1e13 * 1e3)
    assert fl["floor_ms"] == pytest.approx(max(want_bytes / 1e12, want_flops / 1e13) * 1e3)


def test_markdown_has_every_table():
    result = bench.BenchResult(info={"machine": "m", "device": "cuda:0", "warp": "1", "gsplat": "1.5.3"})
    result.render = [{"scene": "field", "splats": 5, "resolution": "64x48", "views": 512, "ours_ms": 10.0, "ours_views_per_s": 51200.0,
                      "ours_loop_ms": 300.0, "gsplat_ms": 20.0, "gsplat_loop_ms": 200.0, "rgb_mean_abs_diff": 0.001}]  # fmt: skip
    result.floor = {"views": 512, "splats": 5, "bytes": 2e6, "flops": 1e9, "floor_memory_ms": 0.001, "floor_arithmetic_ms": 0.02,
                    "floor_ms": 0.02, "measured_ms": 10.0}  # fmt: skip
    result.mpc = [{"N": 64, "K": 8, "views": 512, "prediction_voxel": None, "step_ms": 5.0, "render_describe_ms": 4.0},
                  {"N": 32, "K": 5, "views": 160, "prediction_voxel": None, "prediction_lod": 2.0, "step_ms": 300.0}]
    result.episodes = [{"task": "easy", "success": True, "steps": 4, "wall_s": 3.0, "setup_s": 2.0, "steps_s": 1.0, "step_s_mean": 0.25}]
    md = bench.markdown(result)
    assert "| field | 5 | 64x48 | 512 | 10.00 | 51200 | 300.0 | n/a | 20.00 | 2.00 | n/a | 200.0 | 0.0010 |" in md
    result.render[0]["ours_graph_ms"] = 8.0
    assert "| 512 | 10.00 | 51200 | 300.0 | 8.00 | 20.00 | 2.00 | 2.50 | 200.0 |" in bench.markdown(result)
    assert "| 512 | 5 | 2.0 MB | 1.0 G | 0.001 | 0.020 | 0.020 | 10.00 | 500.0x |" in md
    assert "| 64 | 8 | 512 | splats as given | 5.00 |" in md and "| 32 | 5 | 160 | LOD 2.0 px | 300.00 |" in md and "| easy | SUCCESS | 4 | 3.0 | 2.0 | 1.0 | 250 |" in md


def test_image_agreement_against_float64_by_hand():
    rng = np.random.default_rng()
    a, b = rng.random((3, 4, 5, 3)).astype(np.float32), rng.random((3, 4, 5, 3)).astype(np.float32)
    got = bench.image_agreement(a, b)
    d = a.astype(np.float64) - b
    want_psnr = 10 * np.log10(1 / (sum(float(x) ** 2 for x in d.ravel()) / d.size))
    assert got["rgb_mean_abs_diff"] == pytest.approx(np.abs(d).mean()) and got["psnr_db"] == pytest.approx(want_psnr)
    assert bench.image_agreement(a, a)["psnr_db"] == pytest.approx(120.0)  # MSE floored at 1e-12


def test_render_lods_default_to_the_gpu_only_and_bad_ones_fail():
    import types

    gpu, cpu = types.SimpleNamespace(is_cuda=True), types.SimpleNamespace(is_cuda=False)
    assert bench.BenchConfig().resolved(gpu).render_lods == (0.5, 1.0)
    assert bench.BenchConfig().resolved(cpu).render_lods == ()
    assert bench.BenchConfig(render_lods=(2,)).resolved(cpu).render_lods == (2,)
    with pytest.raises(ValueError, match="lod_pixels"):
        bench.BenchConfig(render_lods=(0.0,)).resolved(cpu)


def test_markdown_lod_table():
    result = bench.BenchResult(info={"machine": "m", "device": "cuda:0", "warp": "1", "gsplat": "1.5.3"})
    result.render = [{"scene": "field", "splats": 5, "resolution": "64x48", "views": 512, "ours_ms": 10.0, "gsplat_ms": 20.0,
                      "lod0.5_ms": 5.0, "lod0.5_records": 7, "lod0.5_rgb_mean_abs_diff": 0.003, "lod0.5_psnr_db": 41.26}]  # fmt: skip
    md = bench.markdown(result)
    assert "| field | 64x48 | 512 | 0.5 | 7 | 5.00 | 2.00 | 4.00 | 0.0030 | 41.3 |" in md


def test_gsplat_fastest_picks_the_quickest_layout_and_skips_what_does_not_fit():
    import time
    import types

    class OOM(Exception):
        pass

    fake_torch = types.SimpleNamespace(OutOfMemoryError=OOM, cuda=types.SimpleNamespace(empty_cache=lambda: None))
    delays = {(True, 16): 0.004, (False, 16): 0.002, (True, 8): 0.001}

    def call(vm, packed, tile):
        if (packed, tile) not in delays:
            raise OOM
        time.sleep(delays[(packed, tile)])

    vm = types.SimpleNamespace(shape=(4, 4, 4))
    row, best = bench.gsplat_fastest(fake_torch, call, vm, 1000, (16, 8), 3, lambda: None)
    assert set(row) == {"gsplat_packed_tile16_ms", "gsplat_unpacked_tile16_ms", "gsplat_packed_tile8_ms"}
    assert best[1:] == (True, 8) and best[0] == row["gsplat_packed_tile8_ms"]
    row, _ = bench.gsplat_fastest(fake_torch, call, vm, 10**9, (16,), 1, lambda: None)  # (C, N) unpacked arrays too large
    assert set(row) == {"gsplat_packed_tile16_ms"}


def test_a_gsplat_row_says_when_no_layout_fits(monkeypatch):
    """Where every gsplat layout runs out of memory (2,048 views of the 1M room on an H100), the row says so."""
    import types

    class OOM(Exception):
        pass

    def call(vm, packed, tile):
        raise OOM

    fake_torch = types.SimpleNamespace(OutOfMemoryError=OOM, cuda=types.SimpleNamespace(empty_cache=lambda: None),
                                       as_tensor=lambda mats, device=None: types.SimpleNamespace(shape=mats.shape))
    monkeypatch.setattr(bench, "gsplat_caller", lambda *args: call)
    scene = types.SimpleNamespace(num_gaussians=1000)
    mats = np.zeros((6, 4, 4), np.float32)
    row = bench._gsplat_row(None, fake_torch, {"means": types.SimpleNamespace(device=None)}, scene, None, mats, None,
                            types.SimpleNamespace(repeats=1), lambda: None)
    assert row == {"gsplat_error": "no layout fitted in memory for 6 views of 1000 splats"}


def test_graph_row_declines_views_that_render_in_counted_passes(device):
    """Views that take counted sub-batches (here RenderConfig.max_pairs below the batch's pairs) sync between
    passes, so the bench's graph row reports them and captures nothing (a capture would fail with CUDA error 906)."""
    import warp as wp

    from beings_warp import Camera, RenderConfig, Renderer

    rng = np.random.default_rng()
    scene = random_scene(3000, seed=int(rng.integers(1 << 30)), sh_degree=1)
    poses = np.column_stack([rng.uniform(-0.5, 0.5, (6, 3)), rng.uniform(-0.4, 0.4, 6)])  # facing the box (+x)
    probe = Renderer(scene, Camera.from_fov(64, 48, 90.0), device=device)
    vm = probe.view_matrices(poses)
    most = max(probe.render(vm[i : i + 1]).num_intersections for i in range(len(poses)))
    renderer = Renderer(scene, Camera.from_fov(64, 48, 90.0), device=device, config=RenderConfig(max_pairs=most + 1))
    full = renderer.render(vm).rgb.numpy()
    assert probe.render(vm).num_intersections > most + 1, "the batch should need several passes"
    row = bench.graph_row(renderer, vm, full, lambda: wp.synchronize_device(device), repeats=1)
    assert row == {"ours_graph_error": "the views render in counted passes, which sync"}


def test_graph_row_replays_the_counted_render_on_cuda(device):
    """The bench's CUDA-graph figure: a sync-free render captured once and replayed gives the counted images."""
    if not device.startswith("cuda"):
        pytest.skip("CUDA graphs: GPUs only")
    import warp as wp

    from beings_warp import Camera, Renderer

    rng = np.random.default_rng()
    scene = random_scene(3000, seed=int(rng.integers(1 << 30)), sh_degree=1)
    renderer = Renderer(scene, Camera.from_fov(64, 48, 90.0), device=device)
    poses = np.column_stack([rng.uniform(-0.5, 0.5, (12, 3)), rng.uniform(-0.4, 0.4, 12)])  # facing the box (+x)
    vm = renderer.view_matrices(poses)
    full = renderer.render(vm).rgb.numpy()
    row = bench.graph_row(renderer, vm, full, lambda: wp.synchronize_device(device), repeats=2)
    assert "ours_graph_error" not in row, row
    assert row["ours_graph_complete"] and row["ours_graph_max_abs_rgb_diff"] <= 1e-6 and row["ours_graph_ms"] > 0
    assert full.max() > 0  # the views see splats
