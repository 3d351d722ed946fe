"""Where the last mile ends when it begins 0.57 m and 0.5 rad from the photo's pose: tests/test_run_goal_image.py's
capture (the demo room at 0.12 m, 9,624 splats, 64x48) run from its START moved by N(0, 3 cm) in x, y and N(0, 0.03 rad)
in yaw, with epsilon raised to 0.35 so the last mile starts at the first step (as on a GPU, where D at START falls just
under 0.3), for each search of the last mile.

    python tools/last_mile_spread.py [--starts 12] [--device cpu]

Prints each run's distance and heading error from the photo's pose, then per search how many end within 0.3 m.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_run_goal_image import GOAL, MANIFEST, START  # noqa: E402

SEARCHES = {"localise (photometric)": {"search": "localise", "objective": "photometric"}, "localise (descriptor)": {"search": "localise", "objective": "descriptor"},
            "descent (descriptor)": {"search": "descent", "objective": "descriptor"}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()

    import cv2

    import beings_warp.evaluation.catalog as scenes
    from beings_warp import Camera, MPCConfig, NavigatorConfig, Renderer
    from beings_warp.evaluation.sim import CameraGap, run_goal_image
    from beings_warp.navigation.last_mile import LastMileConfig
    from beings_warp.render.images import save_image
    from beings_warp.scene.synthetic import demo_room

    folder = Path(tempfile.mkdtemp())
    room = demo_room(seed=0, spacing=0.12)
    room.to_ply(folder / "room.ply")
    (folder / "room.toml").write_text(MANIFEST)
    save_image(folder / "goal.png", Renderer(room, Camera.from_fov(64, 48, 90.0), device=args.device).render(GOAL[None]).rgb.numpy()[0])
    field = scenes.load(folder / "room.toml")
    photo = cv2.imread(str(folder / "goal.png"))[..., ::-1]
    rng = np.random.default_rng(1)
    starts = [START] + [START + np.array([*rng.normal(0, 0.03, 2), 0.0, rng.normal(0, 0.03)]) for _ in range(args.starts - 1)]
    for name, overrides in SEARCHES.items():
        ends = []
        for i, start in enumerate(starts):
            config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=3), prediction_lod=2.0, fast_math=False, epsilon=0.35,
                                     last_mile=LastMileConfig(**overrides))
            rec = run_goal_image(field, photo, start, config, device=args.device, max_steps=12, camera_gap=CameraGap())
            end = np.array(rec.poses[-1])
            metres = float(np.linalg.norm(end[:3] - GOAL[:3]))
            yaw = abs((end[3] - GOAL[3] + np.pi) % (2 * np.pi) - np.pi)
            ends.append(metres)
            print(f"{name:24s} start {i:2d}: {'reached' if rec.reached else 'step limit'} after {rec.steps:2d} steps, {metres:.3f} m and {yaw:.3f} rad "
                  f"from the photo's pose", flush=True)
        ends = np.array(ends)
        print(f"{name}: {int((ends < 0.3).sum())} of {len(ends)} within 0.3 m (median {np.median(ends):.3f} m, worst {ends.max():.3f} m)", flush=True)


if __name__ == "__main__":
    main()
