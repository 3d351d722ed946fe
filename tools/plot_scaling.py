"""Scaling plots: ms per call against views, splats and pixels (tools/bench_render.py JSON files), or against
views for ours and gsplat's batched call (a `beings bench` JSON).

    python tools/plot_scaling.py render_cpu.json render_cuda.json --out scaling.png   # tools/bench_render.py's JSON
    python tools/plot_scaling.py --bench results/bench/h200/bench.json --out docs/render_h200.png

One panel per sweep (log-log), one line per JSON file, labelled with the machine it names; with --bench one
panel per scene, a line per renderer and resolution.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

COLOURS = [(200, 90, 30), (40, 140, 40), (30, 30, 200), (150, 50, 150)]  # BGR
PANELS = [("batch", "views", "views per call"), ("splats", "splats", "splats"), ("resolution", "pixels", "pixels per view")]


def _x(row: dict, key: str) -> float:
    if key == "pixels":
        w, h = (int(v) for v in row["resolution"].split("x"))
        return float(w * h)
    return float(row[key])


def panel(series: list[tuple[str, list[tuple[float, float]]]], xlabel: str, size=(460, 340)) -> np.ndarray:
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 60, 15, 15, 45
    xs = np.log10([x for _, pts in series for x, _ in pts])
    ys = np.log10([y for _, pts in series for _, y in pts])
    x0, x1 = np.floor(xs.min()), np.ceil(xs.max())
    y0, y1 = np.floor(ys.min()), np.ceil(ys.max())

    def to_px(x: float, y: float) -> tuple[int, int]:
        u = left + (np.log10(x) - x0) / max(x1 - x0, 1e-9) * (w - left - right)
        v = h - bottom - (np.log10(y) - y0) / max(y1 - y0, 1e-9) * (h - top - bottom)
        return int(round(u)), int(round(v))

    cv2.rectangle(img, (left, top), (w - right, h - bottom), (0, 0, 0), 1)
    for e in range(int(x0), int(x1) + 1):
        u, _ = to_px(10.0**e, 10.0**y0)
        cv2.line(img, (u, h - bottom), (u, h - bottom + 4), (0, 0, 0), 1)
        cv2.putText(img, f"1e{e}", (u - 14, h - bottom + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    for e in range(int(y0), int(y1) + 1):
        _, v = to_px(10.0**x0, 10.0**e)
        cv2.line(img, (left - 4, v), (left, v), (0, 0, 0), 1)
        cv2.putText(img, f"{10.0**e:g} ms", (4, v + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (w // 2 - 40, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (name, pts) in enumerate(series):
        colour = COLOURS[k % len(COLOURS)]
        pix = [to_px(x, y) for x, y in sorted(pts)]
        for a, b in zip(pix[:-1], pix[1:]):
            cv2.line(img, a, b, colour, 2, cv2.LINE_AA)
        for p in pix:
            cv2.circle(img, p, 3, colour, -1, cv2.LINE_AA)
        cv2.putText(img, name, (left + 8, top + 16 + 16 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
    return img


def bench_panels(run: dict, resolutions=("64x48", "160x120")) -> list[np.ndarray]:
    """One panel per scene of a `beings bench` run: ms against views, ours and gsplat's batched call."""
    panels = []
    for scene in dict.fromkeys(r["scene"] for r in run["render"]):
        series = []
        for res in resolutions:
            rows = [r for r in run["render"] if r["scene"] == scene and r["resolution"] == res]
            for who, key in (("ours", "ours_ms"), ("gsplat", "gsplat_ms")):
                pts = [(float(r["views"]), r[key]) for r in rows if r.get(key)]
                if pts:
                    series.append((f"{who} {res}", pts))
        if series:
            splats = next(r["splats"] for r in run["render"] if r["scene"] == scene)
            panels.append(panel(series, f"views ({scene}, {splats} splats)"))
    return panels


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", type=Path, nargs="*", help="JSON files written by tools/bench_render.py --out")
    ap.add_argument("--bench", type=Path, default=None, help="a `beings bench --out` JSON instead: ours against gsplat")
    ap.add_argument("--out", type=Path, default=Path("docs/scaling.png"))
    args = ap.parse_args()
    if args.bench is not None:
        panels = bench_panels(json.loads(args.bench.read_text()))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.out), np.concatenate(panels, axis=1))
        print(f"wrote {args.out}")
        return
    if not args.results:
        ap.error("give bench_render.py JSON files, or --bench FILE")
    runs = [json.loads(p.read_text()) for p in args.results]
    panels = []
    for sweep, key, label in PANELS:
        series = []
        for run in runs:
            rows = run.get(sweep) or []
            if rows:
                fixed = {k: rows[0][k] for k in ("views", "splats", "resolution") if k != key and k in rows[0]}
                tag = ", ".join(f"{v} {k}" if k != "resolution" else str(v) for k, v in fixed.items())
                series.append((f"{run['info']['machine']} ({tag})", [(_x(r, key), r["ms"]) for r in rows]))
        if series:
            panels.append(panel(series, label))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.concatenate(panels, axis=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
