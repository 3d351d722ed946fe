"""uint32 against int64 sort keys (render.NARROW_SORT_KEYS) on the render's stages: the same images, so only
the time differs. Renders the test field's views with the device synchronised after each stage
(Renderer.render's `timings`), the two key types alternating, and prints the median ms of each stage.

    python tools/sort_keys_ab.py [--device cpu] [--views 160] [--lod 2] [--tile-size 16] [--repeats 3] [--split]

--split: the uint32 side also renders a call past 16-bit tile numbers (e.g. 2,048 views at 64x48 with 8x8 tiles) in
passes that fit uint32 keys (render.SPLIT_FOR_NARROW_KEYS), where it would otherwise sort int64 keys too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import warp as wp  # noqa: E402

from bench_render import machine_name  # noqa: E402

from beings_warp import Camera, RenderConfig, Renderer, scenes  # noqa: E402
from beings_warp import render as render_module  # noqa: E402
from beings_warp.bench import field_views  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--views", type=int, default=160, help="160: the CPU MPC step's N = 32, K = 5")
    ap.add_argument("--lod", type=float, default=2.0, help="screen-space LOD in pixels (0: the splats as given)")
    ap.add_argument("--tile-size", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3, help="rounds of (int64, uint32), 3 timed renders each")
    ap.add_argument("--split", action="store_true", help="uint32 keys past 16-bit tile numbers too, in passes (render.SPLIT_FOR_NARROW_KEYS)")
    args = ap.parse_args()
    device = resolve_device(args.device)
    scene = scenes.load("test-field").splats("hard").scene
    poses = field_views(args.views)[1]
    config = RenderConfig(tile_size=args.tile_size, lod_pixels=args.lod or None)
    runs: dict[bool, list[dict]] = {False: [], True: []}
    images = {}
    for _ in range(args.repeats):
        for narrow in (False, True):
            render_module.NARROW_SORT_KEYS = narrow
            render_module.SPLIT_FOR_NARROW_KEYS = narrow and args.split
            r = Renderer(scene, Camera.from_fov(64, 48, 90.0), device=str(device), config=config)
            vm = r.view_matrices(poses)
            images[narrow] = r.render(vm).numpy()  # warm-up (and the image compared below)
            for _ in range(3):
                t: dict[str, float] = {}
                r.render(vm, timings=t)
                runs[narrow].append(t)
    render_module.NARROW_SORT_KEYS, render_module.SPLIT_FOR_NARROW_KEYS = True, False
    same = all(np.array_equal(a, b) for a, b in zip(images[False], images[True]))
    print(f"# {machine_name(device)}, {args.views} views 64x48, LOD {args.lod} px, {args.tile_size}x{args.tile_size} tiles, "
          f"median of {3 * args.repeats}{', uint32 in passes where needed (--split)' if args.split else ''}; images equal: {same}\n")
    stages = list(runs[True][0])
    print("| keys | " + " | ".join(f"{s} ms" for s in stages) + " |\n|---|" + "---|" * len(stages))
    for narrow in (False, True):
        row = [float(np.median([t[s] for t in runs[narrow]])) * 1e3 for s in stages]
        print(f"| {'uint32' if narrow else 'int64'} | " + " | ".join(f"{v:.1f}" for v in row) + " |")
    if not same:
        raise SystemExit("sort_keys_ab: the two key types gave different images")


if __name__ == "__main__":
    main()
