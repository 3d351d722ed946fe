"""Where a GPU render and a GPU MPC step spend their time, kernel by kernel (Warp's CUDA activity timing).

    python tools/gpu_profile.py --device cuda [--compositors pixels shared] [--tile-sizes 8 16] [--scene room1m]
        [--render-lods 0.5] [--out prof.json]

Two cases, each after warm-up calls: (1) the renderer's headline batch (512 views
at 64x48) of the test field (Hard, 215,670 splats; --scene room1m: random views of
the demo room at about 1M splats) for each compositor and tile size, and with the
screen-space LOD at each --render-lods; (2) one MPC step, N = 64, K = 8 at 64x48 on the test field, with the full
splats, with the rollouts merged per 0.12 m voxel and with the screen-space LOD at
1 and 2 pixels, eager and replayed as a
CUDA graph, with the compositor that was fastest at 8x8 tiles in (1). For each: the wall time
of a call (median of --repeats, device synchronised around it), and the device
time of every kernel, copy and memset recorded by `wp.timing_begin` during
--repeats calls (summed per name, divided by the calls). Wall minus device time
is what the host adds: Python, launches, syncs.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import warp as wp  # noqa: E402
from bench_render import machine_name  # noqa: E402

from beings_warp import Camera, RenderConfig, Renderer  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.evaluation.bench import field_views, random_poses, room_with, time_call  # noqa: E402
from beings_warp.navigation.mpc import MPCConfig  # noqa: E402
from beings_warp.navigation.navigator import Navigator, NavigatorConfig  # noqa: E402


def profile(fn, device, repeats: int) -> dict:
    """Wall ms per call (median) and device ms per call by activity name."""
    fn()  # time_call adds the second warm-up
    wall = time_call(fn, device, repeats)
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    for _ in range(repeats):
        fn()
    results = wp.timing_end()
    by_name: dict[str, list[float]] = {}
    for r in results:
        by_name.setdefault(r.name, []).append(r.elapsed)
    acts = {k: {"calls": len(v) / repeats, "ms": sum(v) / repeats} for k, v in by_name.items()}
    return {"wall_ms": wall * 1e3, "device_ms": sum(a["ms"] for a in acts.values()), "activities": acts}


def stage_ms(renderer, viewmats, repeats: int) -> dict:
    """Median ms of each render stage (project / bin / sort / composite) with the device synchronised after
    each (Renderer.render's `timings`): the sort (Warp's CUB radix sort) is not in Warp's activity timing."""
    runs = []
    for _ in range(repeats + 1):  # the first warms up
        t: dict[str, float] = {}
        renderer.render(viewmats, timings=t)
        runs.append(t)
    return {k: float(np.median([t[k] for t in runs[1:]])) * 1e3 for k in runs[-1]}


def graph_experiment(nav, state, device, repeats: int) -> dict:
    """The step's render + describe + D three ways: counted (one host sync), sync-free, and replayed as a
    CUDA graph captured from the sync-free call (wall ms per call, median)."""
    from beings_warp.navigation.similarity import dissimilarity

    mpc = nav.mpc
    controls = mpc._candidates()
    vm = mpc.renderer.view_matrices(mpc.motion.rollout(state, controls).reshape(-1, 4))

    def run(sync: bool):
        views = mpc.renderer.render(vm, sync=sync)
        return dissimilarity(nav.goal_descriptor, mpc.extractor.describe(views.rgb)), views

    def timed(fn) -> float:
        return time_call(fn, device, repeats) * 1e3

    res = {"counted_ms": timed(lambda: run(True)), "sync_free_ms": timed(lambda: run(False))}
    try:
        reference = run(True)[0].numpy()
        with wp.ScopedCapture(device) as cap:
            dis, views = run(False)
        res["graph_ms"] = timed(lambda: wp.capture_launch(cap.graph))
        wp.capture_launch(cap.graph)
        res["graph_complete"] = float(views.check())
        res["graph_max_abs_D_diff"] = float(abs(dis.numpy() - reference).max())
    except Exception as exc:  # report, keep profiling
        res["error"] = f"{type(exc).__name__}: {exc}"
    return res


def show(label: str, p: dict) -> None:
    print(f"\n## {label}: wall {p['wall_ms']:.2f} ms, device {p['device_ms']:.2f} ms, host adds {p['wall_ms'] - p['device_ms']:.2f} ms")
    for name, a in sorted(p["activities"].items(), key=lambda kv: -kv[1]["ms"]):
        print(f"  {a['ms']:8.3f} ms  x{a['calls']:5.1f}  {name}")
    if "stages_ms" in p:
        print("  stages, synchronised after each: " + ", ".join(f"{k} {v:.3f} ms" for k, v in p["stages_ms"].items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--views", type=int, default=512)
    ap.add_argument("--compositors", nargs="+", default=["pixels", "shared"])
    ap.add_argument("--tile-sizes", type=int, nargs="+", default=[8, 16])
    ap.add_argument("--prediction-voxels", type=float, nargs="*", default=[0.0, 0.12], help="0 = full splats")
    ap.add_argument("--prediction-lods", type=float, nargs="*", default=[1.0, 2.0], help="screen-space LOD (pixels)")
    ap.add_argument("--scene", choices=["field", "room1m"], default="field", help="the render case's scene (room1m: the demo room at ~1M splats)")
    ap.add_argument("--render-lods", type=float, nargs="*", default=[], help="the render case also with the screen-space LOD (pixels)")
    ap.add_argument("--chunk-sizes", type=int, nargs="*", default=[], help="Gaussians per chunk (RenderConfig.chunk_size) for every case; none: the renderer's choice")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--skip-render", action="store_true")
    ap.add_argument("--skip-mpc", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    device = resolve_device(args.device)
    print(f"# {machine_name(device)}, warp {wp.__version__}, median of {args.repeats}", flush=True)
    field = scenes.load("test-field")
    scene = field.splats("hard").scene
    out: dict = {"device": machine_name(device), "render": [], "mpc": []}
    summary = []

    def save() -> None:  # after every case: a stage cut short keeps what it measured
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(out, indent=1))

    if not args.skip_render:
        if args.scene == "room1m":
            render_scene, poses = room_with(1_000_000), random_poses(args.views)
        else:
            render_scene, poses = scene, field_views(args.views)[1]
        for tile in args.tile_sizes:
            for comp in args.compositors:
                for lod, chunk in itertools.product([None, *args.render_lods], args.chunk_sizes or [None]):
                    cfg = RenderConfig(tile_size=tile, compositor=comp, lod_pixels=lod, chunk_size=chunk)
                    r = Renderer(render_scene, Camera.from_fov(64, 48, 90.0), device=device, config=cfg)
                    vm = r.view_matrices(poses)
                    p = profile(lambda: r.render(vm), device, args.repeats)
                    p["stages_ms"] = stage_ms(r, vm, args.repeats)
                    label = (f"render {args.views} views 64x48, {args.scene} {r.num_splats} splats, tiles {tile}, {comp}, chunk {r.chunk_size}"
                             + (f", LOD {lod} px" if lod else ""))
                    show(label, p)
                    out["render"].append({"scene": args.scene, "tile": tile, "compositor": comp, "lod_pixels": lod, "chunk_size": r.chunk_size, **p})
                    summary.append((label, p))
                    save()
                    del r
    if not args.skip_mpc:
        goal = field.goal_image("hard", device=str(device))
        task = field.task("hard")
        best = min((r for r in out["render"] if r["tile"] == 8 and not r["lod_pixels"]), key=lambda r: r["wall_ms"], default={"compositor": "auto"})["compositor"]
        variants = [(v, None) for v in args.prediction_voxels] + [(None, p) for p in args.prediction_lods]
        for (voxel, lod), chunk in itertools.product(variants, args.chunk_sizes or [None]):
            cfg = NavigatorConfig(
                mpc=MPCConfig(num_samples=64, horizon=8), view_width=64, view_height=48, prediction_voxel=voxel or None,
                prediction_lod=lod, compositor=best,
            )
            nav = Navigator(scene, goal, field.camera, field.manifest.search_min, field.manifest.search_max, cfg, device=str(device))
            if chunk is not None:  # the rollout views' renderer with that chunk size
                r = nav.mpc.renderer
                nav.mpc.renderer = Renderer(r.scene, r.camera, str(device), replace(r.config, chunk_size=chunk))
            state = np.array(task.start)
            for graph in (False, True):
                nav.mpc.cuda_graph = graph
                try:
                    p = profile(lambda: nav.mpc.plan(state, nav.belief, nav.goal_descriptor), device, args.repeats)
                except Exception as exc:  # report (e.g. a capture the device refuses) and go on
                    print(f"\n## MPC step, voxel {voxel}, LOD {lod}, cuda_graph={graph}: failed: {type(exc).__name__}: {exc}", flush=True)
                    out["mpc"].append({"prediction_voxel": voxel, "prediction_lod": lod, "cuda_graph": graph, "error": f"{type(exc).__name__}: {exc}"})
                    save()
                    continue
                views = f"LOD {lod} px" if lod else f"merged per {voxel} m" if voxel else "splats as given"
                label = (f"MPC step N=64 K=8 64x48, {views} ({nav.mpc.renderer.num_splats} splats, chunk {nav.mpc.renderer.chunk_size}), "
                         f"{'CUDA graph' if graph else 'eager'}, {nav.mpc.renderer.compositor}")
                show(label, p)
                out["mpc"].append({"prediction_voxel": voxel, "prediction_lod": lod, "cuda_graph": graph, "chunk_size": nav.mpc.renderer.chunk_size, **p})
                summary.append((label, p))
                save()
            nav.mpc.cuda_graph = False
            graph = graph_experiment(nav, state, device, args.repeats)
            print(f"  render + describe + D of the step's {64 * 8} views: " + ", ".join(f"{k} {v:.4g}" for k, v in graph.items() if k != "error"))
            if "error" in graph:
                print(f"  graph capture failed: {graph['error']}")
            out["mpc"][-1]["graph"] = graph
            save()
    save()
    print("\n| case | wall ms | device ms |\n|---|---|---|")
    for label, p in summary:
        print(f"| {label} | {p['wall_ms']:.2f} | {p['device_ms']:.2f} |")
    print(f"\n{machine_name(device)}")


if __name__ == "__main__":
    main()
