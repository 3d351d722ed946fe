"""The host's share of one MPC step: the Python and numpy work around the device work, timed part by part.

    python tools/host_profile.py --device cpu --samples 64 --horizon 8 [--repeats 200]

On the test field's Hard start with the command line's rollout settings: sampling the N x K controls and
rolling them out, uploading the step's inputs (MonteCarloMPC._upload: view matrices, states, controls,
masses, V and the step vector, synchronised), and resampling; median microseconds of --repeats calls each.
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

from beings_warp import scenes  # noqa: E402
from beings_warp.bench import machine_name  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.mpc import MPCConfig, systematic_resample  # noqa: E402
from beings_warp.navigator import Navigator, NavigatorConfig, prediction_for  # noqa: E402


def median_us(fn, repeats: int, sync) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e6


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
    sync = lambda: wp.synchronize_device(device)  # noqa: E731
    controls = mpc._candidates()
    states = mpc.motion.rollout(state, controls)
    mpc.sequences = controls.copy()
    costs = np.random.default_rng(0).random(args.samples)

    def resample():
        w = np.exp(-(costs - costs.min()) / mpc.config.temperature)
        idx = systematic_resample(w / w.sum(), mpc.rng)
        return np.concatenate([controls[idx][:, 1:], mpc.motion.sample(mpc.rng, (args.samples, 1))], axis=1)

    parts = {
        "sample + rollout": lambda: mpc.motion.rollout(state, mpc._candidates()),
        "upload": lambda: mpc._upload(state, states, controls, nav.belief),
        "resample": resample,
    }
    print(f"# {machine_name(device)} ({device}), N = {args.samples}, K = {args.horizon}, median of {args.repeats}")
    for name, fn in parts.items():
        print(f"{name:18s} {median_us(fn, args.repeats, sync):8.1f} us")


if __name__ == "__main__":
    main()
