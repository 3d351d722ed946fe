"""The speed benchmark in one run on one device (`beings bench`): render throughput, the same views by
gsplat and by one call per view, the floor of the headline case (CUDA), the MPC step split into its
stages, and episode wall times.

    beings bench --device cuda --out bench.json      # prints Markdown tables, writes every figure as JSON

Every time is the median of `repeats` calls after a warm-up call, the device
synchronised around each call (`wp.synchronize_device`; gsplat's with
`torch.cuda.synchronize`). Scenes: the built-in test field (Hard task,
215,670 splats; poses uniform over its search box) and the demo room at about
1M splats (poses uniform inside the room). gsplat's `rasterization()` gets all
cameras in one call (packed and unpacked layouts, tile sides 16 and 8: the
fastest is reported); the per-view loops are timed over `loop_views` views and
scaled to the batch (the paper's reference code renders one view per call). On CUDA
ours is also timed as a CUDA graph: the batch rendered without its count sync and
captured once, then replayed (`graph_row`; what the MPC step does each step).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

import beings_warp.render.renderer as render_module
from beings_warp.atomic import write_text
from beings_warp.device import DeviceDefaults, resolve_device
from beings_warp.render.camera import Camera, as_view_matrices
from beings_warp.render.renderer import RenderConfig, Renderer, RenderResult

RESOLUTIONS = {"64x48": (64, 48), "96x72": (96, 72), "160x120": (160, 120), "320x240": (320, 240)}
_ROOMS: dict[int, object] = {}


def room_with(num_splats: int):
    """The demo room at the spacing that gives about num_splats Gaussians (39k at 0.06 m)."""
    from beings_warp.scene.synthetic import demo_room

    if num_splats not in _ROOMS:
        _ROOMS[num_splats] = demo_room(seed=0, spacing=0.06 * np.sqrt(38992 / num_splats))
    return _ROOMS[num_splats]


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """n poses (x, y, z, yaw) uniform inside the demo room."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-2.5, 2.5, n), rng.uniform(-2.5, 2.5, n), rng.uniform(0.5, 2.0, n), rng.uniform(-np.pi, np.pi, n)], 1)


def field_views(n: int, seed: int = 0, task: str = "hard") -> tuple[object, np.ndarray]:
    """The test field's splats for `task` and n poses uniform over its search box."""
    import beings_warp.evaluation.catalog as scenes

    f = scenes.load("test-field")
    lo, hi = np.array(f.manifest.search_min), np.array(f.manifest.search_max)
    rng = np.random.default_rng(seed)
    poses = np.stack([rng.uniform(lo[0], hi[0], n), rng.uniform(lo[1], hi[1], n), rng.uniform(lo[2], hi[2], n), rng.uniform(-np.pi, np.pi, n)], 1)
    return f.splats(task).scene, poses


def median_time(fn, sync, repeats: int) -> float:
    """Median wall seconds of fn() over `repeats` calls after one warm-up, sync() after each."""
    fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_call(fn, device, repeats: int) -> float:
    return median_time(fn, lambda: wp.synchronize_device(device), repeats)


def machine_name(device) -> str:
    """The GPU's name, or the CPU model."""
    if device.is_cuda:
        return device.name
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "cpu"


@dataclass
class BenchConfig:
    """What `beings bench` measures; None picks the issue's full sweep on a GPU and a CPU-sized one on a CPU."""

    device: str = "auto"
    views: tuple[int, ...] | None = None  # GPU: 64 256 512 1024 2048; CPU: 16 64
    resolutions: tuple[str, ...] | None = None  # GPU: 64x48 96x72 160x120; CPU: 64x48
    scenes: tuple[str, ...] | None = None  # "field" and/or "room1m"; CPU: field
    samples: tuple[int, ...] | None = None  # MPC N; GPU: 32 64 128 256; CPU: the CPU's default N (DeviceDefaults)
    horizons: tuple[int, ...] | None = None  # MPC K; GPU: 5 8 10; CPU: the CPU's default K
    tasks: tuple[str, ...] = ("easy", "medium", "hard")  # episodes (empty: none)
    repeats: int = 5
    loop_views: int = 16
    gsplat: bool = True  # compare with gsplat where it imports and the device is CUDA
    tile_size: int | None = None  # our rasteriser's tile side (default: the navigator's on the device, DeviceDefaults)
    compositor: str = "auto"
    prediction_voxel: float | None = None  # MPC rollouts from splats merged per voxel (m); 0: off
    prediction_lod: float | None = None  # or with the screen-space LOD (px); neither: the command line's (2 px)
    render_lods: tuple[float, ...] | None = None  # the same views also with the screen-space LOD at each (px); GPU: 0.5 1; CPU: none
    seed: int = 0
    exact_math: bool = False  # our kernels built exactly on GPUs too (RenderConfig.fast_math=False; default: fast math there)

    @property
    def fast_math(self) -> bool | None:
        """RenderConfig.fast_math for every renderer and navigator of the run (None: the device's default)."""
        return False if self.exact_math else None

    def resolved(self, device) -> "BenchConfig":
        gpu = device.is_cuda
        defaults = DeviceDefaults.for_device(device)
        pick = lambda value, g, c: tuple(value) if value is not None else (g if gpu else c)  # noqa: E731
        out = BenchConfig(**asdict(self))
        out.views = pick(self.views, (64, 256, 512, 1024, 2048), (16, 64))
        out.resolutions = pick(self.resolutions, ("64x48", "96x72", "160x120"), ("64x48",))
        out.scenes = pick(self.scenes, ("field", "room1m"), ("field",))
        out.samples = pick(self.samples, (32, 64, 128, 256), (defaults.samples,))
        out.horizons = pick(self.horizons, (5, 8, 10), (defaults.horizon,))
        out.tile_size = self.tile_size or defaults.tile_size
        out.render_lods = pick(self.render_lods, (0.5, 1.0), ())
        for tau in out.render_lods:
            try:
                RenderConfig(lod_pixels=tau)
            except ValueError as exc:
                raise ValueError(f"bench render_lods: {exc}") from None
        for r in out.resolutions:
            if r not in RESOLUTIONS:
                raise ValueError(f"bench resolutions: unknown {r!r} (choose from {', '.join(RESOLUTIONS)})")
        for s in out.scenes:
            if s not in ("field", "room1m"):
                raise ValueError(f"bench scenes: unknown {s!r} (field, room1m)")
        if self.repeats < 1 or self.loop_views < 1:
            raise ValueError(f"bench repeats and loop_views must be >= 1, got {self.repeats} and {self.loop_views}")
        for name in ("views", "samples", "horizons"):
            bad = [v for v in getattr(out, name) if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1]
            if bad:
                raise ValueError(f"bench {name} must be positive integers, got {', '.join(map(repr, bad))}")
        if out.tasks:
            import beings_warp.evaluation.catalog as scenes

            field = scenes.load("test-field")
            for task in out.tasks:
                field.task(task)  # an unknown task fails here, naming the manifest and its tasks
        return out


@dataclass
class BenchResult:
    info: dict
    render: list = field(default_factory=list)
    floor: dict = field(default_factory=dict)
    mpc: list = field(default_factory=list)
    episodes: list = field(default_factory=list)


def _gsplat():
    try:
        import gsplat
        import torch

        return gsplat, torch
    except Exception:  # not installed, or its CUDA build fails
        return None, None


def image_agreement(ours: np.ndarray, other: np.ndarray) -> dict:
    """Mean |RGB| difference and PSNR = 10 log10(1 / MSE) (RGB in [0, 1]; MSE over every view's pixels, floored at
    1e-12, so views rendered identically do not make it infinite) of two (V, H, W, 3) renders."""
    d = ours.astype(np.float64) - other.astype(np.float64)
    mse = max(float(np.mean(d**2)), 1e-12)
    return {"rgb_mean_abs_diff": float(np.abs(d).mean()), "psnr_db": 10.0 * np.log10(1.0 / mse)}


def bench_render(cfg: BenchConfig, device, say=print, rows: list | None = None, saved=lambda: None) -> list[dict]:
    """Ours batched, ours one call per view, gsplat batched and per view, and ours with the screen-space LOD at each
    of cfg.render_lods (its image against ours as given), on every scene x resolution x batch (rows appended to
    `rows`, `saved()` called after each)."""
    gsplat, torch = _gsplat() if (cfg.gsplat and device.is_cuda) else (None, None)
    rows = [] if rows is None else rows
    sync = lambda: wp.synchronize_device(device)  # noqa: E731
    max_views = max(cfg.views)
    for scene_name in cfg.scenes:
        scene, poses = field_views(max_views, cfg.seed) if scene_name == "field" else (room_with(1_000_000), random_poses(max_views, cfg.seed))
        g = None
        if gsplat is not None:
            tdev = torch.device("cuda", device.ordinal)
            g = gsplat_tensors(torch, scene, tdev)
            tsync = lambda: torch.cuda.synchronize(tdev)  # noqa: E731
        for res in cfg.resolutions:
            w, h = RESOLUTIONS[res]
            cam = Camera.from_fov(w, h, 90.0)
            renderer = Renderer(scene, cam, device=device, config=RenderConfig(tile_size=cfg.tile_size, compositor=cfg.compositor, fast_math=cfg.fast_math))
            lod_renderers = {tau: Renderer(scene, cam, device=device, config=RenderConfig(tile_size=cfg.tile_size, compositor=cfg.compositor, lod_pixels=tau, fast_math=cfg.fast_math))
                             for tau in cfg.render_lods}  # fmt: skip
            for v in cfg.views:
                mats = as_view_matrices(poses[:v]).astype(np.float32)
                row = {"scene": scene_name, "splats": scene.num_gaussians, "resolution": res, "views": v}
                vm = renderer.view_matrices(mats)
                try:
                    row["ours_ms"] = 1e3 * median_time(lambda: renderer.render(vm), sync, cfg.repeats)
                except (ValueError, RuntimeError) as exc:  # too many (view, Gaussian) pairs for one batch, or out of memory
                    row["ours_error"] = str(exc)
                    rows.append(row)
                    saved()
                    say(f"{scene_name} {res} {v} views: ours n/a ({exc})")
                    continue
                row["ours_views_per_s"] = v / row["ours_ms"] * 1e3
                out = renderer.render(vm)
                full_rgb = out.rgb.numpy()  # what gsplat's and the LOD's images are compared with
                row["records"], row["intersections"] = out.num_records, out.num_intersections
                lv = min(v, cfg.loop_views)
                singles = [renderer.view_matrices(mats[i : i + 1]) for i in range(lv)]
                row["ours_loop_ms"] = 1e3 * median_time(lambda: [renderer.render(s) for s in singles], sync, max(1, cfg.repeats // 2)) * v / lv
                if g is not None:
                    try:
                        row |= _gsplat_row(gsplat, torch, g, scene, renderer, mats, full_rgb, cfg, tsync)
                        torch.cuda.empty_cache()  # torch's cached blocks are not free to Warp (a 2,048-view 1M-splat pass ran out)
                    except Exception as exc:  # e.g. gsplat's CUDA build failing on first use: keep our figures
                        row["gsplat_error"] = f"{type(exc).__name__}: {exc}"
                        say(f"gsplat failed ({row['gsplat_error']}); no more gsplat rows")
                        g = None
                if device.is_cuda:
                    row |= graph_row(renderer, vm, full_rgb, sync, cfg.repeats)
                for tau, lod_renderer in lod_renderers.items():
                    row |= _lod_row(lod_renderer, tau, mats, full_rgb, sync, cfg.repeats, say)
                rows.append(row)
                saved()
                gs = row.get("gsplat_ms")
                say(
                    f"{scene_name} {scene.num_gaussians} {res} {v:5d} views: ours {row['ours_ms']:8.2f} ms ({row['ours_views_per_s']:8.0f} views/s)"
                    f"  one call per view {row['ours_loop_ms']:9.1f} ms"
                    + (f"  as a CUDA graph {row['ours_graph_ms']:8.2f} ms" if "ours_graph_ms" in row else "")
                    + (f"  gsplat {gs:8.2f} ms (gsplat/ours {gs / row['ours_ms']:.2f})" if gs else "")
                    + "".join(f"  LOD {t:g} px {row[f'lod{t:g}_ms']:.2f} ms ({row[f'lod{t:g}_psnr_db']:.1f} dB)" for t in lod_renderers if f"lod{t:g}_ms" in row)
                )
            renderer = lod_renderers = None  # free their buffers before the next resolution
            if torch is not None:
                torch.cuda.empty_cache()
    return rows


def graph_row(renderer: Renderer, vm: wp.array, full_rgb: np.ndarray, sync, repeats: int) -> dict:
    """CUDA: the same batch rendered without the count sync (`render(sync=False)`, its buffers sized 1.25 x the
    counted call's records and pairs, the sort over that many keys) and captured once as a CUDA graph, then
    replayed: what a caller that renders a batch of that size each step pays (the MPC step does this). Wall ms
    per replay, whether its counts fitted the reserve, and its largest |RGB| difference from the counted render.
    {"ours_graph_error": ...} where the views take counted passes (memory, max_pairs) or the capture fails."""
    try:
        first = renderer.render(vm, sync=False)
        if not first.pending:  # counted sub-batches (memory, max_pairs) sync: a capture would fail (CUDA error 906)
            return {"ours_graph_error": "the views render in counted passes, which sync"}
        if not first.check():  # sizes the reserve and grows the buffers outside the capture
            renderer.render(vm, sync=False).check()
        generation = renderer.buffers_generation
        with wp.ScopedCapture(renderer.device) as capture:
            out = renderer.render(vm, sync=False)
        if not out.pending:
            return {"ours_graph_error": "the views render in counted passes, which sync"}
        if renderer.buffers_generation != generation:
            return {"ours_graph_error": "the renderer reallocated its buffers during the capture"}
        replay = lambda: wp.capture_launch(capture.graph)  # noqa: E731
        replay()
        complete = RenderResult(out.rgb, out.alpha, out.depth, -1, -1, list(out.pending)).check()
        diff = float(np.abs(out.rgb.numpy() - full_rgb).max())
        ms = 1e3 * median_time(replay, sync, repeats)
    except Exception as exc:  # a capture the device or driver refuses: keep the other figures
        return {"ours_graph_error": f"{type(exc).__name__}: {exc}"}
    return {"ours_graph_ms": ms, "ours_graph_complete": complete, "ours_graph_max_abs_rgb_diff": diff}


def _lod_row(renderer: Renderer, tau: float, mats: np.ndarray, full_rgb: np.ndarray, sync, repeats: int, say) -> dict:
    """The same views through `renderer` (its lod_pixels = tau): time, records and image against the full render."""
    key = f"lod{tau:g}"
    vm = renderer.view_matrices(mats)
    try:
        ms = 1e3 * median_time(lambda: renderer.render(vm), sync, repeats)
    except (ValueError, RuntimeError) as exc:
        say(f"LOD {tau:g} px: n/a ({exc})")
        return {f"{key}_error": str(exc)}
    out = renderer.render(vm)
    agree = image_agreement(full_rgb, out.rgb.numpy())
    return {f"{key}_ms": ms, f"{key}_records": out.num_records, f"{key}_rgb_mean_abs_diff": agree["rgb_mean_abs_diff"], f"{key}_psnr_db": agree["psnr_db"]}


def _installed(dist: str) -> str | None:
    """The installed version of a distribution without importing it (None where it is not installed)."""
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def gsplat_tensors(torch, scene, tdev) -> dict:
    """The scene's Gaussians as torch tensors on `tdev`, named as gsplat's rasterization() takes them."""
    names = (("means", "means"), ("quats", "quats"), ("scales", "scales"), ("opacities", "opacities"), ("colors", "sh"))
    return {k: torch.as_tensor(getattr(scene, a), device=tdev) for k, a in names}


def gsplat_caller(gsplat, torch, g: dict, scene, renderer):
    """call(viewmats (C, 4, 4) tensor, packed, tile) -> gsplat's render of the same views with our renderer's
    camera, near and far planes, SH degree and 0.3 px dilation."""
    cam = renderer.camera
    k = torch.as_tensor(cam.intrinsics(), dtype=torch.float32, device=g["means"].device)

    def call(viewmats, packed: bool, tile: int):
        c = viewmats.shape[0]
        return gsplat.rasterization(
            g["means"], g["quats"], g["scales"], g["opacities"], g["colors"], viewmats, k.expand(c, 3, 3), cam.width, cam.height,
            near_plane=renderer.config.near, far_plane=renderer.config.far, sh_degree=scene.sh_degree, packed=packed, eps2d=0.3, tile_size=tile,
        )

    return call


def gsplat_fastest(torch, call, vm, num_splats: int, tile_sizes, repeats: int, tsync) -> tuple[dict, tuple | None]:
    """Time gsplat's batched call over packed/unpacked layouts and tile sizes: ({layout: ms}, (ms, packed, tile) of the fastest)."""
    row, best = {}, None
    for tile in tile_sizes:
        for packed in (True, False):
            if not packed and vm.shape[0] * num_splats > 4e8:
                continue  # the unpacked layout holds (C, N) arrays
            try:
                t = 1e3 * median_time(lambda: call(vm, packed, tile), tsync, repeats)
            except torch.OutOfMemoryError:
                torch.cuda.empty_cache()
                continue
            row[f"gsplat_{'packed' if packed else 'unpacked'}_tile{tile}_ms"] = t
            if best is None or t < best[0]:
                best = (t, packed, tile)
    return row, best


def _gsplat_row(gsplat, torch, g, scene, renderer, mats, ours_rgb, cfg, tsync) -> dict:
    vm = torch.as_tensor(mats, device=g["means"].device)
    v = len(mats)
    call = gsplat_caller(gsplat, torch, g, scene, renderer)
    row, best = gsplat_fastest(torch, call, vm, scene.num_gaussians, (16, 8), cfg.repeats, tsync)
    if best is None:  # every layout ran out of memory or was skipped (unpacked past 4e8 (view, splat) pairs)
        return row | {"gsplat_error": f"no layout fitted in memory for {v} views of {scene.num_gaussians} splats"}
    t, packed, tile = best
    theirs = call(vm, packed, tile)[0].clamp(0, 1).cpu().numpy()
    lv = min(v, cfg.loop_views)
    row |= {
        "gsplat_ms": t,
        "gsplat_best": f"{'packed' if packed else 'unpacked'}, tile {tile}",
        "gsplat_views_per_s": v / t * 1e3,
        "rgb_mean_abs_diff": float(np.abs(ours_rgb - theirs).mean()),
        "gsplat_psnr_db": image_agreement(ours_rgb, theirs)["psnr_db"],
        "gsplat_loop_ms": 1e3 * median_time(lambda: [call(vm[i : i + 1], True, tile) for i in range(lv)], tsync, max(1, cfg.repeats // 2)) * v / lv,
    }
    return row


PROJECT_FLOPS = 90.0  # per (view, Gaussian): world-to-camera, EWA Jacobian and 2-D covariance, its inverse, culling tests
COMPOSITE_FLOPS = 12.0  # per (pixel, Gaussian) handed to the compositor: conic quadratic, exp, blend


def card_rates(torch, dev) -> tuple[float, float]:
    """(copy bandwidth in bytes/s counting read + write, fp32 flop/s) of a CUDA device, measured with torch:
    a 256 MiB device-to-device copy and an 8192^2 fp32 matrix product with TF32 off (medians)."""
    torch.backends.cuda.matmul.allow_tf32 = False
    a = torch.empty(1 << 28, dtype=torch.uint8, device=dev)
    b = torch.empty_like(a)
    sync = lambda: torch.cuda.synchronize(dev)  # noqa: E731
    bw = 2 * a.numel() / median_time(lambda: b.copy_(a), sync, 10)
    n = 8192
    x, y = torch.randn(n, n, device=dev), torch.randn(n, n, device=dev)
    return bw, 2 * n**3 / median_time(lambda: x @ y, sync, 5)


def render_floor(scene, num_views: int, pixels: int, tile_pixels: int, tile_pairs: int, bandwidth: float, flop_rate: float) -> dict:
    """The least time any renderer could take for one batched render: max(bytes / bandwidth, flops / rate), with
    bytes = every Gaussian's parameters read once + the images written (RGB, alpha, depth in float32) and
    flops = every (view, Gaussian) pair projected + every (pixel, Gaussian) pair the tiles hand to the compositor
    (tile_pairs x tile_pixels, the counts our renderer measured). The sort is left out."""
    g = scene.num_gaussians
    bytes_moved = g * (12 + 12 + 16 + 4 + scene.sh.shape[1] * 12) + num_views * pixels * 5 * 4
    flops = num_views * g * PROJECT_FLOPS + tile_pairs * tile_pixels * COMPOSITE_FLOPS
    mem, alu = bytes_moved / bandwidth, flops / flop_rate
    return {"bytes": bytes_moved, "flops": flops, "copy_bandwidth_Bps": bandwidth, "fp32_flops": flop_rate,
            "floor_memory_ms": mem * 1e3, "floor_arithmetic_ms": alu * 1e3, "floor_ms": max(mem, alu) * 1e3}  # fmt: skip


def bench_floor(cfg: BenchConfig, device, rows: list[dict], say=print) -> dict:
    """The floor of the test field at 512 views, 64x48 (the headline case) beside our measured time; CUDA only."""
    try:
        import torch
    except ImportError:
        return {}
    if not device.is_cuda or not torch.cuda.is_available():
        return {}
    scene, poses = field_views(512, cfg.seed)
    row = next((r for r in rows if (r["scene"], r["resolution"], r["views"]) == ("field", "64x48", 512) and "ours_ms" in r), None)
    if row is None:  # the sweep did not time this case: time it here
        renderer = Renderer(scene, Camera.from_fov(64, 48, 90.0), device=device, config=RenderConfig(tile_size=cfg.tile_size, compositor=cfg.compositor, fast_math=cfg.fast_math))
        vm = renderer.view_matrices(poses)
        out = renderer.render(vm)
        row = {"ours_ms": 1e3 * median_time(lambda: renderer.render(vm), lambda: wp.synchronize_device(device), cfg.repeats),
               "records": out.num_records, "intersections": out.num_intersections}  # fmt: skip
    bw, rate = card_rates(torch, torch.device("cuda", device.ordinal))
    measured = row["ours_ms"]
    res = {"views": 512, "splats": scene.num_gaussians, "records": row["records"], "tile_pairs": row["intersections"],
           "tile_size": cfg.tile_size, "measured_ms": measured}  # fmt: skip
    res |= render_floor(scene, 512, 64 * 48, cfg.tile_size**2, row["intersections"], bw, rate)
    say(f"floor, test field 512 views 64x48: {res['floor_ms']:.3f} ms (copy {bw / 1e12:.2f} TB/s, fp32 {rate / 1e12:.1f} TFLOP/s); "
        f"measured {measured:.2f} ms = {measured / res['floor_ms']:.1f}x")  # fmt: skip
    return res


def bench_mpc(cfg: BenchConfig, device, say=print, rows: list | None = None, saved=lambda: None) -> list[dict]:
    """One full MPC step (sample, render N K views, describe, cost, resample), split into stages, on the test field (Hard)."""
    import beings_warp.evaluation.catalog as scenes
    from beings_warp.navigation.mpc import MPCConfig
    from beings_warp.navigation.navigator import (
        Navigator,
        NavigatorConfig,
        prediction_for,
    )

    f = scenes.load("test-field")
    goal = f.goal_image("hard", device=str(device))
    state = np.array(f.task("hard").start)
    prediction = prediction_for(cfg.prediction_voxel, cfg.prediction_lod)
    rows = [] if rows is None else rows
    for n in cfg.samples:
        for k in cfg.horizons:
            ncfg = NavigatorConfig(
                mpc=MPCConfig(num_samples=n, horizon=k), view_width=64, view_height=48, tile_size=cfg.tile_size, compositor=cfg.compositor, **prediction,
                fast_math=cfg.fast_math,
            )
            nav = Navigator(f.splats("hard").scene, goal, f.camera, f.manifest.search_min, f.manifest.search_max, ncfg, device=str(device))
            plan = lambda: nav.mpc.plan(state, nav.belief, nav.goal_descriptor)  # noqa: E731
            step = median_time(plan, lambda: wp.synchronize_device(device), cfg.repeats)
            nav.mpc.sync_timings = True  # stage split: synchronised between stages (adds the syncs)
            stages: dict[str, list[float]] = {}
            for _ in range(cfg.repeats):
                for key, t in plan().timings.items():
                    stages.setdefault(key, []).append(t)
            row = {"N": n, "K": k, "views": n * k, **prediction, "step_ms": step * 1e3} | {f"{s}_ms": statistics.median(t) * 1e3 for s, t in stages.items()}
            rows.append(row)
            saved()
            say(f"MPC N={n:4d} K={k:3d}: {row['step_ms']:8.2f} ms  " + "  ".join(f"{s} {statistics.median(t) * 1e3:.2f}" for s, t in stages.items()))
    return rows


def bench_episodes(cfg: BenchConfig, device, say=print, rows: list | None = None, saved=lambda: None) -> list[dict]:
    """One seeded 3DGS+BEINGS episode per task with the command line's defaults: wall time, steps, outcome."""
    import beings_warp.evaluation.catalog as scenes
    from beings_warp.evaluation.sim import run_episode
    from beings_warp.navigation.mpc import MPCConfig
    from beings_warp.navigation.navigator import NavigatorConfig, prediction_for

    f = scenes.load("test-field")
    defaults = DeviceDefaults.for_device(device)  # as `beings run`
    ncfg = NavigatorConfig(mpc=MPCConfig(num_samples=defaults.samples, horizon=defaults.horizon), compositor=cfg.compositor, fast_math=cfg.fast_math,
                           **prediction_for(cfg.prediction_voxel, cfg.prediction_lod))
    rows = [] if rows is None else rows
    for task in cfg.tasks:
        t0 = time.perf_counter()
        rec = run_episode(f, task, ncfg, device=str(device), seed=cfg.seed)
        wall = time.perf_counter() - t0
        stepping = float(np.sum(rec.step_seconds))
        row = {"task": task, "wall_s": wall, "setup_s": wall - stepping, "steps_s": stepping, "steps": rec.steps, "success": rec.success,
               "step_s_mean": stepping / max(1, len(rec.step_seconds))}  # fmt: skip
        rows.append(row)
        saved()
        say(f"episode {task}: {'SUCCESS' if rec.success else 'FAILURE'} in {rec.steps} steps, {wall:.1f} s wall "
            f"(set-up {row['setup_s']:.1f} s: splats, vocabulary, prior; {row['step_s_mean'] * 1e3:.0f} ms per step)")
    return rows


def run(cfg: BenchConfig, say=print, out: Path | None = None) -> BenchResult:
    """The three parts in order; with `out`, the JSON is rewritten (atomically) after every row, so an
    interrupted run keeps what it measured."""
    import beings_warp.evaluation.catalog as scenes

    device = resolve_device(cfg.device)
    cfg = cfg.resolved(device)
    RenderConfig(tile_size=cfg.tile_size, compositor=cfg.compositor)  # bad settings fail here, before minutes of work
    for task in cfg.tasks:
        scenes.load("test-field").task(task)
    gsplat, torch = _gsplat() if device.is_cuda else (None, None)
    info = {
        "machine": machine_name(device), "device": str(device), "warp": wp.__version__, "python": platform.python_version(),
        "gsplat": getattr(gsplat, "__version__", None), "torch": getattr(torch, "__version__", None) or _installed("torch"), "config": asdict(cfg),
        "command": " ".join(sys.argv), "cpu_count": os.cpu_count(),
        "fast_math": render_module.resolve_fast_math(cfg.fast_math, device),  # our kernels' build
    }  # fmt: skip
    if device.is_cuda:
        try:
            listing = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=30).stdout.strip()
            info["nvidia_smi"] = re.sub(r" \(UUID: [^)]*\)", "", listing)  # the cards' models, not their serial numbers
        except (OSError, subprocess.SubprocessError):
            pass
    say(f"# {info['machine']} ({device}), warp {wp.__version__}, gsplat {info['gsplat']}, torch {info['torch']}; median of {cfg.repeats}; "
        f"our kernels {'with fast math' if info['fast_math'] else 'exact'}")
    result = BenchResult(info)
    saved = (lambda: write(result, out)) if out is not None else (lambda: None)
    saved()
    bench_render(cfg, device, say, result.render, saved)
    result.floor = bench_floor(cfg, device, result.render, say)
    saved()
    bench_mpc(cfg, device, say, result.mpc, saved)
    bench_episodes(cfg, device, say, result.episodes, saved)
    saved()
    return result


def markdown(result: BenchResult) -> str:
    """The three tables, Markdown."""
    f = lambda x, spec=".2f": "n/a" if x is None else format(x, spec)  # noqa: E731
    build = {True: ", our kernels with fast math", False: ", our kernels exact"}.get(result.info.get("fast_math"), "")
    lines = [f"Machine: {result.info['machine']} ({result.info['device']}), warp {result.info['warp']}, gsplat {result.info['gsplat']}{build}", ""]
    lines += ["| scene | splats | resolution | views | ours ms | views/s | one call per view ms | ours as a CUDA graph ms | gsplat batched ms | gsplat / ours | gsplat / ours as a graph | gsplat per view ms | mean abs RGB diff |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in result.render:
        ours, gs, graph = r.get("ours_ms"), r.get("gsplat_ms"), r.get("ours_graph_ms")
        lines.append(
            f"| {r['scene']} | {r['splats']} | {r['resolution']} | {r['views']} | {f(ours)} | {f(r.get('ours_views_per_s'), '.0f')} | "
            f"{f(r.get('ours_loop_ms'), '.1f')} | {f(graph)} | {f(gs)} | {f(gs / ours if gs and ours else None)} | {f(gs / graph if gs and graph else None)} | "
            f"{f(r.get('gsplat_loop_ms'), '.1f')} | "
            f"{f(r.get('rgb_mean_abs_diff'), '.4f')} |"
        )
    lods = sorted({k[3:-3] for r in result.render for k in r if k.startswith("lod") and k.endswith("_ms")}, key=float)
    if lods:
        lines += ["", "| scene | resolution | views | LOD px | records | ms | x as given | gsplat / LOD | mean abs RGB diff | PSNR dB (to as given) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in result.render:
            for t in lods:
                ms = r.get(f"lod{t}_ms")
                if ms is None:
                    continue
                ours, gs = r.get("ours_ms"), r.get("gsplat_ms")
                lines.append(
                    f"| {r['scene']} | {r['resolution']} | {r['views']} | {t} | {r[f'lod{t}_records']} | {ms:.2f} | {f(ours / ms if ours else None)} | "
                    f"{f(gs / ms if gs else None)} | {r[f'lod{t}_rgb_mean_abs_diff']:.4f} | {r[f'lod{t}_psnr_db']:.1f} |"
                )
    fl = result.floor
    if fl:
        lines += ["", "| floor: views | splats | bytes | flops | memory ms | arithmetic ms | floor ms | measured ms | measured / floor |",
                  "|---|---|---|---|---|---|---|---|---|",
                  f"| {fl['views']} | {fl['splats']} | {fl['bytes'] / 1e6:.1f} MB | {fl['flops'] / 1e9:.1f} G | {fl['floor_memory_ms']:.3f} | "
                  f"{fl['floor_arithmetic_ms']:.3f} | {fl['floor_ms']:.3f} | {fl['measured_ms']:.2f} | {fl['measured_ms'] / fl['floor_ms']:.1f}x |"]  # fmt: skip
    lines += ["", "| N | K | views | rollout views from | step ms | sample | render + describe | cost | resample |", "|---|---|---|---|---|---|---|---|---|"]
    for r in result.mpc:
        merged = f"merged per {r['prediction_voxel']} m" if r.get("prediction_voxel") else f"LOD {r['prediction_lod']} px" if r.get("prediction_lod") else "splats as given"
        lines.append(
            f"| {r['N']} | {r['K']} | {r['views']} | {merged} | {r['step_ms']:.2f} | {f(r.get('sample_ms'))} | {f(r.get('render_describe_ms'))} | "
            f"{f(r.get('cost_ms'))} | {f(r.get('resample_ms'))} |"
        )
    if result.episodes:
        lines += ["", "| task | outcome | steps | wall s | set-up s | stepping s | ms per step |", "|---|---|---|---|---|---|---|"]
        for r in result.episodes:
            lines.append(
                f"| {r['task']} | {'SUCCESS' if r['success'] else 'FAILURE'} | {r['steps']} | {r['wall_s']:.1f} | {r['setup_s']:.1f} | "
                f"{r['steps_s']:.1f} | {r['step_s_mean'] * 1e3:.0f} |"
            )
    return "\n".join(lines)


def write(result: BenchResult, path: Path) -> None:
    """All figures as JSON, written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(asdict(result), indent=1))
