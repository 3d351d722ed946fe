"""How far above the map's best view each episode stopped: rendered D at its final pose minus D*.

    python tools/arrival_gap.py results/cpu-coarse-beings-10/episodes.jsonl --spacing 0.08

D* = min over the similarity prior's cell x heading views of D(I_g, render(s)); the final pose of
each episode is rendered with the navigator's renderer and described with its VLAD. This is the
quantity the navigator's arrival check (`verify_arrival`, `arrival_slack`) thresholds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.navigation.navigator import Navigator, NavigatorConfig  # noqa: E402
from beings_warp.navigation.similarity import dissimilarity  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("episodes", type=Path)
    ap.add_argument("--scene", default="test-field")
    ap.add_argument("--spacing", type=float, default=None)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    rows = [json.loads(line) for line in args.episodes.read_text().splitlines() if line.strip()]
    field = scenes.load(args.scene, spacing=args.spacing)
    m = field.manifest
    print("| task | seed | success | NE m | rendered D at the end | D* | gap |")
    print("|---|---|---|---|---|---|---|")
    for task in sorted({r["task"] for r in rows}, key=["easy", "medium", "hard"].index):
        goal = field.goal_image(task, device=args.device)
        nav = Navigator(field.splats(task).scene, goal, field.camera, m.search_min, m.search_max, NavigatorConfig(), device=args.device)
        _, d_star = nav.best_view
        for r in sorted((r for r in rows if r["task"] == task), key=lambda r: r["seed"]):
            final = np.asarray(r["poses"][-1], dtype=np.float64)
            d = float(dissimilarity(nav.goal_descriptor, nav.extractor.describe(nav.renderer.render(final[None]).rgb)).numpy()[0])
            print(f"| {task} | {r['seed']} | {r['success']} | {r['navigation_error']:.2f} | {d:.3f} | {d_star:.3f} | {d - d_star:+.3f} |")


if __name__ == "__main__":
    main()
