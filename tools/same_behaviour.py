"""Whether two checkouts behave the same: renders saved by one and compared with the other's, and two episode files
compared step for step. For a change that should change no behaviour (a refactor):

    PYTHONPATH=<old tree> python tools/same_behaviour.py renders old.npz      # the old tree's renders (a source tree
    python tools/same_behaviour.py renders new.npz                           # of that age maps its kernels itself)
    python tools/same_behaviour.py compare-renders old.npz new.npz
    python tools/same_behaviour.py compare-episodes old/episodes.jsonl new/episodes.jsonl

The renders: a random 3,000-splat scene (SH degree 2) from 12 poses at 64x48 through every compositor, 8 and 16 px
tiles, with and without the 2 px level of detail, counted and sync-free; and the test field's Hard splats from 16
poses with the CPU's and the shared compositor, with and without the level of detail. Episodes are equal when every
field but the timings and the device is (poses, controls, D, stages, collisions, metrics).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

TIMING_FIELDS = {"step_seconds", "wall_seconds", "device"}


def renders(out: str) -> int:
    """Render the fixed cases on the CPU and save each as one (V, H W 5) array (RGB, alpha, depth)."""
    import beings_warp
    from beings_warp import Camera, RenderConfig, Renderer

    try:  # the package's layout
        from beings_warp.evaluation import catalog
        from beings_warp.scene.synthetic import random_scene
    except ImportError:  # a flat one (older checkouts)
        from beings_warp import scenes as catalog
        from beings_warp.synthetic import random_scene

    print(f"beings_warp from {beings_warp.__file__}")
    flat = lambda res, n: np.concatenate([x.reshape(n, -1) for x in res.numpy()], 1)  # noqa: E731
    arrays = {}
    rng = np.random.default_rng(7)
    scene = random_scene(3000, seed=11, sh_degree=2, lo=(-1.0, -3.0, -2.0), hi=(6.0, 3.0, 2.0))
    poses = np.column_stack([rng.uniform(-0.5, 0.5, (12, 2)), rng.uniform(-0.2, 0.2, 12), rng.uniform(-0.6, 0.6, 12)])
    cam = Camera.from_fov(64, 48, 80.0)
    for comp in ("auto", "pixels", "shared", "tiles"):
        for tile in (8, 16):
            for lod in (None, 2.0):
                r = Renderer(scene, cam, device="cpu", config=RenderConfig(tile_size=tile, compositor=comp, lod_pixels=lod))
                arrays[f"random_{comp}_{tile}_{lod}"] = flat(r.render(poses), len(poses))
                free = r.render(poses, sync=False)
                free.check()
                arrays[f"random_{comp}_{tile}_{lod}_sync_free"] = flat(free, len(poses))
    field = catalog.load("test-field")
    splats = field.splats("hard").scene
    fposes = np.column_stack([rng.uniform(-4, 4, (16, 2)), np.full(16, 1.0), rng.uniform(-3.1, 3.1, 16)])
    for comp in ("auto", "shared"):
        for lod in (None, 2.0):
            config = RenderConfig(tile_size=16 if comp == "auto" else 8, compositor=comp, lod_pixels=lod)
            arrays[f"field_{comp}_{lod}"] = flat(Renderer(splats, field.camera, device="cpu", config=config).render(fposes), len(fposes))
    np.savez_compressed(out, **arrays)
    print(f"{out}: {len(arrays)} render sets")
    return 0


def compare_renders(a: str, b: str) -> int:
    x, y = np.load(a), np.load(b)
    differ = [k for k in x if k not in y or not np.array_equal(x[k], y[k])]
    for k in differ:
        print(f"{k}: " + (f"max |difference| {np.abs(x[k] - y[k]).max():.3g}" if k in y else "missing"))
    print(f"{len(x)} render sets, {len(differ)} differ")
    return 1 if differ else 0


def compare_episodes(a: str, b: str) -> int:
    def load(path: str) -> dict:
        rows = {}
        with open(path) as f:
            for line in f:
                r = json.loads(line)
                rows[(r["method"], r["task"], r["seed"])] = {k: v for k, v in r.items() if k not in TIMING_FIELDS}
        return rows

    x, y = load(a), load(b)
    differ = 0
    for key in sorted(set(x) | set(y)):
        if key not in x or key not in y:
            print(f"{key}: only in {'the first' if key in x else 'the second'}")
            differ += 1
            continue
        fields = sorted(f for f in set(x[key]) | set(y[key]) if x[key].get(f) != y[key].get(f))
        if fields:
            print(f"{key}: {', '.join(fields)} differ")
            differ += 1
    print(f"{len(x)} and {len(y)} episodes, {differ} differ")
    return 1 if differ else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("renders").add_argument("out")
    for name in ("compare-renders", "compare-episodes"):
        p = sub.add_parser(name)
        p.add_argument("a")
        p.add_argument("b")
    args = ap.parse_args()
    if args.command == "renders":
        return renders(args.out)
    return (compare_renders if args.command == "compare-renders" else compare_episodes)(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
