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
    for pixels in (64, 256):  # the shared compositor's per-tile-size kernels (8x8 and 16x16 tiles)
        mods[f"composite_shared_{pixels}"] = composite.composite_shared(pixels).module
    mods["composite_shared_64_r64"] = composite.composite_shared(64, max_registers=64).module  # a register budget
    mods["composite_shared_64_x2"] = composite.composite_shared(64, lane_pixels=2).module  # two pixels a lane (blocks of 32)
    mods["composite_shared_64_warp_cull"] = composite.composite_shared(64, pixel_masks=False).module  # the warp cull (64: each lane's own mask)
    mods["composite_shared_64_gather"] = composite.composite_shared(64, gather=True).module  # projecting the Gaussians it gathers
    mods["composite_shared_64_gather_pairs"] = composite.composite_shared(64, gather=True, unroll=2).module  # two set bits a turn
    mods["composite_tiles_256"] = composite.composite_tiles(256).module  # a thread a 16x16 tile, its state in local vectors
    mods["cell_histograms_8"] = descriptors.cell_histograms(8).module  # the default orientation bins
    return mods


@pytest.mark.parametrize("name", list(_kernel_modules()))
def test_kernels_compile_for_cuda(name):
    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    paths = wp.compile_aot_module(_kernel_modules()[name], arch=ARCH, use_ptx=False)
    assert paths and all(p.exists() and p.stat().st_size > 1000 and p.name.endswith(f"sm{ARCH}.cubin") for p in paths), paths


def test_shared_compositor_builds_without_spills_and_keeps_a_budget():
    """The shared compositor built for 8x8 tiles (blocks of 64 threads) as the GPU runs it: at most 80 registers
    a thread and no local memory, so at least 24 warps an SM stay resident (with wp.tile_load_indexed's gather
    it needed 122 registers: 16 warps, the occupancy Nsight Compute found limiting on an H200), and a
    register budget is kept. Registers are read from the cubin by tools/cuda_registers.py, whose figures
    matched Nsight Compute's."""
    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    tool = _tool("cuda_registers")
    (row,) = tool.module_rows(composite.composite_shared(64).module, 64, ARCH)
    (budgeted,) = tool.module_rows(composite.composite_shared(64, max_registers=40).module, 64, ARCH)
    assert row[0] == "composite_shared_64_own" and budgeted[0] == "composite_shared_64_r40_own"  # each lane's own mask
    assert 0 < row[2] <= 80 and row[3] == 0 and row[4] >= 24, row
    assert budgeted[2] <= 40 and budgeted[4] > row[4], budgeted  # a budget is kept (and spills)
    assert tool.resident_warps(122, 64) == 16 and tool.resident_warps(40, 256) == 48  # as Nsight Compute reported
    # the GPU's build (render.GPU_SHARED_BUILD: gathering Gaussians, 80 registers for 8x8 tiles) keeps its budget without spills
    from beings_warp import render

    (gpu,) = tool.module_rows(composite.composite_shared(64, **render.GPU_SHARED_BUILD, max_registers=render.GPU_SHARED_REGISTERS[64]).module, 64, ARCH)
    assert gpu[0] == "composite_shared_64_r80_own_gather" and gpu[2] <= 80 and gpu[3] == 0, gpu
    (fast,) = tool.module_rows(composite.composite_shared(64, **render.gpu_shared_build(64)).module, 64, ARCH)  # the default, fast math
    assert fast[0] == "composite_shared_64_r80_fast_own_gather_pairs" and fast[2] <= 80 and fast[3] == 0, fast
    # and with two set bits a turn of its blend loop (the sweep's G,D,c80): the same budget, no spills either
    (pairs,) = tool.module_rows(composite.composite_shared(64, gather=True, unroll=2, max_registers=80).module, 64, ARCH)
    assert pairs[0] == "composite_shared_64_r80_own_gather_pairs" and pairs[2] <= 80 and pairs[3] == 0, pairs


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
    """The shared compositor's blend loop reads a record's 12 fields from its 48-byte row of shared memory in
    three 4-float vector loads, no field alone; built with two pixels a lane, the same three loads serve both pixels
    (two exps a record)."""
    import re

    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    rows = _forward_ptx(composite.composite_shared(64, pixel_masks=False).module, 64)  # the warp cull's build
    assert len(re.findall(r"ld\.shared\.v4\.f32", rows)) == 3, rows[:400]
    assert not re.findall(r"ld\.shared\.f32", rows)  # no field read alone
    # two pixels a lane: the same three loads a record serve both pixels' exps
    two = _forward_ptx(composite.composite_shared(64, lane_pixels=2).module, 32)
    assert len(re.findall(r"ld\.shared\.v4\.f32", two)) == 3 and not re.findall(r"ld\.shared\.f32", two)
    assert len(re.findall(r"ex2\.approx", two)) == 2 * len(re.findall(r"ex2\.approx", rows)) > 0


def test_masks_are_built_from_warp_votes_on_cuda():
    """Each lane's own mask (`pixel_masks`) is, in a CUDA build, the AND of its row's and its column's votes over the
    batch: sixteen warp ballots a batch (`cover_ballots`), not a test of every record by every lane (the CPU's
    loop, which the CUDA build drops: `cuda_build`); the other builds cast no votes of their own, nor the own-mask build of 6x6 tiles (a second warp of 4
    lanes cannot hold the 16 words: it keeps the loop). Every build ends a batch with one barrier that ANDs the
    pixels' done flags (`block_all`: bar.red), not a block sum (warp shuffles and barriers)."""
    import re

    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    ballots = lambda ptx: len(re.findall(r"vote\.sync\.ballot", ptx))  # noqa: E731
    ends_by_one_barrier = lambda ptx: len(re.findall(r"bar\.red\.and", ptx)) == 1 and "shfl" not in ptx  # noqa: E731
    default = _forward_ptx(composite.composite_shared(64, pixel_masks=False).module, 64)  # the warp cull's build
    assert ends_by_one_barrier(default)
    base = ballots(default)
    for pixels in (64, 25):  # 8x8 tiles (two warps a block), 5x5 (one partial warp)
        own = _forward_ptx(composite.composite_shared(pixels, pixel_masks=True).module, pixels)
        assert ballots(own) == base + 16 and ends_by_one_barrier(own), (pixels, ballots(own), base)
    six = _forward_ptx(composite.composite_shared(36, pixel_masks=True).module, 36)  # 6x6: a warp of 4 lanes, too few for the words
    assert ballots(six) == base, ballots(six)
    two = _forward_ptx(composite.composite_shared(64, lane_pixels=2).module, 32)  # two pixels a lane, one warp
    assert ballots(two) == base and ends_by_one_barrier(two), ballots(two)


def test_register_sweep_swaps_reach_the_renderer():
    """tools/register_sweep.py's variants replace the kernels the renderer launches (beings_warp.kernels.splat and
    .composite; `kernels.splat` would be a second copy the renderer never uses) and its binning block size, and
    `base` puts everything back."""
    import sys
    from pathlib import Path

    from beings_warp import render

    tools = Path(__file__).resolve().parents[1] / "tools"
    factory = render.composite.composite_shared
    sys.path.insert(0, str(tools))  # the sweep imports its sibling tools
    try:
        sweep = _tool("register_sweep")
        original, split_default = render.splat.write_splats, render.SPLIT_FOR_NARROW_KEYS
        sweep.install(sweep.parse_variant("w64,c40,b128"))
        assert render.splat.write_splats is not original and render.BINNING_BLOCK_DIM == 128
        assert render.composite.composite_shared(64).key == "composite_shared_64_r40_own"
        sweep.install(sweep.parse_variant("W,F"))  # the warp cull, fast math
        assert render.composite.composite_shared(64).key == "composite_shared_64_fast"
        sweep.install(sweep.parse_variant("P,F"))  # two pixels a lane: blocks of half a tile's pixels
        assert render.composite.composite_shared(64).key == "composite_shared_64_fast_x2" and render.composite.composite_shared(64).shared_threads == 32
        assert render.composite.composite_shared(25).shared_threads == 13
        sweep.install(sweep.parse_variant("X,F"))  # each lane's own mask (a pixel a lane: blocks of the tile's pixels)
        assert render.composite.composite_shared(64).key == "composite_shared_64_fast_own" and render.composite.composite_shared(64).shared_threads == 64
        sweep.install(sweep.parse_variant("G,c80"))  # gathering Gaussians (the GPU default), whatever the renderer asks
        assert render.composite.composite_shared(64, gather=False).key == "composite_shared_64_r80_own_gather"
        sweep.install(sweep.parse_variant("X"))  # the records (the default before), also where the renderer asks to gather
        assert render.composite.composite_shared(64, gather=True, max_registers=80).key == "composite_shared_64_own"
        sweep.install(sweep.parse_variant("G,D,c80"))  # two set bits a turn of the blend loop
        assert render.composite.composite_shared(64).key == "composite_shared_64_r80_own_gather_pairs"
        assert render.composite.composite_shared(256).key == "composite_shared_256_r80_gather"  # 16x16 tiles: no masks, one bit a turn
        sweep.install(sweep.parse_variant("N"))  # calls past 16-bit tile numbers split; base keeps the renderer's default
        assert render.SPLIT_FOR_NARROW_KEYS and not render.SEGMENTED_NARROW_KEYS
        sweep.install(sweep.parse_variant("E"))  # ... in one pass of segments (which needs the split's condition)
        assert render.SPLIT_FOR_NARROW_KEYS and render.SEGMENTED_NARROW_KEYS
        sweep.install(sweep.parse_variant("G,c80"))
        assert not render.SPLIT_FOR_NARROW_KEYS and not render.SEGMENTED_NARROW_KEYS
        sweep.install(sweep.parse_variant("S"))  # counts read before write_splats; the renderer's own compositor
        assert not render.OVERLAP_COUNT_READBACK and render.composite.composite_shared is factory
        sweep.install(sweep.parse_variant("base"))
        assert render.splat.write_splats is original and render.BINNING_BLOCK_DIM == 256 and render.OVERLAP_COUNT_READBACK
        assert render.composite.composite_shared is factory and render.SPLIT_FOR_NARROW_KEYS == split_default and render.SEGMENTED_NARROW_KEYS
        for gone in ("w64,x9", "G,Q", "P,V", "G,K", "T"):  # (V, K, Q and T went in the twenty-eighth session)
            with pytest.raises(SystemExit, match=gone.split(",")[-1]):
                sweep.parse_variant(gone)
        with pytest.raises(ValueError, match="lane_pixels must be 1 or 2, got 3"):
            factory(64, lane_pixels=3)
        for pixels, options in ((256, dict()), (64, dict(lane_pixels=2))):
            with pytest.raises(ValueError, match="pixel_masks needs one pixel a lane and tiles of at most 64 pixels"):
                factory(pixels, pixel_masks=True, **options)  # 256 records a batch; two a lane
    finally:
        sys.path.remove(str(tools))
        render.composite.composite_shared = factory  # also when an assertion above failed
        render.BINNING_BLOCK_DIM = 256


def test_with_variant_runs_the_cli_with_the_sweeps_fastest_installed(tmp_path, monkeypatch, capsys):
    """tools/with_variant.py: `fastest:PATH` picks the quickest render among the variants that ran and drew base's
    images (not a faster one whose images differ, nor one that failed), base where none or no file; the CLI runs
    with that variant installed and everything is put back after."""
    import json
    import sys
    from pathlib import Path

    from beings_warp import cli, render

    tools = Path(__file__).resolve().parents[1] / "tools"
    sys.path.insert(0, str(tools))
    try:
        tool = _tool("with_variant")
        sweep = {"variants": [
            {"variant": "base", "render_max_abs_diff": 0.0, "render": {"wall_ms": 10.9}},
            {"variant": "S", "render_max_abs_diff": 0.0, "render": {"wall_ms": 10.4}},
            {"variant": "G,F", "render_max_abs_diff": 0.2, "render": {"wall_ms": 9.1}},  # other images
            {"variant": "T", "error": "RuntimeError: out of memory"},
            {"variant": "base", "render_max_abs_diff": 0.0, "render": {"wall_ms": 11.0}},
        ]}
        path = tmp_path / "sweep.json"
        path.write_text(json.dumps(sweep))
        assert tool.chosen_variant(f"fastest:{path}") == "S" and tool.chosen_variant("G,Q,c80") == "G,Q,c80"
        assert tool.chosen_variant(f"fastest:{tmp_path / 'none.json'}") == "base"
        seen = []
        monkeypatch.setattr(cli, "main", lambda argv: seen.append((list(argv), render.OVERLAP_COUNT_READBACK)) or 0)
        assert tool.main([f"fastest:{path}", "bench", "--device", "cpu"]) == 0
        assert seen == [(["bench", "--device", "cpu"], False)]  # S: the counts read before write_splats
        assert render.OVERLAP_COUNT_READBACK and "with_variant: S" in capsys.readouterr().out
        with pytest.raises(SystemExit, match="x9"):
            tool.main(["x9", "bench"])
    finally:
        sys.path.remove(str(tools))


def test_kernels_folder_imported_by_its_own_name_is_the_package_module(tmp_path):
    """A script with the repo root on sys.path may `import kernels.splat`: it gets beings_warp.kernels.splat
    itself, not a second copy whose kernels (or swaps of them) the renderer never sees."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    script = (
        "import kernels.splat as a, beings_warp.kernels.splat as b\n"
        "from kernels import composite, descriptors, intrinsics, mpc\n"
        "import beings_warp.kernels as k\n"
        "assert a is b and descriptors is k.descriptors and mpc is k.mpc and composite is k.composite and intrinsics is k.intrinsics\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env={**os.environ, "PYTHONPATH": os.pathsep.join([str(root), *filter(None, [os.environ.get("PYTHONPATH")])])},
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]


def test_ptx_snapshot_compare_sees_an_instruction_and_not_a_line_record(tmp_path):
    """tools/cuda_ptx_snapshot.py's compare: snapshots that differ only in source-line records, comments and
    module hashes are the same; one changed instruction makes them differ (exit status 1), as does a build
    missing from one side."""
    tool = _tool("cuda_ptx_snapshot")
    ptx = ".visible .entry composite_shared_64_{h}_cuda_kernel_forward(\n.loc 1 {line} 0\n// {line}\n\tadd.f32 %f1, %f2, %f3;\n\tex2.approx.f32 %f4, %f1;\n"
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "k.ptx").write_text(tool.normalised(ptx.format(h="3f9a2c1d7e", line=805)))
    (b / "k.ptx").write_text(tool.normalised(ptx.format(h="a1b2c3d4e5", line=812)))
    assert tool.compare(a, b) == 0
    (b / "k.ptx").write_text(tool.normalised(ptx.format(h="a1b2c3d4e5", line=812).replace("add.f32", "sub.f32")))
    assert tool.compare(a, b) == 1
    (b / "k.ptx").write_text((a / "k.ptx").read_text())
    (a / "extra.ptx").write_text("x\n")
    assert tool.compare(a, b) == 1


def test_ptx_snapshot_compares_machine_code_where_it_has_it(tmp_path):
    """The snapshot's .sass (a line a kernel: the size and SHA-256 of its machine code, registers, local bytes)
    decides the compare where both sides have one: PTX that differs over the same machine code is the same
    build, and a changed machine code differs whatever the PTX. The lines are read from a real cubin: the
    GPU's compositor build, whose registers match cuda_registers' figure."""
    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    from beings_warp import render

    tool = _tool("cuda_ptx_snapshot")
    kernel = composite.composite_shared(64, **render.GPU_SHARED_BUILD, max_registers=render.GPU_SHARED_REGISTERS[64])
    own = kernel.module.options.get("block_dim")
    kernel.module.options["block_dim"] = kernel.shared_threads
    try:
        (cubin,) = wp.compile_aot_module(kernel.module, arch=ARCH, module_dir=tmp_path / "build", use_ptx=False)
    finally:
        kernel.module.options["block_dim"] = own
    (line,) = tool.machine_code(cubin.read_bytes()).splitlines()
    symbol, size, digest, registers, local = line.split()
    (row,) = _tool("cuda_registers").module_rows(kernel.module, kernel.shared_threads, ARCH)
    assert symbol == "composite_shared_64_r80_own_gather_H_cuda_kernel_forward", symbol
    assert int(size) > 1000 and len(digest) == 64 and registers == f"registers={row[2]}" and local == f"local={row[3]}", line
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "k.ptx").write_text("\tadd.f32 %f1, %f2, %f3;\n")
    (b / "k.ptx").write_text("\tadd.f32 %f7, %f2, %f3;\n")  # renamed virtual registers
    (a / "k.sass").write_text(line + "\n")
    (b / "k.sass").write_text(line + "\n")
    assert tool.compare(a, b) == 0
    (b / "k.ptx").write_text((a / "k.ptx").read_text())
    (b / "k.sass").write_text(line.replace(digest, "0" * 64) + "\n")
    assert tool.compare(a, b) == 1
    # a kernel moved to another build (module) with the same machine code is the same; gone from both, it differs
    (b / "k.sass").write_text("")
    (b / "m.ptx").write_text("x\n")
    (b / "m.sass").write_text(line + "\n")
    assert tool.compare(a, b) == 0
    (b / "m.sass").write_text("")
    assert tool.compare(a, b) == 1


def test_device_kernel_cache_lists_what_a_gpu_launches():
    """tools/device_kernel_cache.py prebuilds what a GPU render launches: the four kernel modules, the renderer's own
    GPU build of the shared compositor (render.GPU_SHARED_BUILD at its register budget and GPU_SHARED_UNROLL, with fast math and exact) and
    the records build per tile size, each module with the block size its launch uses, the one-thread-a-tile builds,
    and the fast-math builds of the binning kernels and the per-pixel compositor."""
    from beings_warp import render
    from beings_warp.kernels import composite

    tool = _tool("device_kernel_cache")
    builds = dict(tool.cuda_builds())
    gpu_8x8 = composite.composite_shared(64, **render.gpu_shared_build(64))
    assert builds[gpu_8x8.key] is gpu_8x8.module and gpu_8x8.key == "composite_shared_64_r80_fast_own_gather_pairs"
    assert {"beings_warp.kernels.splat", "beings_warp.kernels.composite", "beings_warp.kernels.descriptors", "beings_warp.kernels.mpc",
            "composite_shared_256", "composite_tiles_256", "composite_tiles_256_fast", "cell_histograms_8"} <= set(builds)
    from beings_warp.kernels import splat

    for k in (splat.chunk_visibility, splat.count_splats, splat.write_splats, composite.composite_pixels):  # the GPU's fast-math builds
        assert k in render.fast_math_kernels() and builds[f"{k.key}_fast_math"] is splat.kernel_build(k, fast_math=True).module
    exact_8x8 = composite.composite_shared(64, **render.gpu_shared_build(64, fast_math=False))  # RenderConfig(fast_math=False)
    assert builds[exact_8x8.key] is exact_8x8.module and exact_8x8.key == "composite_shared_64_r80_own_gather_pairs"
    for pixels in tool.SHARED_PIXELS:
        kernel = composite.composite_shared(pixels)
        assert builds[kernel.key].options["block_dim"] == kernel.shared_threads  # a block per tile, as the renderer launches it
