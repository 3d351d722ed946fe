"""The sm_90 PTX of the splat module and of every shared-compositor build the renderer or the register sweep
makes, written with Warp's NVRTC on a machine without a GPU, so a refactor can show that what a card runs did
not change (or exactly where it did) before any card is had.

    python tools/cuda_ptx_snapshot.py --out /tmp/ptx-before      # at the old commit
    python tools/cuda_ptx_snapshot.py --out /tmp/ptx-after       # at the new one
    python tools/cuda_ptx_snapshot.py --compare /tmp/ptx-before /tmp/ptx-after

A snapshot holds one .ptx a build with the module hashes and the source-line records (`.loc`, `.file`,
comments) taken out: those change with any edit of kernels/splat.py, the instructions only with the code.
The compare prints `same` or the count of differing lines for each build, and exits 1 if any differ.
"""

from __future__ import annotations

import argparse
import difflib
import re
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# name: composite_shared's arguments (pixels first); "splat": the module of the binning kernels
BUILDS: dict[str, dict] = {
    "gather_64_r80": dict(pixels=64, gather=True, max_registers=80),  # the GPU's 8x8 build (render.GPU_SHARED_BUILD)
    "gather_64": dict(pixels=64, gather=True),
    "own_64": dict(pixels=64),  # records, each lane's own mask
    "own_16": dict(pixels=16),
    "own_36": dict(pixels=36),
    "warp_cull_64": dict(pixels=64, pixel_masks=False),
    "warp_cull_256": dict(pixels=256),  # 16x16 tiles
    "two_64": dict(pixels=64, lane_pixels=2),
    "two_masks_64": dict(pixels=64, lane_pixels=2, record_masks=True),
    "two_256": dict(pixels=256, lane_pixels=2),
    "gather_pairs_64_r80": dict(pixels=64, gather=True, unroll=2, max_registers=80),
    "gather_packed_64": dict(pixels=64, gather=True, packed=True),
    "gather_fast_64": dict(pixels=64, gather=True, fast_math=True),
}


def normalised(ptx: str) -> str:
    """PTX without source-line records, comments and module hashes."""
    lines = [ln for ln in ptx.splitlines() if not re.match(r"\s*(\.loc|\.file|//)", ln)]
    return re.sub(r"_[0-9a-f]{7,}\w*", "_H", "\n".join(lines)) + "\n"


def snapshot(out: Path, arch: int) -> None:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from beings_warp.kernels import splat

    out.mkdir(parents=True, exist_ok=True)
    modules = {"splat": (wp.get_module(splat.__name__), 256)}
    for name, options in BUILDS.items():
        options = dict(options)
        kernel = splat.composite_shared(options.pop("pixels"), **options)
        modules[name] = (kernel.module, kernel.shared_threads)
    for name, (module, block) in modules.items():
        own = module.options.get("block_dim")
        module.options["block_dim"] = block  # the tile functions are compiled for the launch's block
        with tempfile.TemporaryDirectory() as tmp:
            try:
                wp.compile_aot_module(module, arch=arch, module_dir=tmp, use_ptx=True)
            finally:
                module.options["block_dim"] = own
            ptx = sorted(Path(tmp).glob("*.ptx"))
            if len(ptx) != 1:
                raise SystemExit(f"cuda_ptx_snapshot: {name}: expected one .ptx under {tmp}, found {len(ptx)}")
            (out / f"{name}.ptx").write_text(normalised(ptx[0].read_text()))
        print(f"{name}: {out / (name + '.ptx')}", flush=True)


def compare(a: Path, b: Path) -> int:
    names = sorted({p.name for p in a.glob("*.ptx")} | {p.name for p in b.glob("*.ptx")})
    differing = 0
    for name in names:
        if not (a / name).exists() or not (b / name).exists():
            print(f"{name}: only in {a if (a / name).exists() else b}")
            differing += 1
            continue
        x, y = (a / name).read_text().splitlines(), (b / name).read_text().splitlines()
        if x == y:
            print(f"{name}: same ({len(x)} lines)")
        else:
            changed = sum(1 for ln in difflib.unified_diff(x, y, lineterm="", n=0) if ln[:1] in "+-" and ln[:3] not in ("+++", "---"))
            print(f"{name}: {changed} lines differ (of {len(x)} / {len(y)})")
            differing += 1
    return 1 if differing else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="write a snapshot into this folder (replaced)")
    ap.add_argument("--compare", type=Path, nargs=2, metavar=("BEFORE", "AFTER"))
    ap.add_argument("--arch", type=int, default=90)
    args = ap.parse_args()
    if (args.out is None) == (args.compare is None):
        ap.error("give --out DIR or --compare BEFORE AFTER")
    if args.out is not None:
        shutil.rmtree(args.out, ignore_errors=True)
        snapshot(args.out, args.arch)
    else:
        sys.exit(compare(*args.compare))


if __name__ == "__main__":
    main()
