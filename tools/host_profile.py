"""The host's share of one MPC step: the Python and numpy work around the device work, timed part by part.

    python tools/host_profile.py --device cpu --samples 64 --horizon 8 [--repeats 200]

On the test field's Hard start with the command line's rollout settings: sampling the N x K controls,
uploading the step's inputs (MonteCarloMPC._upload: the robot's state, controls, masses, V and the step
vector, synchronised; the device rolls them out), drawing the random numbers ahead (done while the device
works) and resampling; median microseconds of --repeats calls each.
Then whole steps (MonteCarloMPC.plan with the device's defaults): the wall time and the step's own stage
clock (PlanResult.timings), medians of max(5, repeats / 10) steps.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.evaluation.bench import machine_name, time_call  # noqa: E402
from beings_warp.navigation.mpc import MPCConfig  # noqa: E402
from beings_warp.navigation.navigator import Navigator, NavigatorConfig, prediction_for  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--horizon", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    device = resolve_device(args.device)
    field = scenes.load("test-field")
    task, m = field.task("hard"), field.manifest
    cfg = NavigatorConfig(mpc=MPCConfig(num_samples=args.samples, horizon=args.horizon), **prediction_for())
    nav = Navigator(field.splats("hard").scene, field.goal_image("hard", str(device)), field.camera, m.search_min, m.search_max, cfg,
                    device=str(device))
    mpc, state = nav.mpc, np.array(task.start)
    controls = mpc._candidates()
    states = mpc.motion.rollout(state, controls)
    mpc.sequences = controls.copy()
    costs = np.random.default_rng(0).random(args.samples)

    mpc._draws = mpc._draw_ahead()  # as a step leaves them for the next

    host_states = None if mpc.device_rollout else states  # the device rolls the blimp's F out itself
    parts = {
        "sample": mpc._candidates,
        "upload": lambda: mpc._upload(state, host_states, controls, nav.belief),
        "draw ahead": mpc._draw_ahead,  # while the device works, off the step's critical path
        "resample": lambda: mpc._resample(controls, costs),
    }
    print(f"# {machine_name(device)} ({device}), N = {args.samples}, K = {args.horizon}, median of {args.repeats}")
    for name, fn in parts.items():
        print(f"{name:18s} {time_call(fn, device, args.repeats) * 1e6:8.1f} us")
    # the whole step as an episode runs it (defaults: sync-free, a CUDA graph on GPUs), and its own stage clock
    mpc.reset()
    steps = [mpc.plan(state, nav.belief, nav.goal_descriptor) for _ in range(3)]
    walls, stages = [], {}
    for _ in range(max(5, args.repeats // 10)):
        t = time.perf_counter()
        res = mpc.plan(state, nav.belief, nav.goal_descriptor)
        walls.append(time.perf_counter() - t)
        for k, v in res.timings.items():
            stages.setdefault(k, []).append(v)
    del steps
    print(f"{'plan() wall':18s} {statistics.median(walls) * 1e6:8.1f} us (cuda_graph={mpc.cuda_graph}, sync_free={mpc.sync_free})")
    for k, v in stages.items():
        print(f"  {k:16s} {statistics.median(v) * 1e6:8.1f} us")


if __name__ == "__main__":
    main()
