"""Build, on a machine without a GPU, the sm_90 (H100, H200) kernel cache that a fresh GPU host would otherwise
compile before its first launches (NVRTC takes about 25 s for the binning module and 2-6 s a compositor build,
and a render test builds several), for a host whose time is short or that has no compiler cache of its own.

    pip install --no-deps --target .device-warp/host "warp-lang==$(cat .device-warp/version)"   # once: the card's Warp
    PYTHONPATH=.device-warp/host:. python tools/device_kernel_cache.py [--out .device-cache] [--arch 90]

Each module the renderer, the MPC and the descriptors launch on a GPU is compiled with Warp's NVRTC
(`wp.compile_aot_module`) for the block size it is launched with, into OUT/<warp version>/ as Warp's own
kernel cache lays it out (a module's hash does not depend on the checkout's path), sources dropped. The
device's Warp must be this Warp's version (a cache is per version): run it with the version in
.device-warp/version. On the device, copy OUT/<version> to ~/.cache/warp/ (Warp's default cache) before the
first launch; a module whose build differs there (other code, options or block size) is compiled as before.
Warp's load lines ("(cached)" or "(compiled)") show which were found: tools/gpu_checks.sh prints them first.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import warp as wp  # noqa: E402

SHARED_PIXELS = (9, 16, 25, 64, 144, 256, 1024)  # the tests' and the defaults' tile sizes (3, 4, 5, 8, 12, 16, 32 px sides)
TILE_PIXELS = (9, 25, 64, 144, 256)  # the one-thread-a-tile compositor: tiles up to 16x16 on a GPU
HISTOGRAM_BINS = (8,)  # VladConfig.bins


def cuda_builds() -> list[tuple[str, object]]:
    """(name, Warp module) of every build a GPU render, MPC step or descriptor launches, each with the block size
    it is launched with among its options (composite_shared's builds carry theirs)."""
    import beings_warp.render.renderer as render
    from beings_warp.kernels import composite, descriptors, mpc, splat

    builds = {m.__name__: wp.get_module(m.__name__) for m in (splat, composite, descriptors, mpc)}  # default blocks of 256
    shared = [composite.composite_shared(pixels, fast_math=fast) for pixels in SHARED_PIXELS for fast in (True, False)]  # a GPU's default, and exact
    builds.update((kernel.key, kernel.module) for kernel in shared)
    builds.update((f"composite_tiles_{p}{'_fast' if fast else ''}", composite.composite_tiles(p, fast).module) for p in TILE_PIXELS for fast in (False, True))
    builds.update((f"cell_histograms_{b}", descriptors.cell_histograms(b).module) for b in HISTOGRAM_BINS)
    # the fast-math builds of the binning and the per-pixel compositor, each in a module of its own (bin_splats_serial runs on CPUs only)
    builds.update((f"{k.key}_fast_math", splat.kernel_build(k, fast_math=True).module) for k in render.fast_math_kernels() if k is not splat.bin_splats_serial)
    return list(builds.items())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / ".device-cache")
    ap.add_argument("--arch", type=int, default=90)
    args = ap.parse_args()
    wanted = (ROOT / ".device-warp" / "version").read_text().strip() if (ROOT / ".device-warp" / "version").is_file() else None
    if wanted and wp.__version__ != wanted:
        print(f"device_kernel_cache: this is warp {wp.__version__}, the device's is {wanted} (.device-warp/version): a cache is per "
              f"version; run with PYTHONPATH=.device-warp/host:. after pip install --target .device-warp/host warp-lang=={wanted}", file=sys.stderr)
        return 2
    wp.config.quiet = True
    wp.config.kernel_cache_dir = str(args.out)  # (Warp adds the version's folder)
    wp.init()
    cache = Path(wp.config.kernel_cache_dir)
    t0 = time.perf_counter()
    for name, module in cuda_builds():
        t = time.perf_counter()
        wp.compile_aot_module(module, arch=args.arch, use_ptx=False)
        print(f"{name}: {time.perf_counter() - t:.1f} s", flush=True)
    for source in cache.glob("*/*.cu"):  # the device loads the cubin and its meta; the source only rebuilds
        source.unlink()
    size = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file())
    print(f"{cache}: {len(list(cache.iterdir()))} modules, {size / 1e6:.1f} MB, {time.perf_counter() - t0:.0f} s (warp {wp.__version__}, sm_{args.arch})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
