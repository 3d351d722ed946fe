"""Seconds of one goal-pose estimate of the last mile (`LastMile.estimate`, the CEM's 10 rounds of 128 rendered views)
on a room of the dev split, as `beings eval --split dev` builds its navigator on the CPU (N = 32, K = 5, the 2 px
level of detail, the camera gap).

    python tools/goal_pose_time.py [--scene dev-000] [--task easy] [--repeats 3]

The estimate starts 0.36 m and 0.2 rad from the task's goal pose; prints each call's seconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="dev-000")
    ap.add_argument("--task", default="easy")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from beings_warp.evaluation.catalog import load
    from beings_warp.evaluation.sim import CameraGap, run_episode
    from beings_warp.navigation.goal_pose import GoalPoseConfig
    from beings_warp.navigation.mpc import MPCConfig
    from beings_warp.navigation.navigator import NavigatorConfig

    field = load(args.scene)
    seen = {}
    config = NavigatorConfig(mpc=MPCConfig(num_samples=32, horizon=5), prediction_lod=2.0)
    run_episode(field, args.task, config, device="cpu", seed=0, max_steps=0, camera_gap=CameraGap.realistic(),
                on_step=lambda step, robot, nav, info: seen.setdefault("nav", nav))
    nav = seen["nav"]
    start = np.asarray(field.task(args.task).goal, dtype=np.float64) + np.array([0.3, 0.2, 0.0, 0.2])
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        nav.last_mile.estimate(start, GoalPoseConfig())
        print(f"{time.perf_counter() - t0:.2f} s", flush=True)


if __name__ == "__main__":
    main()
