"""Why an episode declared arrival away from the goal: it is run again and, where it ended, the map's views are compared.

    python tools/arrival_failures.py [--candidates K] dev-001:hard:1 dev-004:medium:4 ...   # scene:task:seed

Each episode runs as `beings eval --split dev` runs it on the CPU (N = 32, K = 5, the step budget of 2, the camera
gap and actuation noise); printed, as JSON lines: the outcome, the prior's best sample D* and how far it lies from the
goal and from the end, rendered D at the goal pose and at the end, the last mile's D, and whether an arrival was
rejected and where that sent the robot.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from beings_warp.evaluation.catalog import load
from beings_warp.evaluation.sim import ActuationNoise, CameraGap, run_episode
from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import NavigatorConfig
from beings_warp.navigation.similarity import describe_poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("episodes", nargs="+", help="scene:task:seed")
    ap.add_argument("--candidates", type=int, default=None, help="best_view.candidates (default: the navigator's)")
    args = ap.parse_args()
    config = NavigatorConfig(mpc=MPCConfig(num_samples=32, horizon=5), prediction_lod=2.0)
    if args.candidates is not None:
        config = replace(config, best_view=replace(config.best_view, candidates=args.candidates))
    for spec in args.episodes:
        scene, task, seed = spec.split(":")
        field = load(scene)
        seen = {}
        rec = run_episode(field, task, config, device="cpu",
                          seed=int(seed), max_steps=50, step_budget=2.0, camera_gap=CameraGap.realistic(), actuation=ActuationNoise.realistic(),
                          on_step=lambda step, robot, nav, info: seen.update(nav=nav))
        nav = seen["nav"]
        goal, end = np.asarray(field.task(task).goal, dtype=np.float64), np.asarray(rec.poses[-1])

        def rendered_d(pose) -> float:
            return float(nav._goal_dissimilarities(describe_poses(nav.renderer, nav.extractor, np.asarray(pose, dtype=np.float64).reshape(1, 4)))[0])

        best, d_star = nav.best_view
        last = nav.last_mile.last_dissimilarity
        target = nav.approach_target
        print(json.dumps({
            "episode": spec, "success": rec.success, "navigation_error": round(rec.navigation_error, 2), "steps": rec.steps,
            "d_star": round(d_star, 3), "best_sample_to_goal": round(float(np.hypot(*(best[:2] - goal[:2]))), 2),
            "best_sample_to_end": round(float(np.hypot(*(best[:2] - end[:2]))), 2), "rendered_d_goal": round(rendered_d(goal), 3),
            "rendered_d_end": round(rendered_d(end), 3), "last_mile_d": None if last is None else round(float(last[0]), 3),
            "rejected": nav.rejected_arrivals, "target_to_goal": None if target is None else round(float(np.hypot(*(target[:2] - goal[:2]))), 2),
        }), flush=True)


if __name__ == "__main__":
    main()
