"""Where the CPU renderer's time goes on the MPC's own views: stage CPU times and per-pixel work.

    python tools/composite_profile.py --prediction-voxel 0.12 --tile-size 8

Renders the N x K rollout views of one MPC step (test field, Hard start, N = 32, K = 5) on one CPU
thread, and prints (a) the CPU time of each stage (min of --repeats, process time, so a busy shared
machine skews it less than wall time), the record and key counts, and VLAD description time; and
(b) per pixel: how many entries of its tile's depth-sorted list a per-pixel compositor walks before
it stops, how many of them contribute, the list length and how many of the walked
entries hold the pixel in their support box (all that a compositor skipping the others would blend); (c) what the GPU's binning passes see: how many
(view, chunk) pairs are drawn and how many members a drawn chunk shows.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from beings_warp import RenderConfig, Renderer, scenes  # noqa: E402
from beings_warp.kernels import composite, splat  # noqa: E402
from beings_warp.mpc import MPCConfig  # noqa: E402
from beings_warp.render import _records_view, _StageClock, _Workspace  # noqa: E402
from beings_warp.navigator import Navigator, NavigatorConfig  # noqa: E402


@wp.kernel
def walk_counts(
    values: wp.array(dtype=int),
    tile_start: wp.array(dtype=int),
    tile_end: wp.array(dtype=int),
    records: wp.array2d(dtype=float),
    tiles_x: int,
    tiles_per_view: int,
    tile_size: int,
    stats: wp.array(dtype=wp.int64),
):
    """stats += (entries walked, entries contributing, list length, entries walked whose support box holds the
    pixel) of pixel (v, i, j), as composite_pixels walks."""
    v, i, j = wp.tid()
    tile = v * tiles_per_view + (i // tile_size) * tiles_x + j // tile_size
    i0 = (i // tile_size) * tile_size
    j0 = (j // tile_size) * tile_size
    trans = float(1.0)
    walked = int(0)
    used = int(0)
    boxed = int(0)
    for k in range(tile_start[tile], tile_end[tile]):
        walked += 1
        p = values[k]
        box = composite.support_box(records[0, p], records[1, p], records[10, p], records[11, p], i0, i0 + tile_size - 1, j0, j0 + tile_size - 1)
        if box[0] <= i and i <= box[1] and box[2] <= j and j <= box[3]:
            boxed += 1
        alpha = composite.splat_alpha(records[0, p], records[1, p], records[2, p], records[3, p], records[4, p], records[5, p], float(j) + 0.5, float(i) + 0.5)
        if alpha == 0.0:
            continue
        next_trans = trans * (1.0 - alpha)
        if next_trans < 0.0001:
            break
        used += 1
        trans = next_trans
    wp.atomic_add(stats, 0, wp.int64(walked))
    wp.atomic_add(stats, 1, wp.int64(used))
    wp.atomic_add(stats, 2, wp.int64(tile_end[tile] - tile_start[tile]))
    wp.atomic_add(stats, 3, wp.int64(boxed))


class _CpuClock:
    """Stage clock on process time (the renderer's _StageClock interface)."""

    def __init__(self, timings: dict) -> None:
        self.timings, self.t = timings, time.process_time()

    def lap(self, stage: str) -> None:
        now = time.process_time()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - self.t
        self.t = now


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prediction-voxel", type=float, default=None)
    ap.add_argument("--prediction-lod", type=float, default=None, help="screen-space LOD (pixels) for the rollout views")
    ap.add_argument("--tile-size", type=int, default=16)
    ap.add_argument("--compositor", default="tiles", choices=["pixels", "tiles"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--chunk-size", type=int, default=None, help="Gaussians per chunk (default: the CPU's; GPUs use 16 with an LOD of 2 px or coarser)")
    args = ap.parse_args()
    field = scenes.load("test-field")
    task, m = field.task("hard"), field.manifest
    cfg = NavigatorConfig(mpc=MPCConfig(num_samples=32, horizon=5), prediction_voxel=args.prediction_voxel, prediction_lod=args.prediction_lod,
                          cpu_threads=1)
    nav = Navigator(field.splats("hard").scene, field.goal_image("hard", "cpu"), field.camera, m.search_min, m.search_max, cfg, device="cpu")
    states = nav.mpc.motion.rollout(np.array(task.start), nav.mpc._candidates()).reshape(-1, 4)
    cam = nav.view_camera
    r = Renderer(nav.rollout_renderer.scene, cam, "cpu", RenderConfig(tile_size=args.tile_size, compositor=args.compositor, lod_pixels=args.prediction_lod,
                                                                 chunk_size=args.chunk_size),
                 cpu_threads=1)
    r.record_fields = splat.REC_FIELDS  # the walk statistics below read the extent rows, which only "tiles" keeps otherwise
    vm = r.view_matrices(states)
    r.render(vm)
    best, stages = np.inf, {}
    for _ in range(args.repeats):
        rgb = wp.empty((len(states), cam.height, cam.width, 3), dtype=float, device="cpu")
        alpha, depth = (wp.empty((len(states), cam.height, cam.width), dtype=float, device="cpu") for _ in range(2))
        t, run = time.process_time(), {}
        records, keys, _ = r._render_views(vm, r._workspaces[0], rgb, alpha, depth, _CpuClock(run))
        if time.process_time() - t < best:
            best, stages = time.process_time() - t, run
    rgb = r.render(vm).rgb
    desc = []
    for _ in range(args.repeats):
        t = time.process_time()
        nav.extractor.describe(rgb)
        desc.append(time.process_time() - t)
    print(
        f"{len(states)} rollout views {cam.width}x{cam.height}, {r.num_splats} splats, tiles {args.tile_size}, {args.compositor}: "
        f"render {best * 1e3:.0f} ms CPU time (" + ", ".join(f"{k} {v * 1e3:.0f}" for k, v in stages.items())
        + f"), {records} records, {keys} keys; VLAD {min(desc) * 1e3:.0f} ms (one thread)"
    )
    b = r._workspaces[0].bufs
    stats = wp.zeros(4, dtype=wp.int64, device="cpu")
    wp.launch(
        walk_counts,
        dim=(len(states), cam.height, cam.width),
        inputs=[b["values"], b["tile_start"], b["tile_end"], _records_view(b["records"], r.record_fields), r.tiles_x, r.tiles_per_view, args.tile_size],
        outputs=[stats],
        device="cpu",
    )
    walked, used, length, boxed = stats.numpy() / (len(states) * cam.height * cam.width)
    print(f"per pixel: walks {walked:.0f} list entries, {used:.1f} contribute, list length {length:.0f}"
          + f"; {boxed:.1f} of those walked hold it in their support box ({boxed / max(walked, 1e-9):.1%})")
    # what the GPU's binning passes see: (view, chunk) pairs drawn and members shown per drawn pair
    ws = _Workspace(r.device)
    r._bin_counted(vm, ws, _StageClock(r.device, None), True, r._key_format(vm.shape[0]))
    pairs = len(states) * r._chunk_centre.shape[0]
    drawn = int(ws.bufs["drawn_ends"].numpy()[pairs - 1])
    shown = int(ws.bufs["counts"].numpy()[:drawn, 0].sum())
    print(f"binning: {r._chunk_centre.shape[0]} chunks of up to {r.chunk_size}; {drawn / len(states):.0f} drawn per view, "
          f"{shown / max(drawn, 1):.1f} members shown per drawn chunk")


if __name__ == "__main__":
    main()
