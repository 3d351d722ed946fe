"""Render throughput: views per second against batch size, resolution and splat count,
and batched rendering against one call per view.

    python tools/bench_render.py --device cuda --out bench.json
    python tools/bench_render.py --device cpu --quick

Scenes are the demo room (textured walls, floor, boxes) at splat spacings
chosen to reach each splat count; poses are random inside the room, as the
MPC's predicted views are. Each figure is the median of --repeats timed calls
after one warm-up call, with the device synchronised around each call.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import warp as wp  # noqa: E402

from beings_warp import Camera, Renderer  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation.bench import (  # noqa: E402,F401 (the other tools import these from here)
    RESOLUTIONS,
    machine_name,
    random_poses,
    room_with,
    time_call,
)


def bench(renderer: Renderer, poses: np.ndarray, repeats: int) -> dict:
    viewmats = renderer.view_matrices(poses)
    out = renderer.render(viewmats)
    t = time_call(lambda: renderer.render(viewmats), renderer.device, repeats)
    return {
        "views": len(poses),
        "seconds": t,
        "ms": t * 1e3,
        "views_per_s": len(poses) / t,
        "records": out.num_records,
        "intersections": out.num_intersections,
    }


def bench_loop(renderer: Renderer, poses: np.ndarray, repeats: int) -> float:
    viewmats = [renderer.view_matrices(p[None]) for p in poses]

    def loop():
        for vm in viewmats:
            renderer.render(vm)

    return time_call(loop, renderer.device, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--quick", action="store_true", help="smaller sweeps (CPU-sized)")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--out", type=Path, default=None, help="JSON file for the full results")
    args = ap.parse_args()
    device = resolve_device(args.device)
    quick = args.quick or device.is_cpu
    repeats = args.repeats or (3 if quick else 10)
    if quick:
        batches, res_list, splat_counts, base_splats, loop_batch = [1, 4, 16, 64], list(RESOLUTIONS), [10_000, 50_000, 200_000], 50_000, 16
        batch_for_sweeps = 16
    else:
        batches, res_list, splat_counts, base_splats, loop_batch = [1, 4, 16, 64, 256, 512, 1024], list(RESOLUTIONS), [10_000, 50_000, 200_000, 1_000_000], 200_000, 512
        batch_for_sweeps = 512
    info = {
        "machine": machine_name(device),
        "device": str(device),
        "warp": wp.__version__,
        "python": platform.python_version(),
        "repeats": repeats,
        "command": " ".join(sys.argv),
    }
    if device.is_cuda:
        try:
            info["nvidia_smi"] = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True).stdout.strip()
        except OSError:
            pass
    print(f"# {info['machine']} ({device}), warp {wp.__version__}, median of {repeats}", flush=True)
    results = {"info": info, "batch": [], "resolution": [], "splats": [], "loop": []}

    cam64 = Camera.from_fov(64, 48, 90.0)
    scene = room_with(base_splats)
    r = Renderer(scene, cam64, device=device)
    for b in batches:
        row = bench(r, random_poses(b), repeats) | {"splats": scene.num_gaussians, "resolution": "64x48"}
        results["batch"].append(row)
        print(f"batch {b:5d} @64x48, {scene.num_gaussians} splats: {row['ms']:9.2f} ms  {row['views_per_s']:10.0f} views/s", flush=True)
    for name in res_list:
        w, h = RESOLUTIONS[name]
        rr = Renderer(scene, Camera.from_fov(w, h, 90.0), device=device)
        row = bench(rr, random_poses(batch_for_sweeps), repeats) | {"splats": scene.num_gaussians, "resolution": name}
        results["resolution"].append(row)
        print(f"res {name:>8s}, batch {batch_for_sweeps}: {row['ms']:9.2f} ms  {row['views_per_s']:10.0f} views/s", flush=True)
    for n in splat_counts:
        sc = room_with(n)
        rr = Renderer(sc, cam64, device=device)
        row = bench(rr, random_poses(batch_for_sweeps), repeats) | {"splats": sc.num_gaussians, "resolution": "64x48"}
        results["splats"].append(row)
        print(f"splats {sc.num_gaussians:8d}, batch {batch_for_sweeps} @64x48: {row['ms']:9.2f} ms  {row['views_per_s']:10.0f} views/s", flush=True)
    # the built-in test field (hard task: ~215k splats), poses spread over its search space
    import beings_warp.evaluation.catalog as scenes

    field = scenes.load("test-field")
    fscene = field.splats("hard").scene
    rf = Renderer(fscene, cam64, device=device)
    fposes = random_poses(batch_for_sweeps, seed=3) * [1.8, 1.8, 0.6, 1.0] + [0, 0, 0.2, 0]
    row = bench(rf, fposes, repeats) | {"splats": fscene.num_gaussians, "resolution": "64x48", "scene": "test-field/hard"}
    results["field"] = [row]
    print(f"test-field hard ({fscene.num_gaussians} splats), batch {batch_for_sweeps} @64x48: {row['ms']:9.2f} ms  {row['views_per_s']:10.0f} views/s", flush=True)

    poses = random_poses(loop_batch, seed=1)
    batched = bench(r, poses, repeats)
    loop_s = bench_loop(r, poses, max(1, repeats // 3))
    results["loop"].append(
        {"views": loop_batch, "batched_ms": batched["ms"], "loop_ms": loop_s * 1e3, "speedup": loop_s / batched["seconds"], "splats": scene.num_gaussians}
    )
    print(f"loop of {loop_batch} single-view calls: {loop_s * 1e3:.1f} ms vs batched {batched['ms']:.2f} ms ({loop_s / batched['seconds']:.1f}x)", flush=True)

    # where the time goes in the headline case
    stage_poses = random_poses(loop_batch, seed=2)
    r.render(stage_poses)
    stages: dict[str, float] = {}
    for _ in range(repeats):
        r.render(stage_poses, timings=stages)
    results["stages"] = {k: v / repeats * 1e3 for k, v in stages.items()} | {"views": loop_batch, "splats": scene.num_gaussians}
    print("stages (ms, synchronised): " + ", ".join(f"{k} {v / repeats * 1e3:.2f}" for k, v in stages.items()), flush=True)

    # the summary table, last
    print("\n| case | views | splats | resolution | ms | views/s |\n|---|---|---|---|---|---|")
    for key in ("batch", "resolution", "splats", "field"):
        for row in results[key]:
            print(f"| {key} | {row['views']} | {row['splats']} | {row['resolution']} | {row['ms']:.2f} | {row['views_per_s']:.0f} |")
    lp = results["loop"][0]
    print(f"| loop of single calls | {lp['views']} | {lp['splats']} | 64x48 | {lp['loop_ms']:.1f} | {lp['views'] / lp['loop_ms'] * 1e3:.0f} |")
    print(f"\nbatched / per-view speed-up at {lp['views']} views: {lp['speedup']:.1f}x  ({info['machine']})")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
