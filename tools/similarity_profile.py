"""D(I_g, I) on the test field as a pose moves away from each task's goal: back along the view axis,
sideways, and turned; observations through the camera-gap model, as the robot sees them.

    python tools/similarity_profile.py --device cpu
"""

from __future__ import annotations

import argparse

import numpy as np

from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.evaluation.sim import CameraGap  # noqa: E402
from beings_warp.navigation.navigator import Navigator, NavigatorConfig  # noqa: E402

OFFSETS_M = [0.0, 0.25, 0.5, 1.0, 1.5, 2.0]
TURNS_RAD = [0.0, 0.2, 0.4, 0.8, 1.6, 3.1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="auto")
    ap.add_argument("--spacing", type=float, default=None, help="splat spacing override (coarser = faster)")
    args = ap.parse_args()
    field = scenes.load("test-field", spacing=args.spacing)
    m = field.manifest
    gap = CameraGap.realistic()
    rng = np.random.default_rng(0)
    print(f"| task | motion | {' | '.join(f'{o:g}' for o in OFFSETS_M)} |")
    print("|---|---|" + "---|" * len(OFFSETS_M))
    for task in field.tasks:
        goal = np.array(field.task(task).goal)
        nav = Navigator(field.splats(task).scene, field.goal_image(task, device=args.device), field.camera, m.search_min, m.search_max, NavigatorConfig(), device=args.device)
        gt = field.ground_truth(task)
        yaw = goal[3]
        back = np.array([-np.cos(yaw), -np.sin(yaw), 0.0, 0.0])
        side = np.array([-np.sin(yaw), np.cos(yaw), 0.0, 0.0])
        rows = {"back (m)": [goal + o * back for o in OFFSETS_M], "sideways (m)": [goal + o * side for o in OFFSETS_M]}
        rows["turned (rad)"] = [goal + np.array([0, 0, 0, t]) for t in TURNS_RAD]
        for name, poses in rows.items():
            ds = []
            for p in poses:
                if gt.collides(p[None, :3])[0]:
                    ds.append("wall")
                    continue
                img = field.render(task, p, device=args.device)
                ds.append(f"{nav.dissimilarity(gap.apply(img, rng)):.2f}")
            label = name if name != "turned (rad)" else f"turned (rad: {', '.join(f'{t:g}' for t in TURNS_RAD)})"
            print(f"| {task} | {label} | {' | '.join(ds)} |", flush=True)


if __name__ == "__main__":
    main()
