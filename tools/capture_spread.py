"""How far from the photo's pose the capture fixtures' runs end: tests/test_capture_run.py's chains (PLY -> `beings scene
import` -> photo -> `beings run --goal-image`) over seeds and starts moved along x or y.

    python tools/capture_spread.py --device cpu            # seeds 0..2, starts moved 0 / 5 cm in x / 5 cm in y

Prints each run's distance and heading error from the photo's pose and whether it approached a view elsewhere, then
the worst of each fixture.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import test_capture_run as chain  # noqa: E402
from fixtures_capture import object_capture, room_capture  # noqa: E402

# name -> (fixture, cameras, scale arguments, photo pose, start pose, extra run arguments), as the tests run them
CASES = {
    "object": (lambda d: object_capture(d, seed=5), "inria", lambda c: ["--scale", repr(1.0 / c.units_per_metre)],
               (-0.849, 0.849, 1.10, -0.785), (-1.394, 1.139, 1.05, -0.585), ["--no-camera-gap"]),
    "room": (lambda d: room_capture(d, seed=11), "transforms", lambda c: ["--camera-height", "1.5"],
             (-1.0, 2.0, 1.5, 0.84), (-1.6, 1.6, 1.45, 1.14), []),
}


class _Quiet:
    """The capsys stand-in run_chain reads: the run's verdict without capturing (the run's output is discarded)."""

    def readouterr(self):
        return type("Printed", (), {"out": "REACHED", "err": ""})()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--shift", type=float, default=0.05, help="metres the start is moved along x, then y")
    ap.add_argument("--fixtures", nargs="+", default=list(CASES), choices=list(CASES))
    args = ap.parse_args()
    for name in args.fixtures:
        make, cameras, scale, goal_true, start_true, extra = CASES[name]
        worst = (0.0, 0.0)
        for seed in args.seeds:
            for shift in ((0.0, 0.0), (args.shift, 0.0), (0.0, args.shift)):
                tmp = Path(tempfile.mkdtemp())
                os.environ["BEINGS_CACHE_DIR"] = str(tmp / "cache")
                (tmp / "capture").mkdir()
                cap = make(tmp / "capture")
                start = (start_true[0] + shift[0], start_true[1] + shift[1], *start_true[2:])
                with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                    rec, goal = chain.run_chain(cap, cap.cameras[cameras], scale(cap), goal_true, start, tmp, args.device, _Quiet(),
                                                [*extra, "--seed", str(seed)])
                end = np.array(rec["poses"][-1])
                distance, heading = float(np.linalg.norm(end[:3] - goal[:3])), chain.yaw_error(end[3], goal[3])
                worst = (max(worst[0], distance), max(worst[1], heading))
                print(f"{name} seed {seed} start moved {shift}: reached {rec['reached']}, {distance:.2f} m, {heading:.2f} rad, "
                      f"approached elsewhere {'approach' in rec['stages']}", flush=True)
        print(f"{name}: worst {worst[0]:.2f} m, {worst[1]:.2f} rad", flush=True)


if __name__ == "__main__":
    main()
