"""Registers and local-memory (spill) bytes per thread of every CUDA kernel, for sm_90 (H100, H200), on a
machine without a GPU: each module is compiled to a cubin with Warp's NVRTC for the block size it is
launched with, and the counts are read from the cubin's .nv.info section (the figures Nsight Compute
reports: on an H200 it gave 122 registers for composite_shared_64 with the batch gathered by
wp.tile_load_indexed, 96 for write_splats, 79 for count_splats, 40 for chunk_visibility, the same as here).

    python tools/cuda_registers.py [--arch 90]

Resident warps per SM follow: 65,536 registers / (registers x block threads, in blocks), at most 64 warps
and 32 blocks. A register budget (`__maxnreg__`, composite.SHARED_MAX_REGISTERS) trades spills (the local bytes)
for warps.
"""

from __future__ import annotations

import argparse
import struct

import warp as wp  # noqa: E402

from beings_warp.kernels import composite, descriptors, mpc, splat  # noqa: E402

EIATTR_REGCOUNT = 0x2F
EIATTR_FRAME_SIZE = 0x11
EIFMT_SVAL = 0x04


def _sections(data: bytes) -> list[tuple[str, tuple]]:
    """(name, header) of each section of a little-endian ELF64 file."""
    shoff = struct.unpack_from("<Q", data, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    headers = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    names = headers[shstrndx][4]
    return [(data[names + h[0]: data.index(b"\0", names + h[0])].decode(), h) for h in headers]


def kernel_resources(cubin: bytes) -> dict[str, dict[str, int]]:
    """{kernel symbol: {"registers": n, "local_bytes": n}} from a cubin's global .nv.info attributes."""
    sections = _sections(cubin)
    symtab = next(h for name, h in sections if name == ".symtab")
    strtab = sections[symtab[6]][1][4]
    symbols = []
    for i in range(symtab[5] // 24):
        name = struct.unpack_from("<I", cubin, symtab[4] + i * 24)[0]
        symbols.append(cubin[strtab + name: cubin.index(b"\0", strtab + name)].decode())
    out: dict[str, dict[str, int]] = {}
    for name, h in sections:
        if name != ".nv.info":
            continue
        pos, end = h[4], h[4] + h[5]
        while pos < end:
            fmt, attr = cubin[pos], cubin[pos + 1]
            if fmt != EIFMT_SVAL:
                pos += 4
                continue
            size = struct.unpack_from("<H", cubin, pos + 2)[0]
            symbol, value = struct.unpack_from("<II", cubin, pos + 4)
            key = {EIATTR_REGCOUNT: "registers", EIATTR_FRAME_SIZE: "local_bytes"}.get(attr)
            if key:
                out.setdefault(symbols[symbol], {})[key] = value
            pos += 4 + size
    return out


def resident_warps(registers: int, block_threads: int) -> int:
    """Warps an SM keeps resident (sm_90: 65,536 registers, allocated per warp in units of 256; 64 warps,
    32 blocks), by registers alone."""
    per_warp = -(-registers * 32 // 256) * 256
    warps_per_block = -(-block_threads // 32)
    blocks = min(32, 65536 // (per_warp * warps_per_block), 64 // warps_per_block)
    return blocks * warps_per_block


def module_rows(module, block_threads: int, arch: int) -> list[tuple[str, int, int, int, int]]:
    """(kernel, block threads, registers, local bytes, resident warps) of a module's forward kernels, built
    for blocks of `block_threads` (the tile functions are compiled for the block size; the module's own option is
    put back after)."""
    own = module.options.get("block_dim")
    module.options["block_dim"] = block_threads
    try:
        paths = wp.compile_aot_module(module, arch=arch, use_ptx=False)
    finally:
        module.options["block_dim"] = own
    rows = []
    for path in paths:
        for symbol, res in sorted(kernel_resources(path.read_bytes()).items()):
            if "_cuda_kernel_forward" in symbol:
                name = symbol.split("_cuda_kernel_forward")[0].rsplit("_", 1)[0]
                regs = res.get("registers", 0)
                rows.append((name, block_threads, regs, res.get("local_bytes", 0), resident_warps(regs, block_threads)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arch", type=int, default=90)
    args = ap.parse_args()
    wp.init()
    rows = []
    for module in (splat, composite, descriptors, mpc):  # launched with Warp's default block of 256 threads
        rows += module_rows(wp.get_module(module.__name__), 256, args.arch)
    for pixels in (64, 256):  # the shared compositor runs one block per tile (8x8: each lane's own mask; 16x16: the warp cull)
        for fast in (False, True):
            kernel = composite.composite_shared(pixels, fast_math=fast)
            rows += module_rows(kernel.module, kernel.shared_threads, args.arch)
    rows += module_rows(descriptors.cell_histograms(8).module, 256, args.arch)
    for pixels in (64, 256, 1024, 4096):  # a thread a tile (the CPU's compositor), its tile in local memory: frames grow with the tile
        rows += module_rows(composite.composite_tiles(pixels).module, 256, args.arch)
    print(f"sm_{args.arch}, warp {wp.__version__} (NVRTC cubin)\n")
    print("| kernel | block threads | registers | local (spill) bytes | resident warps / SM (registers alone) |\n|---|---|---|---|---|")
    for name, block, regs, local, warps in rows:
        print(f"| {name} | {block} | {regs} | {local} | {warps} |")


if __name__ == "__main__":
    main()
