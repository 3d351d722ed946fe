"""CUDA register budgets of the render's heaviest kernels against their speed (Nsight Compute, H200: the
shared compositor took 122 registers a thread, so 16 warps an SM, 25 % occupancy; write_splats 96).

    python tools/register_sweep.py --device cuda [--variants base c64 c80,w64 ...] [--repeats 7] [--out sweep.json]

A variant names per-kernel budgets (`__maxnreg__`): c = composite_shared, n = count_splats, w = write_splats
(e.g. `c64,w64`; `base` = the compiler's choice for all, and the renderer's own builds: on a GPU the compositor gathering Gaussians at 80
registers, it and the binning with fast math (render.GPU_FAST_MATH, since the twenty-ninth session: `G,F,c80,M`; `G,c80` is the
exact build before it), two mask bits a turn and segmented uint32 keys past 16-bit tile numbers (the thirtieth: `G,F,D,c80,M,E`);
every other variant builds the compositor from composite_shared's defaults, records, exact and the
compiler's registers, and the binning exactly, with int64 keys past 16-bit tile numbers, plus its letters), `F` the compositor built with
fast math (exp as ex2.approx; its image differs in the last bits), `P` two pixels a lane (`lane_pixels=2`: blocks of half
a tile's pixels, each record read from shared memory once for both), `X` each lane's own mask over the batch
(`pixel_masks=True`: a pixel a lane, the lane blends only the records whose box holds its pixel, its warp in step
for the warp's largest count; the default on 8x8 tiles since the seventeenth session), `W` the warp cull
instead (`pixel_masks=False`, the default before), `G` the compositor gathering Gaussians (`gather=True`: it
projects each Gaussian of its list itself, the binning writes keys only, no records; with `c80` the GPU default
since the eighteenth session, render.GPU_SHARED_BUILD), `D` two set bits of each lane's mask a turn of its blend loop
(`unroll=2`, with X or G: both alphas before either blend), `S` the counted render reading its counts before it
launches write_splats (render.OVERLAP_COUNT_READBACK off; the compositor stays the renderer's build unless the variant
names another), `M` the binning kernels (chunk_visibility, count_splats, write_splats) built with fast math (approximate
division, sqrt and log in the projection, its support and the depth key; the images differ in the last bits, and
a Gaussian at a tile's edge may bin one tile differently), `N` calls past 16-bit tile numbers rendered in passes with uint32
sort keys (render.SPLIT_FOR_NARROW_KEYS; only calls of more than 1,365 views at 64x48 or 218 at 160x120: time it with
--views 2048, or --resolution 160x120; the images
the same bit for bit), `E` such calls in one pass instead, their keys sorted in segments that fit uint32 keys
(render.SEGMENTED_NARROW_KEYS; N's condition, one compositor launch, no syncs between passes; the images the same),
and `b<N>` count_splats' and write_splats' blocks of N
threads (render.BINNING_BLOCK_DIM, default 256). (`m`, write_splats a thread per member, lost on an H100 in the
seventeenth session and is gone; `L`, `U` and `B`, the fields layout, no cull and the update in a branch, went in the
twentieth: none could hold the lane masks or the gather; `V` the record masks, `K` the packed Gaussian rows, `Q` the
next entry's prefetch and `T` the keys written through shared memory went in the twenty-eighth: on an H200 P,V drew
the headline in 17.46 ms against base's 10.44, K and Q in 10.49 and 10.56, and T's kernel faulted.) For each: the headline render (512 views of the test
field at 64x48, 8x8 tiles, shared compositor) and one MPC step (N = 64, K = 8, 2 px LOD, CUDA graph), wall ms
per call (median of --repeats after warm-up, device synchronised) and device ms by kernel (Warp's CUDA
activity timing), and the render's largest |RGB| difference from `base` (a budget changes only register
allocation, so anything but 0 is a fault). The kernels are rebuilt per variant and swapped into kernels.splat
and kernels.composite, which the renderer reads at launch time. tools/with_variant.py runs the `beings` CLI with a
variant installed, or with the fastest of a sweep's --out JSON (`fastest`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import warp as wp  # noqa: E402

from bench_render import RESOLUTIONS, machine_name  # noqa: E402
from gpu_profile import profile  # noqa: E402

import beings_warp.render as render_module  # noqa: E402
from beings_warp.kernels import composite, splat  # noqa: E402  (the modules the renderer launches from)
from beings_warp import Camera, RenderConfig, Renderer, scenes  # noqa: E402
from beings_warp.bench import field_views  # noqa: E402
from beings_warp.device import resolve_device  # noqa: E402
from beings_warp.mpc import MPCConfig  # noqa: E402
from beings_warp.navigator import Navigator, NavigatorConfig  # noqa: E402

KERNELS = {"n": "count_splats", "w": "write_splats"}  # c: the composite_shared factory
BINNING = ("chunk_visibility", "count_splats", "write_splats")  # the kernels `M` builds with fast math
ORIGINAL = {name: getattr(splat, name) for name in BINNING}
ORIGINAL_FACTORY = composite.composite_shared
ORIGINAL_FAST_MATH = render_module.GPU_FAST_MATH
ORIGINAL_SPLIT = render_module.SPLIT_FOR_NARROW_KEYS
ORIGINAL_SEGMENTED = render_module.SEGMENTED_NARROW_KEYS
# one-letter variants: composite_shared's keyword arguments (COMPOSITOR_OPTIONS)
FLAGS = {"F": ("fast_math", True), "P": ("lane_pixels", 2), "X": ("pixel_masks", True), "W": ("pixel_masks", False), "G": ("gather", True),
         "D": ("unroll", 2), "S": ("overlap", False), "M": ("binning_fast_math", True),
         "N": ("narrow_split", True), "E": ("segmented", True)}
COMPOSITOR_OPTIONS = ("fast_math", "lane_pixels", "pixel_masks", "gather", "unroll")


def parse_variant(text: str) -> dict:
    """`c64,w80` -> {"c": 64, "w": 80}; `b128` -> {"block": 128};
    `F` -> {"fast_math": True}; `P` -> {"lane_pixels": 2}; `X` -> {"pixel_masks": True}; `W` -> {"pixel_masks": False};
    `G` -> {"gather": True}; `D` -> {"unroll": 2}; `S` -> {"overlap": False}; `M` -> {"binning_fast_math": True}; `N` -> {"narrow_split": True}; `E` -> {"segmented": True}; `base` -> {}."""
    if text == "base":
        return {}
    out: dict = {}
    for part in text.split(","):
        if part in FLAGS:
            out.update([FLAGS[part]])
            continue
        if part[:1] == "b" and part[1:].isdigit() and int(part[1:]) in (32, 64, 128, 256, 512):
            out["block"] = int(part[1:])
            continue
        if part[:1] not in ("c", *KERNELS) or not part[1:].isdigit() or int(part[1:]) < 16:
            raise SystemExit(f"register_sweep: variant {text!r}: {part!r} is not one of {sorted(FLAGS)}, b32..b512 or c/n/w followed by a budget >= 16")
        out[part[0]] = int(part[1:])
    return out


def install(budgets: dict) -> None:
    """Swap the budgeted (or fast-math) binning kernels into beings_warp.kernels.splat and the compositor build into
    .composite (the others, and with `base` all, back to the originals)."""
    caps = {name: budgets.get(letter) for letter, name in KERNELS.items()}
    for name in BINNING:
        setattr(splat, name, splat.kernel_build(ORIGINAL[name], max_registers=caps.get(name)))
    # base: the renderer's defaults (on a GPU its binning with fast math); a variant: exact binning unless it names M
    render_module.GPU_FAST_MATH = ORIGINAL_FAST_MATH if not budgets else bool(budgets.get("binning_fast_math"))
    render_module.BINNING_BLOCK_DIM = budgets.get("block", 256)
    render_module.OVERLAP_COUNT_READBACK = budgets.get("overlap", True)
    render_module.SPLIT_FOR_NARROW_KEYS = ORIGINAL_SPLIT if not budgets else bool(budgets.get("narrow_split") or budgets.get("segmented"))
    render_module.SEGMENTED_NARROW_KEYS = ORIGINAL_SEGMENTED if not budgets else bool(budgets.get("segmented"))
    options = {k: budgets[k] for k in COMPOSITOR_OPTIONS if k in budgets}  # the rest keep the factory's defaults
    if "c" in budgets:
        options["max_registers"] = budgets["c"]
    # base: the renderer's own build (render.GPU_SHARED_BUILD on a GPU); a variant: the factory's defaults (records, the
    # compiler's registers) with its options, `D` left out of a
    # compositor with tiles of more than 8x8 (no pixel masks there)
    composite.composite_shared = ORIGINAL_FACTORY if not options else (lambda batch, **renderer_options: ORIGINAL_FACTORY(batch, **tile_options(options, batch)))


def tile_options(options: dict, pixels: int) -> dict:
    """A variant's compositor options for tiles of `pixels`: `D` (two mask bits a turn) only where pixel masks build
    (tiles of at most 8x8; an MPC step's or a prior's larger tiles keep one)."""
    return {k: v for k, v in options.items() if not (k == "unroll" and pixels > 64)}


def fastest(sweep: dict, tolerance: float = 1e-3) -> str:
    """The variant of a sweep's --out JSON whose render took the least wall time among those that ran and drew
    base's images (largest |RGB| difference below `tolerance`); "base" where none did."""
    rows = [r for r in sweep.get("variants", []) if "error" not in r and "render" in r and r.get("render_max_abs_diff", 1.0) < tolerance]
    return min(rows, key=lambda r: r["render"]["wall_ms"])["variant"] if rows else "base"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--variants", nargs="+", default=["base", "G,F,c80,M", "G,F,D,c72,M", "G,F,D,c80,M,N", "G,F,D,c80,M,n64,w64", "G,c80", "S", "base"],
                    help="variants in order (the default: the open decisions first, so a sweep cut short by its time "
                         "limit still answers them, and base again last: how far the card drifts over the sweep)")
    ap.add_argument("--views", type=int, default=512)
    ap.add_argument("--resolution", default="64x48", choices=list(RESOLUTIONS), help="the render's view size (the MPC step stays at 64x48)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-mpc", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    variants = [(v, parse_variant(v)) for v in args.variants]
    device = resolve_device(args.device)
    print(f"# {machine_name(device)}, warp {wp.__version__}, median of {args.repeats}", flush=True)
    field = scenes.load("test-field")
    scene = field.splats("hard").scene
    _, poses = field_views(args.views)
    width, height = RESOLUTIONS[args.resolution]
    goal = field.goal_image("hard", device=str(device))
    state = np.array(field.task("hard").start)
    out: dict = {"device": machine_name(device), "variants": []}
    reference = None
    rows = []
    for label, budgets in variants:
        install(budgets)
        row: dict = {"variant": label, "budgets": budgets}
        try:
            r = Renderer(scene, Camera.from_fov(width, height, 90.0), device=device, config=RenderConfig(tile_size=8, compositor="shared"))
            vm = r.view_matrices(poses)
            rgb = r.render(vm).rgb.numpy()
            if reference is None:
                reference = rgb
            row["render_max_abs_diff"] = float(np.abs(rgb - reference).max())
            row["render"] = profile(lambda: r.render(vm), device, args.repeats)
            del r
            if not args.skip_mpc:
                cfg = NavigatorConfig(mpc=MPCConfig(num_samples=64, horizon=8), view_width=64, view_height=48, prediction_lod=2.0, compositor="shared")
                nav = Navigator(scene, goal, field.camera, field.manifest.search_min, field.manifest.search_max, cfg, device=str(device))
                nav.mpc.cuda_graph = True
                row["mpc_graph"] = profile(lambda: nav.mpc.plan(state, nav.belief, nav.goal_descriptor), device, args.repeats)
                del nav
        except Exception as exc:  # report (a budget the compiler refuses) and go on
            row["error"] = f"{type(exc).__name__}: {exc}"
        out["variants"].append(row)
        rows.append(row)
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(out, indent=1))
        kern = {k: v["ms"] for k, v in row.get("render", {}).get("activities", {}).items()}
        top = ", ".join(f"{k.split('_cuda')[0]} {v:.2f}" for k, v in sorted(kern.items(), key=lambda kv: -kv[1])[:4])
        print(f"{label}: {row.get('error', '')} render {row.get('render', {}).get('wall_ms', float('nan')):.2f} ms ({top}); "
              f"step {row.get('mpc_graph', {}).get('wall_ms', float('nan')):.2f} ms", flush=True)
    install({})
    print("\n| variant | render wall ms | render device ms | composite ms | write ms | count ms | MPC step (graph) ms | max abs RGB diff |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        if "error" in row:
            print(f"| {row['variant']} | failed: {row['error'][:80]} | | | | | | |")
            continue
        acts = row["render"]["activities"]

        def kernel_ms(prefix: str) -> float:  # activity names read "forward kernel <name>_<hash>"
            return sum(a["ms"] for k, a in acts.items() if k.removeprefix("forward kernel ").startswith(prefix))

        step = row.get("mpc_graph", {}).get("wall_ms", float("nan"))
        print(f"| {row['variant']} | {row['render']['wall_ms']:.2f} | {row['render']['device_ms']:.2f} | {kernel_ms('composite_'):.2f} | "
              f"{kernel_ms('write_splats'):.2f} | {kernel_ms('count_splats'):.2f} | {step:.2f} | {row['render_max_abs_diff']:.3g} |")
    print(f"\n{machine_name(device)}")


if __name__ == "__main__":
    main()
