"""The renderer issue's headline case, alone: 512 views at 64x48 of a 200k-splat room, one batched call
against one call per view. Median of --repeats after a warm-up, device synchronised.

    python tools/bench_headline.py --device cuda
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_render import machine_name, random_poses, room_with, time_call  # noqa: E402

from beings_warp import Camera, RenderConfig, Renderer  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--views", type=int, default=512)
    ap.add_argument("--splats", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--tile-size", type=int, default=16)
    ap.add_argument("--chunk-size", type=int, nargs="+", default=[None], help="one or more culling chunk sizes to time")
    ap.add_argument("--compositor", default="auto", choices=["auto", "pixels", "shared", "tiles"])
    ap.add_argument("--stages", action="store_true", help="also print the synchronised stage split (mean of 5 calls)")
    args = ap.parse_args()
    device = resolve_device(args.device)
    scene = room_with(args.splats)
    for chunk in args.chunk_size:
        config = RenderConfig(tile_size=args.tile_size, chunk_size=chunk, compositor=args.compositor)
        r = Renderer(scene, Camera.from_fov(64, 48, 90.0), device=device, config=config)
        vm = r.view_matrices(random_poses(args.views))
        singles = [r.view_matrices(p[None]) for p in random_poses(args.views)]
        batched = time_call(lambda: r.render(vm), device, args.repeats)
        loop = time_call(lambda: [r.render(s) for s in singles], device, max(1, args.repeats // 5))
        print(
            f"{machine_name(device)}: {args.views} views 64x48, {scene.num_gaussians} splats, tiles {args.tile_size}, "
            f"chunk {r.chunk_size}, {r.compositor}: batched {batched * 1e3:.2f} ms "
            f"({args.views / batched:.0f} views/s), one call per view {loop * 1e3:.1f} ms, speed-up {loop / batched:.1f}x",
            flush=True,
        )
        if args.stages:
            stages: dict[str, float] = {}
            for _ in range(5):
                r.render(vm, timings=stages)
            print("  stages (ms, synchronised): " + ", ".join(f"{k} {v * 1e3 / 5:.2f}" for k, v in stages.items()), flush=True)


if __name__ == "__main__":
    main()
