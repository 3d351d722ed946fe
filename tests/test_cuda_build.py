"""Every Warp kernel module of the package compiles for a CUDA card (sm_90, as the H100 and H200), with
Warp's bundled NVRTC, on a machine without a GPU: a CUDA-only compile error (in code the CPU build never
sees, such as the shared-memory compositor's tile loads) shows up in CI, not first on a scarce GPU."""

import pytest
import warp as wp

from beings_warp.kernels import composite, descriptors, mpc, splat

ARCH = 90


def _nvrtc_archs() -> set[int]:
    wp.init()
    import warp._src.context as context  # the runtime's list is not public API; absent, the test skips

    return set(getattr(getattr(context, "runtime", None), "nvrtc_supported_archs", ()) or ())


def _tool(name: str):
    """tools/<name>.py as a module (the tools are scripts, not part of the package)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _kernel_modules() -> dict[str, object]:
    mods = {m.__name__: m for m in (splat, composite, descriptors, mpc)}
    for pixels in (25, 36, 64, 256):  # the shared compositor's per-tile-size kernels: own masks (5x5, 6x6, 8x8), the warp cull (16x16)
        mods[f"composite_shared_{pixels}"] = composite.composite_shared(pixels).module
    mods["composite_shared_64_fast"] = composite.composite_shared(64, fast_math=True).module  # the GPU's default build
    mods["composite_tiles_256"] = composite.composite_tiles(256).module  # a thread a 16x16 tile, its state in local vectors
    mods["cell_histograms_8"] = descriptors.cell_histograms(8).module  # the default orientation bins
    return mods


@pytest.mark.parametrize("name", list(_kernel_modules()))
def test_kernels_compile_for_cuda(name):
    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    paths = wp.compile_aot_module(_kernel_modules()[name], arch=ARCH, use_ptx=False)
    assert paths and all(p.exists() and p.stat().st_size > 1000 and p.name.endswith(f"sm{ARCH}.cubin") for p in paths), paths


def test_shared_compositor_builds_without_spills_within_its_budget():
    """The shared compositor built for 8x8 tiles (blocks of 64 threads) as the GPU runs it, exact and with fast math:
    within its register budget (composite.SHARED_MAX_REGISTERS: 80 a thread) and no local memory, so at least 24 warps
    an SM stay resident (with wp.tile_load_indexed's gather it needed 122 registers: 16 warps, the occupancy Nsight
    Compute found limiting on an H200). Registers are read from the cubin by tools/cuda_registers.py, whose figures
    matched Nsight Compute's."""
    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    tool = _tool("cuda_registers")
    assert composite.SHARED_MAX_REGISTERS[64] == 80
    (row,) = tool.module_rows(composite.composite_shared(64).module, 64, ARCH)
    (fast,) = tool.module_rows(composite.composite_shared(64, fast_math=True).module, 64, ARCH)
    assert row[0] == "composite_shared_64" and fast[0] == "composite_shared_64_fast"
    for r in (row, fast):
        assert 0 < r[2] <= 80 and r[3] == 0 and r[4] >= 24, r
    assert tool.resident_warps(122, 64) == 16 and tool.resident_warps(40, 256) == 48  # as Nsight Compute reported


def _forward_ptx(module, block_threads: int) -> str:
    """The PTX of a module's forward kernels, built for blocks of `block_threads`."""
    own = module.options.get("block_dim")
    module.options["block_dim"] = block_threads
    try:
        (path,) = wp.compile_aot_module(module, arch=ARCH, use_ptx=True)
    finally:
        module.options["block_dim"] = own
    text = path.read_text()
    return text[text.index("_cuda_kernel_forward("): text.index("_cuda_kernel_backward(")]


def test_shared_compositor_reads_a_record_with_vector_loads():
    """The shared compositor's blend loop (the warp cull's build, 16x16 tiles) reads a gathered Gaussian's 12 fields
    from its 48-byte row of shared memory in three 4-float vector loads, no field alone."""
    import re

    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    rows = _forward_ptx(composite.composite_shared(256).module, 256)
    assert len(re.findall(r"ld\.shared\.v4\.f32", rows)) == 3, rows[:400]
    assert not re.findall(r"ld\.shared\.f32", rows)  # no field read alone


def test_masks_are_built_from_warp_votes_on_cuda():
    """Each lane's own mask (tiles up to 8x8) is, in a CUDA build, the AND of its row's and its column's votes over the
    batch: sixteen warp ballots a batch (`cover_ballots`), not a test of every record by every lane (the CPU's
    loop, which the CUDA build drops: `cuda_build`); the warp cull's build (16x16) casts no votes of its own, nor the own-mask build of 6x6 tiles (a second warp of 4
    lanes cannot hold the 16 words: it keeps the loop). Every build ends a batch with one barrier that ANDs the
    pixels' done flags (`block_all`: bar.red), not a block sum (warp shuffles and barriers)."""
    import re

    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    ballots = lambda ptx: len(re.findall(r"vote\.sync\.ballot", ptx))  # noqa: E731
    ends_by_one_barrier = lambda ptx: len(re.findall(r"bar\.red\.and", ptx)) == 1 and "shfl" not in ptx  # noqa: E731
    default = _forward_ptx(composite.composite_shared(256).module, 256)  # the warp cull's build
    assert ends_by_one_barrier(default)
    base = ballots(default)
    for pixels in (64, 25):  # 8x8 tiles (two warps a block), 5x5 (one partial warp)
        own = _forward_ptx(composite.composite_shared(pixels).module, pixels)
        assert ballots(own) == base + 16 and ends_by_one_barrier(own), (pixels, ballots(own), base)
    six = _forward_ptx(composite.composite_shared(36).module, 36)  # 6x6: a warp of 4 lanes, too few for the words
    assert ballots(six) == base, ballots(six)


def test_device_kernel_cache_lists_what_a_gpu_launches():
    """tools/device_kernel_cache.py prebuilds what a GPU render launches: the four kernel modules, the shared
    compositor per tile size with fast math and exact, each module with the block size its launch uses, the
    one-thread-a-tile builds, and the fast-math builds of the binning kernels and the per-pixel compositor."""
    import beings_warp.render.renderer as render
    from beings_warp.kernels import composite

    tool = _tool("device_kernel_cache")
    builds = dict(tool.cuda_builds())
    for fast_math, key in ((True, "composite_shared_64_fast"), (False, "composite_shared_64")):  # RenderConfig's fast_math None (a GPU) and False
        kernel = composite.composite_shared(64, fast_math=fast_math)
        assert builds[kernel.key] is kernel.module and kernel.key == key
    assert {"beings_warp.kernels.splat", "beings_warp.kernels.composite", "beings_warp.kernels.descriptors", "beings_warp.kernels.mpc",
            "composite_shared_256", "composite_tiles_256", "composite_tiles_256_fast", "cell_histograms_8"} <= set(builds)
    from beings_warp.kernels import splat

    for k in (splat.chunk_visibility, splat.count_splats, splat.write_splats, composite.composite_pixels):  # the GPU's fast-math builds
        assert k in render.fast_math_kernels() and builds[f"{k.key}_fast_math"] is splat.kernel_build(k, fast_math=True).module
    for pixels in tool.SHARED_PIXELS:
        kernel = composite.composite_shared(pixels)
        assert builds[kernel.key].options["block_dim"] == kernel.shared_threads  # a block per tile, as the renderer launches it
