"""Time one full MPC step (sample, render N*K views, describe, cost, resample) on the test field or another scene.

    python tools/bench_mpc.py --device cuda --samples 64 --horizon 8
    python tools/bench_mpc.py --device cpu --samples 32 --horizon 5
    python tools/bench_mpc.py --device cpu --samples 32 --horizon 5 --scene big-splats --prediction-lod 2   # large splats
    python tools/bench_mpc.py --device cpu --samples 32 --horizon 5 --scene room.toml --task main          # a manifest's task

--saturate-below and --merge-large give the planner's renderer those RenderConfig options (scenes of large splats,
docs/performance.md); --image-error VIEWS also prints its views' error against the scene as given.

--scene: "test-field" (the default), any scene name or manifest path with tasks (`--task` names one), or
"big-splats", the synthetic room of large splats (`beings_warp.scene.synthetic.big_splat_room`, 9,080 splats,
SH degree 3: a shop's aisle between shelves) from its centre, with the goal image rendered at (2, 0.3, 1.2, 2.8)
and the search box its aisle's (`BIG_SPLAT_SEARCH`).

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

from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.navigation.mpc import MPCConfig  # noqa: E402
from beings_warp.navigation.navigator import Navigator, NavigatorConfig  # noqa: E402
from beings_warp.render.camera import Camera  # noqa: E402
from beings_warp.render.renderer import Renderer  # noqa: E402

BIG_SPLATS = "big-splats"  # --scene's name for the synthetic room of large splats
BIG_SPLATS_START = (0.0, 0.0, 1.2, 0.0)  # its start and goal poses (x, y, z, yaw)
BIG_SPLATS_GOAL = (2.0, 0.3, 1.2, 2.8)


def bench_scene(name: str, task: str, spacing: float | None, device) -> dict:
    """The scene the step is timed on: its splats, goal image, camera, search box, start pose and a label."""
    if name == BIG_SPLATS:
        from beings_warp.scene.synthetic import BIG_SPLAT_SEARCH, big_splat_room

        scene = big_splat_room()
        camera = Camera.from_fov(320, 240, 90.0)
        goal = Renderer(scene, camera, str(device)).render(np.array([BIG_SPLATS_GOAL])).rgb.numpy()[0]
        lo, hi = BIG_SPLAT_SEARCH
        return {"scene": scene, "goal": goal, "camera": camera, "lo": lo, "hi": hi, "start": np.array(BIG_SPLATS_START), "label": BIG_SPLATS}
    field = scenes.load(name, spacing=spacing)
    m = field.manifest
    return {"scene": field.splats(task).scene, "goal": field.goal_image(task, device=str(device)), "camera": field.camera, "lo": m.search_min,
            "hi": m.search_max, "start": np.array(field.task(task).start), "label": f"{field.name}/{task}"}


def image_error(renderer: Renderer, scene, camera: Camera, lo, hi, views: int, device, seed: int = 0) -> dict:
    """The planner's views against the exact ones: `views` poses uniform over the search box (yaw uniform), rendered by
    `renderer` and by a renderer of `scene` as given (its tile size, no LOD, no option); mean and 99th-percentile
    |RGB| and PSNR = 10 log10(1 / mean squared error) in dB."""
    from beings_warp.render.renderer import RenderConfig

    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(lo, hi, (views, 3)), rng.uniform(-np.pi, np.pi, views)])
    exact = Renderer(scene, camera, str(device), RenderConfig(tile_size=renderer.config.tile_size), cpu_threads=renderer.cpu_threads)
    d = renderer.render(poses).rgb.numpy().astype(np.float64) - exact.render(poses).rgb.numpy()
    mse = float(np.mean(d**2))
    return {"mean_abs_rgb": float(np.abs(d).mean()), "p99_abs_rgb": float(np.percentile(np.abs(d), 99)),
            "psnr_db": 10.0 * np.log10(1.0 / mse) if mse > 0 else float("inf"), "error_views": views}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--scene", default="test-field", help=f"a scene name or manifest path, or {BIG_SPLATS!r} (the synthetic room of large splats)")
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
    ap.add_argument("--saturate-below", type=float, default=None,
                    help="RenderConfig.saturate_below of the rollout views (default None: the published stop at T < 1e-4)")
    ap.add_argument("--merge-large", type=float, default=None, help="RenderConfig.merge_large of the rollout views (default None: not merged)")
    ap.add_argument("--image-error", type=int, default=0, metavar="VIEWS",
                    help="also render VIEWS poses drawn uniformly over the search box with the planner's renderer and with the scene as given "
                         "(no LOD, no option) and print the image error (mean |RGB|, 99th percentile, PSNR)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    device = resolve_device(args.device)
    bs = bench_scene(args.scene, args.task, args.spacing, device)
    rows = []
    from bench_render import machine_name

    name = machine_name(device)
    splats = bs["scene"].num_gaussians
    print(
        f"# MPC step on {name} ({device}), {bs['label']} ({splats} splats, prediction voxel {args.prediction_voxel}, LOD {args.prediction_lod} px), "
        f"views {args.width}x{args.height}, tiles {args.tile_size or 'auto (16 CPU, 8 CUDA)'}, "
        f"chunk {args.chunk_size or 'auto'}, compositor {args.compositor}, saturate below {args.saturate_below}, merge large {args.merge_large}, median of {args.repeats}",
        flush=True,
    )
    for n in args.samples:
        for k in args.horizon:
            cfg = NavigatorConfig(
                mpc=MPCConfig(num_samples=n, horizon=k), view_width=args.width, view_height=args.height, prediction_voxel=args.prediction_voxel,
                prediction_lod=args.prediction_lod,
            )
            nav = Navigator(bs["scene"], bs["goal"], bs["camera"], bs["lo"], bs["hi"], cfg, device=str(device))
            options = {"tile_size": args.tile_size, "chunk_size": args.chunk_size, "compositor": args.compositor if args.compositor != "auto" else None,
                       "saturate_below": args.saturate_below, "merge_large": args.merge_large}
            options = {k: v for k, v in options.items() if v is not None}
            if options:  # the planner's renderer, other settings
                from dataclasses import replace

                rc = replace(nav.mpc.renderer.config, **options)
                nav.mpc.renderer = Renderer(nav.mpc.renderer.scene, nav.view_camera, str(device), rc, cpu_threads=nav.mpc.renderer.cpu_threads)
            nav.mpc.sync_timings = True
            state = bs["start"]
            times, cpu_times, stages = [], [], {}
            for r in range(args.repeats + 2):
                wp.synchronize_device(device)
                t0, c0 = time.perf_counter(), time.process_time()
                plan = nav.mpc.plan(state, nav.belief, nav.goal_descriptor)
                wp.synchronize_device(device)
                if r >= 2:
                    times.append(time.perf_counter() - t0)
                    cpu_times.append(time.process_time() - c0)  # the process's CPU seconds, all its threads (less moved by a shared machine)
                    for key, v in plan.timings.items():
                        stages.setdefault(key, []).append(v)
            row = {"N": n, "K": k, "views": n * k, "ms": statistics.median(times) * 1e3, "cpu_ms": statistics.median(cpu_times) * 1e3,
                   "ms_all": [round(t * 1e3, 2) for t in times]}
            row |= {f"{key}_ms": statistics.median(v) * 1e3 for key, v in stages.items()}
            rows.append(row)
            print(f"N={n:4d} K={k:3d} ({n * k:5d} views): {row['ms']:9.2f} ms (process CPU {row['cpu_ms']:.0f} ms)  " + "  ".join(f"{key} {statistics.median(v) * 1e3:.2f}" for key, v in stages.items()), flush=True)
            if args.image_error:
                row |= image_error(nav.mpc.renderer, bs["scene"], nav.view_camera, bs["lo"], bs["hi"], args.image_error, device)
                print(f"  image error over {args.image_error} views against the scene as given: mean |RGB| {row['mean_abs_rgb']:.4f}, "
                      f"p99 {row['p99_abs_rgb']:.3f}, PSNR {row['psnr_db']:.1f} dB", flush=True)
    print("\n| N | K | views | step ms | sample | render+describe | cost | resample |\n|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['N']} | {r['K']} | {r['views']} | {r['ms']:.2f} | {r.get('sample_ms', 0):.2f} | {r.get('render_describe_ms', 0):.2f} | {r.get('cost_ms', 0):.2f} | {r.get('resample_ms', 0):.2f} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"device": name, "scene": bs["label"], "splats": splats, "prediction_voxel": args.prediction_voxel, "prediction_lod": args.prediction_lod,
                                              "saturate_below": args.saturate_below, "merge_large": args.merge_large, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
