"""Draw the README's test-field figures: a top-down map (walls, pictures, furniture, every task's
obstacles, start and goal poses, shortest paths) and the three tasks' goal images.

    python tools/make_field_figure.py --out docs
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from beings_warp.evaluation import catalog as scenes  # noqa: E402
from beings_warp.evaluation.figures import draw_map  # noqa: E402
from beings_warp.render.images import save_image  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="test-field")
    ap.add_argument("--out", type=Path, default=Path("docs"))
    ap.add_argument("--device", default=None)
    args = ap.parse_args()
    field = scenes.load(args.scene)
    save_image(args.out / f"{field.name}-map.png", draw_map(field))
    goals = []
    for name in field.tasks:
        img = (field.goal_image(name, device=args.device) * 255).astype(np.uint8)
        img = np.ascontiguousarray(img[..., ::-1])
        cv2.putText(img, f"{name} goal", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
        goals.append(img[..., ::-1])
    save_image(args.out / f"{field.name}-goals.png", np.concatenate(goals, axis=1))
    print(f"wrote {args.out / (field.name + '-map.png')} and {args.out / (field.name + '-goals.png')}")


if __name__ == "__main__":
    main()
