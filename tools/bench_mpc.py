"""Time one full MPC step (sample, render N*K views, describe, cost, resample) on the test field.

    python tools/bench_mpc.py --device cuda --samples 64 --horizon 8
    python tools/bench_mpc.py --device cpu --samples 32 --horizon 5

Median of --repeats plan() calls after two warm-up calls, device synchronised,
with the split into stages; the vocabulary is fitted (or loaded from the cache)
before timing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import warp as wp  # noqa: E402

from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.navigation.mpc import MPCConfig  # noqa: E402
from beings_warp.navigation.navigator import Navigator, NavigatorConfig  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--task", default="hard")
    ap.add_argument("--samples", type=int, nargs="+", default=[64])
    ap.add_argument("--horizon", type=int, nargs="+", default=[8])
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--height", type=int, default=48)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--spacing", type=float, default=None, help="build the field at this splat spacing (m)")
    ap.add_argument("--prediction-voxel", type=float, default=None, help="render predictions from the scene merged per voxel (m)")
    ap.add_argument("--prediction-lod", type=float, default=None, help="render predictions with the screen-space LOD at this many pixels")
    ap.add_argument("--tile-size", type=int, default=None, help="rasteriser tile side in pixels (default: the navigator's, 16 on CPU, 8 on CUDA)")
    ap.add_argument("--chunk-size", type=int, default=None, help="Gaussians per culling chunk (default: the renderer's choice)")
    ap.add_argument("--compositor", default="auto", choices=["auto", "pixels", "shared", "tiles"])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    device = resolve_device(args.device)
    field = scenes.load("test-field", spacing=args.spacing)
    task = field.task(args.task)
    goal = field.goal_image(args.task, device=str(device))
    m = field.manifest
    rows = []
    from bench_render import machine_name

    name = machine_name(device)
    splats = field.splats(args.task).scene.num_gaussians
    print(
        f"# MPC step on {name} ({device}), test-field/{args.task} ({splats} splats, prediction voxel {args.prediction_voxel}), "
        f"views {args.width}x{args.height}, tiles {args.tile_size or 'auto (16 CPU, 8 CUDA)'}, "
        f"chunk {args.chunk_size or 'auto'}, compositor {args.compositor}, median of {args.repeats}",
        flush=True,
    )
    for n in args.samples:
        for k in args.horizon:
            cfg = NavigatorConfig(
                mpc=MPCConfig(num_samples=n, horizon=k), view_width=args.width, view_height=args.height, prediction_voxel=args.prediction_voxel,
                prediction_lod=args.prediction_lod,
            )
            nav = Navigator(field.splats(args.task).scene, goal, field.camera, m.search_min, m.search_max, cfg, device=str(device))
            if (args.tile_size, args.chunk_size, args.compositor) != (None, None, "auto"):  # the planner's renderer, other settings
                from beings_warp import RenderConfig, Renderer

                tile = args.tile_size or nav.mpc.renderer.config.tile_size
                rc = RenderConfig(tile_size=tile, chunk_size=args.chunk_size, compositor=args.compositor, lod_pixels=args.prediction_lod)
                nav.mpc.renderer = Renderer(nav.mpc.renderer.scene, nav.view_camera, str(device), rc)
            nav.mpc.sync_timings = True
            state = np.array(task.start)
            times, stages = [], {}
            for r in range(args.repeats + 2):
                wp.synchronize_device(device)
                t0 = time.perf_counter()
                plan = nav.mpc.plan(state, nav.belief, nav.goal_descriptor)
                wp.synchronize_device(device)
                if r >= 2:
                    times.append(time.perf_counter() - t0)
                    for key, v in plan.timings.items():
                        stages.setdefault(key, []).append(v)
            row = {"N": n, "K": k, "views": n * k, "ms": statistics.median(times) * 1e3}
            row |= {f"{key}_ms": statistics.median(v) * 1e3 for key, v in stages.items()}
            rows.append(row)
            print(f"N={n:4d} K={k:3d} ({n * k:5d} views): {row['ms']:9.2f} ms  " + "  ".join(f"{key} {statistics.median(v) * 1e3:.2f}" for key, v in stages.items()), flush=True)
    print("\n| N | K | views | step ms | sample | render+describe | cost | resample |\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['N']} | {r['K']} | {r['views']} | {r['ms']:.2f} | {r.get('sample_ms', 0):.2f} | {r.get('render_describe_ms', 0):.2f} | {r.get('cost_ms', 0):.2f} | {r.get('resample_ms', 0):.2f} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"device": name, "splats": splats, "prediction_voxel": args.prediction_voxel, "prediction_lod": args.prediction_lod, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
