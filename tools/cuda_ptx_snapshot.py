"""The sm_90 PTX and machine code of the binning and compositor modules and of every shared-compositor build
the renderer or the register sweep makes, written with Warp's NVRTC on a machine without a GPU, so a refactor
can show that what a card runs did not change (or exactly where it did) before any card is had.

    python tools/cuda_ptx_snapshot.py --out /tmp/ptx-before      # at the old commit
    python tools/cuda_ptx_snapshot.py --out /tmp/ptx-after       # at the new one
    python tools/cuda_ptx_snapshot.py --compare /tmp/ptx-before /tmp/ptx-after

A snapshot holds, for each build, a .ptx with the module hashes and the source-line records (`.loc`, `.file`,
comments) taken out (those change with any edit of the kernels' sources, the instructions only with the code), and
a .sass: a line a kernel with the size and SHA-256 of its machine code (the cubin's `.text` section), its
registers and local bytes. The PTX can differ where the machine code does not (the compiler numbers its
virtual registers as the source's temporaries come; 2026-12-18: a fold of the compositor's row choice renamed
1,682 PTX lines of the two-pixel build whose machine code stayed byte for byte the same). The compare prints, for
each build, the machine code's `same` or `differs` and the PTX's differing lines, then matches every kernel by
name across the builds (so a kernel moved to another module still compares), and exits 1 if any kernel's machine
code differs or is on one side only (for a snapshot without .sass files: if any build's PTX differs or a build is
on one side only).
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import re
import shutil
import sys
import tempfile
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # cuda_registers

# name: composite_shared's arguments (pixels first); also "splat" and "composite", the modules of the binning kernels
# and of the per-pixel and per-tile compositors
BUILDS: dict[str, dict] = {
    "gather_64_r80": dict(pixels=64, gather=True, max_registers=80),  # the GPU's 8x8 build (render.GPU_SHARED_BUILD)
    "gather_64": dict(pixels=64, gather=True),
    "own_64": dict(pixels=64),  # records, each lane's own mask
    "own_16": dict(pixels=16),
    "own_36": dict(pixels=36),
    "warp_cull_64": dict(pixels=64, pixel_masks=False),
    "warp_cull_256": dict(pixels=256),  # 16x16 tiles
    "two_64": dict(pixels=64, lane_pixels=2),
    "two_256": dict(pixels=256, lane_pixels=2),
    "gather_pairs_64_r80": dict(pixels=64, gather=True, unroll=2, max_registers=80),
    "gather_fast_64": dict(pixels=64, gather=True, fast_math=True),
}


def normalised(ptx: str) -> str:
    """PTX without source-line records, comments and module hashes."""
    lines = [ln for ln in ptx.splitlines() if not re.match(r"\s*(\.loc|\.file|//)", ln)]
    return re.sub(r"_[0-9a-f]{7,}\w*", "_H", "\n".join(lines)) + "\n"


def machine_code(cubin: bytes) -> str:
    """A line a forward kernel of a cubin: its symbol (module hash taken out), the size and SHA-256 of its `.text`
    section, its registers and local bytes."""
    import cuda_registers

    resources = cuda_registers.kernel_resources(cubin)
    lines = []
    for section, header in cuda_registers._sections(cubin):
        symbol = section[len(".text."):]
        if section.startswith(".text.") and "_cuda_kernel_forward" in symbol:
            code = cubin[header[4]: header[4] + header[5]]
            res = resources.get(symbol, {})
            lines.append(f"{re.sub(r'_[0-9a-f]{7,}_', '_H_', symbol)} {len(code)} {hashlib.sha256(code).hexdigest()} "
                         f"registers={res.get('registers', 0)} local={res.get('local_bytes', 0)}")
    return "\n".join(sorted(lines)) + "\n"


def snapshot(out: Path, arch: int) -> None:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from beings_warp.kernels import composite, splat

    out.mkdir(parents=True, exist_ok=True)
    modules = {"splat": (wp.get_module(splat.__name__), 256), "composite": (wp.get_module(composite.__name__), 256)}
    for name, options in BUILDS.items():
        options = dict(options)
        kernel = composite.composite_shared(options.pop("pixels"), **options)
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
        module.options["block_dim"] = block
        with tempfile.TemporaryDirectory() as tmp:
            try:
                cubins = wp.compile_aot_module(module, arch=arch, module_dir=tmp, use_ptx=False)
            finally:
                module.options["block_dim"] = own
            (out / f"{name}.sass").write_text("".join(machine_code(Path(c).read_bytes()) for c in cubins))
        print(f"{name}: {out / (name + '.ptx')}, {name}.sass", flush=True)


def kernel_lines(folder: Path) -> dict[str, str] | None:
    """{kernel symbol: its machine-code line} over every .sass of a snapshot (None where a build has none), so
    a kernel moved to another module is matched by its name."""
    ptx = sorted(folder.glob("*.ptx"))
    if not all(p.with_suffix(".sass").exists() for p in ptx):
        return None
    lines: dict[str, str] = {}
    seen: Counter[str] = Counter()  # a kernel's overloads share its name once the hashes are out: name, name#1, ...
    for p in ptx:
        for line in p.with_suffix(".sass").read_text().splitlines():
            if line.strip():
                symbol = line.split()[0]
                lines[f"{symbol}#{seen[symbol]}" if seen[symbol] else symbol] = line
                seen[symbol] += 1
    return lines


def compare(a: Path, b: Path) -> int:
    """Print each build's machine code (same / differs) and PTX (same / lines differing), then every kernel's
    machine code matched by name across the builds; 1 where any kernel's machine code differs or is on one side
    only (where either snapshot lacks .sass files: where any build's PTX differs or a build is on one side only),
    else 0."""
    names = sorted({p.stem for p in a.glob("*.ptx")} | {p.stem for p in b.glob("*.ptx")})
    differing = 0
    for name in names:
        ptx_a, ptx_b = a / f"{name}.ptx", b / f"{name}.ptx"
        if not ptx_a.exists() or not ptx_b.exists():
            print(f"{name}: only in {a if ptx_a.exists() else b}")
            differing += 1
            continue
        x, y = ptx_a.read_text().splitlines(), ptx_b.read_text().splitlines()
        if x == y:
            ptx_note = f"PTX same ({len(x)} lines)"
        else:
            changed = sum(1 for ln in difflib.unified_diff(x, y, lineterm="", n=0) if ln[:1] in "+-" and ln[:3] not in ("+++", "---"))
            ptx_note = f"PTX {changed} lines differ (of {len(x)} / {len(y)})"
        sass_a, sass_b = a / f"{name}.sass", b / f"{name}.sass"
        if sass_a.exists() and sass_b.exists():
            same = sass_a.read_text() == sass_b.read_text()
            sizes = " / ".join(str(sum(int(ln.split()[1]) for ln in p.read_text().splitlines())) for p in (sass_a, sass_b))
            print(f"{name}: machine code {'same' if same else 'differs'} ({sizes} bytes), {ptx_note}")
        else:
            same = x == y
            print(f"{name}: {ptx_note} (no machine code on one side)")
        differing += not same
    kernels_a, kernels_b = kernel_lines(a), kernel_lines(b)
    if kernels_a is None or kernels_b is None:
        return 1 if differing else 0
    changed = sorted(k for k in kernels_a.keys() & kernels_b.keys() if kernels_a[k] != kernels_b[k])
    alone = sorted(kernels_a.keys() ^ kernels_b.keys())
    for k in changed:
        print(f"kernel {k}: machine code differs")
    for k in alone:
        print(f"kernel {k}: only in {a if k in kernels_a else b}")
    print(f"kernels, matched by name across the builds: {len(kernels_a.keys() & kernels_b.keys()) - len(changed)} the same, "
          f"{len(changed)} differ, {len(alone)} on one side only")
    return 1 if changed or alone else 0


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
