"""Figures drawn with OpenCV: the top-down field map, episode trajectories over it, and metric bars.

All return RGB uint8 images for `images.save_image`.
"""

from __future__ import annotations

import cv2
import numpy as np

TASK_COLOURS = {"easy": (40, 160, 40), "medium": (220, 110, 20), "hard": (200, 40, 160)}  # BGR


def picture_segment(picture, lo, hi) -> tuple[tuple[float, float], tuple[float, float]]:
    """The x-y ends (metres) of a picture on its wall of the room [lo, hi] (x-y corners): seen from above, a segment."""
    a, b = picture.centre[0] - picture.size[0] / 2, picture.centre[0] + picture.size[0] / 2
    if picture.wall in ("px", "nx"):
        x = hi[0] if picture.wall == "px" else lo[0]
        return (x, a), (x, b)
    y = hi[1] if picture.wall == "py" else lo[1]
    return (a, y), (b, y)


def draw_map(field, px_per_m: int = 60, margin: int = 40, tasks=None, legend: bool = True) -> np.ndarray:
    """Top-down map, north up, RGB uint8: walls, pictures, furniture, and for each of `tasks` (default all)
    its obstacles, start, goal and shortest path."""
    m = field.manifest
    lo, hi = np.array(m.room_min[:2]), np.array(m.room_max[:2])
    size = ((hi - lo) * px_per_m).astype(int) + 2 * margin
    img = np.full((size[1], size[0], 3), 255, np.uint8)

    to_px = map_projection(field, px_per_m, margin)

    cv2.rectangle(img, to_px(lo[0], hi[1]), to_px(hi[0], lo[1]), (60, 60, 60), 3)
    for p in m.pictures:  # pictures as thick segments on their walls
        p0, p1 = (to_px(*end) for end in picture_segment(p, lo, hi))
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
        if tasks is not None and name not in tasks:
            continue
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
        if legend:
            legend_x = size[0] - margin - 330 + 110 * list(field.tasks).index(name)
            cv2.putText(img, f"{name} {path.length:.1f} m", (legend_x, size[1] - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    if legend:
        cv2.putText(img, "o start   * goal   arrows: heading   lines: shortest paths   orange: pictures", (margin, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 60), 1, cv2.LINE_AA)
    return np.ascontiguousarray(img[..., ::-1])


def map_projection(field, px_per_m: int = 60, margin: int = 40):
    """(x, y) in metres -> pixel (column, row) of `draw_map`, north up."""
    m = field.manifest
    lo, hi = np.array(m.room_min[:2]), np.array(m.room_max[:2])

    def to_px(x, y):
        return int(margin + (x - lo[0]) * px_per_m), int(margin + (hi[1] - y) * px_per_m)

    return to_px


METHOD_COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (0, 0, 0), (120, 120, 255)]  # RGB


def trajectories_figure(field, task: str, rows: list[dict], px_per_m: int = 60, margin: int = 40) -> np.ndarray:
    """The task's map with every episode's path (one colour per method, crosses at failed ends) and a legend."""
    img = np.ascontiguousarray(draw_map(field, px_per_m, margin, tasks=[task], legend=False)[..., ::-1])  # BGR to draw
    to_px = map_projection(field, px_per_m, margin)
    names = list(dict.fromkeys(r["method"] for r in rows))
    for r in rows:
        colour = METHOD_COLOURS[names.index(r["method"]) % len(METHOD_COLOURS)][::-1]
        pts = np.array([to_px(p[0], p[1]) for p in r["poses"]], np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA)
        end = tuple(int(v) for v in pts[-1])
        if r["success"]:
            cv2.circle(img, end, 4, colour, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(img, end, colour, cv2.MARKER_TILTED_CROSS, 10, 2, cv2.LINE_AA)
    # the legend in a strip right of the map, so it covers no path
    strip = 200
    out = np.full((max(img.shape[0], 40 + 16 * len(names)), img.shape[1] + strip, 3), 255, np.uint8)
    out[: img.shape[0], : img.shape[1]] = img
    x = img.shape[1] + 6
    for i, n in enumerate(names):
        colour = METHOD_COLOURS[i % len(METHOD_COLOURS)][::-1]
        y = margin + 16 * i
        cv2.line(out, (x, y - 4), (x + 20, y - 4), colour, 3)
        cv2.putText(out, n, (x + 26, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (40, 40, 40), 1, cv2.LINE_AA)
    y = margin + 16 * len(names) + 14
    cv2.putText(out, f"{task}: dot = success,", (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (40, 40, 40), 1, cv2.LINE_AA)
    cv2.putText(out, "x = failure", (x, y + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (40, 40, 40), 1, cv2.LINE_AA)
    return np.ascontiguousarray(out[..., ::-1])


def bars_figure(summaries: dict, methods: list[str], width: int = 900, row_h: int = 22) -> np.ndarray:
    """SR (%) and SPC (over successes) per method, one group of bars per task, as horizontal bars."""
    tasks = [t for t in ("easy", "medium", "hard") if any(k[1] == t for k in summaries)]
    label_w, gap = 170, 30
    panel_w = (width - label_w - gap * 2) // 2
    height = 40 + len(tasks) * (len(methods) * row_h + 30)
    img = np.full((height, width, 3), 255, np.uint8)
    for col, (metric, scale, title) in enumerate((("sr", 100.0, "SR (%)"), ("spc_success", 1.0, "SPC (successes)"))):
        x0 = label_w + col * (panel_w + gap)
        cv2.putText(img, title, (x0, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (30, 30, 30), 1, cv2.LINE_AA)
        y = 40
        for t in tasks:
            if col == 0:
                cv2.putText(img, t, (8, y + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 30, 30), 1, cv2.LINE_AA)
            y += 20
            for i, m in enumerate(methods):
                s = summaries.get((m, t))
                if col == 0:
                    cv2.putText(img, m, (8, y + row_h - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
                v = getattr(s, metric) if s is not None else float("nan")
                if np.isfinite(v):
                    w = int(panel_w * min(max(v / scale, 0.0), 1.0))
                    colour = METHOD_COLOURS[i % len(METHOD_COLOURS)]
                    cv2.rectangle(img, (x0, y + 3), (x0 + max(w, 1), y + row_h - 3), colour, -1)
                    txt = f"{v:.0f}" if scale > 1 else f"{v:.2f}"
                    cv2.putText(img, txt, (x0 + w + 4, y + row_h - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (30, 30, 30), 1, cv2.LINE_AA)
                y += row_h
            y += 10
    return img  # drawn in RGB order directly
