"""The Python a render spends before and between its launches: a trivial render (4 Gaussians, one 8x8 view) timed
call by call, through the GPU's counted binning (on a CPU, in place of its serial pass) and the shared compositor.

    python tools/render_host_time.py [--device cpu] [--repeats 300]

With kernels that take no time, a call's wall time is its host path; on a GPU the device idles for the part
before the first launch (the outputs' allocations, the workspace, the binning's buffers), while the later
launches are queued behind running kernels. Prints the median microseconds to the first launch and of the
whole call, and each launch's offset from the first.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from beings_warp import Camera, RenderConfig, Renderer  # noqa: E402
from beings_warp.bench import machine_name  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.synthetic import random_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=300)
    args = ap.parse_args()
    device = resolve_device(args.device)
    if device.is_cpu:  # the GPU's binning: count, scan, write (a CPU bins in one serial pass)
        Renderer._bin_serial = lambda self, vm, ws, clock, keys, gather=False: self._bin_counted(vm, ws, clock, True, keys, gather)[:2]
    renderer = Renderer(random_scene(4, seed=1), Camera(8, 8, 8.0, 8.0, 4.0, 4.0), str(device), RenderConfig(tile_size=8, compositor="shared"), cpu_threads=1)
    vm = renderer.view_matrices(np.zeros((1, 4)))
    launches: list[tuple[float, str]] = []
    launch = wp.launch

    def timed_launch(kernel, *a, **k):
        launches.append((time.perf_counter(), getattr(kernel, "key", str(kernel))))
        return launch(kernel, *a, **k)

    wp.launch = timed_launch
    for _ in range(5):
        renderer.render(vm)
    wp.synchronize_device(device)
    first, whole, offsets = [], [], {}
    for _ in range(args.repeats):
        launches.clear()
        t0 = time.perf_counter()
        renderer.render(vm)
        t1 = time.perf_counter()
        wp.synchronize_device(device)
        first.append(launches[0][0] - t0)
        whole.append(t1 - t0)
        for t, name in launches:
            offsets.setdefault(name, []).append(t - launches[0][0])
    print(f"# {machine_name(device)}, warp {wp.__version__}, median of {args.repeats}")
    print(f"to the first launch {1e6 * statistics.median(first):.0f} us; the call {1e6 * statistics.median(whole):.0f} us")
    print("launch offsets (us):", ", ".join(f"{name} {1e6 * statistics.median(ts):.0f}" for name, ts in offsets.items()))


if __name__ == "__main__":
    main()
