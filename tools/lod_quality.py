"""How far merged splats move the rendered image, against how much work they save.

    python tools/lod_quality.py [--views 128] [--voxels 0.06 0.12] [--lod-pixels 0.5 1 2] [--out lod.json]

Renders the same random views of the test field (Hard, 215,670 splats) at
64x48 from the splats as given, from uniform merges per voxel (lod.merge_voxels,
the navigator's `prediction_voxel`) and with the screen-space level of detail
(RenderConfig.lod_pixels: each cell from the coarsest merge whose voxel
projects to at most that many pixels). Per variant: splats held, (view, splat)
records and (record, tile) pairs per view (the renderer's work, the same on
every device), mean and 99th-percentile per-pixel |RGB| difference to the
full render, and the CPU render time of the batch.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from beings_warp import Camera, RenderConfig, Renderer  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation.bench import field_views, machine_name  # noqa: E402
from beings_warp.scene.lod import merge_voxels  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--views", type=int, default=128)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--voxels", type=float, nargs="*", default=[0.06, 0.08, 0.12])
    ap.add_argument("--lod-pixels", type=float, nargs="*", default=[0.5, 1.0, 2.0])
    ap.add_argument("--lod-voxel", type=float, default=0.06)
    ap.add_argument("--lod-levels", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    device = resolve_device(args.device)
    scene, poses = field_views(args.views, seed=args.seed)
    cam = Camera.from_fov(64, 48, 90.0)

    def run(s, config: RenderConfig) -> tuple[dict, np.ndarray]:
        r = Renderer(s, cam, str(device), config)
        r.render(poses[:4])  # loads the kernels
        t0 = time.perf_counter()
        out = r.render(poses)
        rgb = out.rgb.numpy()
        return {"splats": r.num_splats, "records_per_view": out.num_records / args.views,
                "pairs_per_view": out.num_intersections / args.views, "render_ms": (time.perf_counter() - t0) * 1e3}, rgb

    rows = []
    base, ref = run(scene, RenderConfig(tile_size=8))
    rows.append({"variant": "as given", **base, "mean_abs_rgb": 0.0, "p99_abs_rgb": 0.0})
    variants = [(f"merged per {v} m", merge_voxels(scene, v), RenderConfig(tile_size=8)) for v in args.voxels]
    variants += [(f"LOD {p} px ({args.lod_levels} merges from {args.lod_voxel} m)", scene,
                  RenderConfig(tile_size=8, lod_pixels=p, lod_voxel=args.lod_voxel, lod_levels=args.lod_levels)) for p in args.lod_pixels]
    for name, s, config in variants:
        row, rgb = run(s, config)
        err = np.abs(rgb - ref).mean(axis=-1)
        rows.append({"variant": name, **row, "mean_abs_rgb": float(err.mean()), "p99_abs_rgb": float(np.percentile(err, 99))})
        print(f"{name}: {rows[-1]}", flush=True)
    print(f"\n{machine_name(device)}, {args.views} views 64x48 of the test field (Hard), seed {args.seed}\n")
    print("| variant | splats | records / view | pairs / view | mean abs RGB | p99 abs RGB | render ms |\n|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['splats']:,} | {r['records_per_view']:,.0f} | {r['pairs_per_view']:,.0f} | "
              f"{r['mean_abs_rgb']:.4f} | {r['p99_abs_rgb']:.3f} | {r['render_ms']:.0f} |")
    if args.out:
        args.out.write_text(json.dumps({"device": machine_name(device), "views": args.views, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
