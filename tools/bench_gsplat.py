"""Our batched Warp renderer against gsplat's `rasterization()` on the same views.

    python tools/bench_gsplat.py --device cuda --out gsplat.json

For each scene (the test field, Easy task, about 208k splats; the demo room at
about 1M splats) and each resolution, V random poses inside the scene are
rendered (a) by our Renderer in one call, (b) by gsplat with all V cameras in
one call (packed and unpacked layouts, tile sides 16 and 8: the fastest reported), and (c) by one
call per view for both (timed over --loop-views views and scaled to V, the
reference code's approach). Each time is the median of --repeats calls after a
warm-up, the device synchronised around every call. The images of (a) and (b)
are compared (mean and max absolute RGB difference) so the two renderers are
seen to draw the same thing. gsplat compiles its CUDA code on first use.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
import warp as wp  # noqa: E402
from bench_render import RESOLUTIONS, random_poses, room_with  # noqa: E402

from beings_warp import Camera, RenderConfig, Renderer  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation.bench import (  # noqa: E402
    field_views,
    gsplat_caller,
    gsplat_fastest,
    gsplat_tensors,
    median_time,
)
from beings_warp.render.camera import as_view_matrices  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--views", type=int, nargs="+", default=[64, 512, 2048])
    ap.add_argument("--resolutions", nargs="+", default=["64x48", "96x72", "160x120"])
    ap.add_argument("--scenes", nargs="+", default=["field", "room1m"])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--loop-views", type=int, default=64)
    ap.add_argument("--tile-size", type=int, default=16, help="our rasteriser's tile side (8 is faster at 64x48 on an H100)")
    ap.add_argument("--compositor", default="auto", help="our rasteriser's compositor (RenderConfig.compositor)")
    ap.add_argument("--gsplat-tile-sizes", type=int, nargs="+", default=[16, 8], help="gsplat tile sides tried (the fastest is reported)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    import gsplat

    device = resolve_device(args.device)
    if not device.is_cuda:
        raise SystemExit("gsplat runs on CUDA only: pass --device cuda")
    tdev = torch.device("cuda", device.ordinal)
    card = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True).stdout.strip()
    info = {"card": card, "warp": wp.__version__, "gsplat": gsplat.__version__, "torch": torch.__version__, "command": " ".join(sys.argv)}
    print(f"# {card}; warp {wp.__version__}, gsplat {gsplat.__version__}, torch {torch.__version__}; median of {args.repeats}", flush=True)

    def wsync():
        wp.synchronize_device(device)

    def tsync():
        torch.cuda.synchronize(tdev)

    rows = []
    max_views = max(args.views)
    for scene_name in args.scenes:
        if scene_name == "field":
            scene, all_poses = field_views(max_views, task="easy")
        elif scene_name == "room1m":
            scene, all_poses = room_with(1_000_000), random_poses(max_views)
        else:
            raise SystemExit(f"--scenes: unknown scene {scene_name!r} (field, room1m)")
        g = gsplat_tensors(torch, scene, tdev)
        for res in args.resolutions:
            w, h = RESOLUTIONS[res]
            cam = Camera.from_fov(w, h, 90.0)
            renderer = Renderer(scene, cam, device=device, config=RenderConfig(tile_size=args.tile_size, compositor=args.compositor))
            gs = gsplat_caller(gsplat, torch, g, scene, renderer)

            for v in args.views:
                poses = all_poses[:v]
                mats = as_view_matrices(poses).astype(np.float32)
                vm_wp = renderer.view_matrices(mats)
                vm_t = torch.as_tensor(mats, device=tdev)
                row = {"scene": scene_name, "splats": scene.num_gaussians, "resolution": res, "views": v}
                row["ours_ms"] = 1e3 * median_time(lambda: renderer.render(vm_wp), wsync, args.repeats)
                ours = renderer.render(vm_wp).numpy()[0]
                timings, fastest = gsplat_fastest(torch, gs, vm_t, scene.num_gaussians, args.gsplat_tile_sizes, args.repeats, tsync)
                row |= timings
                best, best_tile = (fastest[0], fastest[2]) if fastest else (None, 16)
                row["gsplat_ms"], row["gsplat_tile"] = best, best_tile
                if best is not None:
                    theirs = gs(vm_t, fastest[1], best_tile)[0].clamp(0, 1).cpu().numpy()
                    diff = np.abs(ours - theirs)
                    row["rgb_mean_abs_diff"] = float(diff.mean())
                    row["rgb_p99_abs_diff"] = float(np.quantile(diff, 0.99))
                    row["rgb_max_abs_diff"] = float(diff.max())
                lv = min(v, args.loop_views)
                singles_wp = [renderer.view_matrices(mats[i : i + 1]) for i in range(lv)]
                singles_t = [vm_t[i : i + 1] for i in range(lv)]
                row["ours_loop_ms"] = 1e3 * median_time(lambda: [renderer.render(s) for s in singles_wp], wsync, max(1, args.repeats // 3)) * v / lv
                row["gsplat_loop_ms"] = 1e3 * median_time(lambda: [gs(s, True, best_tile) for s in singles_t], tsync, max(1, args.repeats // 3)) * v / lv
                rows.append(row)
                gs_txt = f"{best:8.2f}" if best is not None else "     n/a"
                print(
                    f"{scene_name:7s} {scene.num_gaussians:8d} {res:8s} {v:5d} views: ours {row['ours_ms']:8.2f} ms  gsplat {gs_txt} ms  "
                    f"ratio {best / row['ours_ms'] if best else float('nan'):5.2f}x  loops ours {row['ours_loop_ms']:9.1f} gsplat {row['gsplat_loop_ms']:9.1f} ms  "
                    f"|rgb diff| mean {row.get('rgb_mean_abs_diff', float('nan')):.4f}",
                    flush=True,
                )
            renderer = None  # free its buffers before the next resolution
            torch.cuda.empty_cache()

    if args.out:
        args.out.write_text(json.dumps({"info": info, "rows": rows}, indent=1))
    print("\n| scene | splats | res | views | ours ms | gsplat batched ms | gsplat / ours | ours loop ms | gsplat loop ms | mean abs RGB diff |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        gsm = r["gsplat_ms"]
        print(
            f"| {r['scene']} | {r['splats']} | {r['resolution']} | {r['views']} | {r['ours_ms']:.2f} | {'n/a' if gsm is None else format(gsm, '.2f')} | "
            f"{'n/a' if gsm is None else format(gsm / r['ours_ms'], '.2f')} | {r['ours_loop_ms']:.1f} | {r['gsplat_loop_ms']:.1f} | {r.get('rgb_mean_abs_diff', float('nan')):.4f} |"
        )
    print(f"\n{card}")


if __name__ == "__main__":
    main()
