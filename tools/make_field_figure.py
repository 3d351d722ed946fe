"""Draw the README's test-field figures: a top-down map (walls, pictures, furniture, every task's
obstacles, start and goal poses, shortest paths) and the three tasks' goal images.

    python tools/make_field_figure.py --out docs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beings_warp import scenes  # noqa: E402
from beings_warp.images import save_image  # noqa: E402

TASK_COLOURS = {"easy": (40, 160, 40), "medium": (220, 110, 20), "hard": (200, 40, 160)}  # BGR


def draw_map(field, px_per_m: int = 60, margin: int = 40) -> np.ndarray:
    m = field.manifest
    lo, hi = np.array(m.room_min[:2]), np.array(m.room_max[:2])
    size = ((hi - lo) * px_per_m).astype(int) + 2 * margin
    img = np.full((size[1], size[0], 3), 255, np.uint8)

    def to_px(x, y):
        return int(margin + (x - lo[0]) * px_per_m), int(margin + (hi[1] - y) * px_per_m)  # north up

    cv2.rectangle(img, to_px(lo[0], hi[1]), to_px(hi[0], lo[1]), (60, 60, 60), 3)
    for p in m.pictures:  # pictures as thick segments on their walls
        a, b = p.centre[0] - p.size[0] / 2, p.centre[0] + p.size[0] / 2
        if p.wall in ("px", "nx"):
            x = hi[0] if p.wall == "px" else lo[0]
            p0, p1 = to_px(x, a), to_px(x, b)
        else:
            y = hi[1] if p.wall == "py" else lo[1]
            p0, p1 = to_px(a, y), to_px(b, y)
        cv2.line(img, p0, p1, (0, 140, 255), 7)
        mid = ((p0[0] + p1[0]) // 2, (p0[1] + p1[1]) // 2)
        off = {"px": (-95, 5), "nx": (10, 5), "py": (-30, 22), "ny": (-30, -10)}[p.wall]
        cv2.putText(img, p.image, (mid[0] + off[0], mid[1] + off[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 100, 200), 1, cv2.LINE_AA)
    for b in m.boxes:
        blo, bhi = b.bounds(m.room_min[2])
        colour = tuple(int(255 * c) for c in b.material.colour[::-1])
        cv2.rectangle(img, to_px(blo[0], bhi[1]), to_px(bhi[0], blo[1]), colour, -1)
        cv2.putText(img, b.id, to_px(blo[0], blo[1] - 0.2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (40, 40, 40), 1, cv2.LINE_AA)
    for name, task in field.tasks.items():
        colour = TASK_COLOURS.get(name, (0, 0, 0))
        for oid in task.obstacles:
            ob = m.obstacle(oid)
            blo, bhi = ob.bounds(m.room_min[2])
            cv2.rectangle(img, to_px(blo[0], bhi[1]), to_px(bhi[0], blo[1]), colour, -1)
            cv2.putText(img, oid, to_px(bhi[0] + 0.05, bhi[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
        path = field.ground_truth(name).shortest_path()
        pts = np.array([to_px(x, y) for x, y, _ in path.waypoints], np.int32)
        cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA)
        for kind, pose in (("start", task.start), ("goal", task.goal)):
            c = to_px(pose[0], pose[1])
            tip = to_px(pose[0] + 0.45 * np.cos(pose[3]), pose[1] + 0.45 * np.sin(pose[3]))
            if kind == "start":
                cv2.circle(img, c, 7, colour, 2, cv2.LINE_AA)
            else:
                cv2.drawMarker(img, c, colour, cv2.MARKER_STAR, 16, 2, cv2.LINE_AA)
            cv2.arrowedLine(img, c, tip, colour, 2, cv2.LINE_AA, tipLength=0.35)
        legend_x = size[0] - margin - 330 + 110 * list(field.tasks).index(name)
        cv2.putText(img, f"{name} {path.length:.1f} m", (legend_x, size[1] - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    cv2.putText(img, "o start   * goal   arrows: heading   lines: shortest paths   orange: pictures", (margin, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 60), 1, cv2.LINE_AA)
    return img[..., ::-1]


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
