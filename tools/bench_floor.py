"""A floor for the render: the least time any renderer could take for the same views on this card.

    python tools/bench_floor.py --device cuda --views 512 --splats 200000

Counts, for one batched render of V views at 64x48 (the headline case), the
bytes that must move and the arithmetic that must be done, and divides by the
card's measured copy bandwidth and fp32 rate (measured here with torch: a
device-to-device copy, and an fp32 matrix product with TF32 off):

- bytes: every Gaussian's parameters read once (means, scales, quaternion,
  opacity, SH), and the images written (RGB + alpha + depth, float32);
- arithmetic: projecting every (view, Gaussian) pair (about 90 flops: the
  world-to-camera transform, the EWA Jacobian and 2-D covariance, its inverse,
  the culling tests), plus evaluating every (pixel, Gaussian) pair the tiles
  hand to the compositor (about 12 flops: the conic quadratic, exp, blend),
  with the pair counts our renderer measured. The sort is left out (a floor).

The floor is max(bytes / bandwidth, flops / fp32 rate); the table prints it
beside our measured time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import warp as wp  # noqa: E402
from bench_render import random_poses, room_with, time_call  # noqa: E402

from beings_warp import Camera, Renderer  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation.bench import card_rates, render_floor  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--views", type=int, default=512)
    ap.add_argument("--splats", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    import torch

    device = resolve_device(args.device)
    if not device.is_cuda:
        raise SystemExit("the floor is computed from a GPU's measured rates: pass --device cuda")
    tdev = torch.device("cuda", device.ordinal)
    scene = room_with(args.splats)
    cam = Camera.from_fov(64, 48, 90.0)
    r = Renderer(scene, cam, device=device)
    vm = r.view_matrices(random_poses(args.views))
    out = r.render(vm)
    measured = time_call(lambda: r.render(vm), device, args.repeats)
    v, g = args.views, scene.num_gaussians
    bw, rate = card_rates(torch, tdev)
    fl = render_floor(scene, v, cam.width * cam.height, r.config.tile_size**2, out.num_intersections, bw, rate)
    bytes_moved, flops, floor_mem, floor_alu, floor = fl["bytes"], fl["flops"], fl["floor_memory_ms"] / 1e3, fl["floor_arithmetic_ms"] / 1e3, fl["floor_ms"] / 1e3
    card = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True).stdout.strip()
    res = {
        "card": card, "views": v, "splats": g, "records": out.num_records, "tile_pairs": out.num_intersections,
        "bytes": bytes_moved, "flops": flops, "copy_bandwidth_Bps": bw, "fp32_flops": rate,
        "floor_memory_ms": floor_mem * 1e3, "floor_arithmetic_ms": floor_alu * 1e3, "floor_ms": floor * 1e3,
        "measured_ms": measured * 1e3, "warp": wp.__version__,
    }
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))
    print(f"{card}\n{v} views 64x48, {g} splats: {out.num_records} (view, splat) records, {out.num_intersections} (tile, splat) pairs")
    print(f"copy {bw / 1e12:.2f} TB/s, fp32 {rate / 1e12:.1f} TFLOP/s")
    print("| bytes | flops | floor (memory) ms | floor (arithmetic) ms | floor ms | measured ms | measured / floor |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {bytes_moved / 1e6:.1f} MB | {flops / 1e9:.2f} G | {floor_mem * 1e3:.3f} | {floor_alu * 1e3:.3f} | {floor * 1e3:.3f} | {measured * 1e3:.2f} | {measured / floor:.1f}x |")


if __name__ == "__main__":
    main()
