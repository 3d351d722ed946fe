"""Batched tile-based 3DGS rendering: one call renders V views of a scene.

    renderer = Renderer(scene, Camera.from_fov(64, 48, 90), device="cuda")
    out = renderer.render(poses)          # poses (V, 4) or camera-from-world (V, 4, 4)
    rgb, alpha, depth = out.numpy()        # (V, H, W, 3), (V, H, W), (V, H, W)

The kernels (beings_warp.kernels.splat) project every (view, Gaussian) pair,
bin the kept ones into 16x16 tiles, radix-sort (view, tile, depth) keys and
composite front to back; no Python loop runs over views. On a GPU, one host
sync per call reads how many records and tile pairs there are, to size the
sort; on a CPU one serial pass counts and writes them (sized from the last call
of as many views, again at the exact size when that was too small).
Buffers are kept and grown across calls, so a steady batch allocates nothing.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
import warp as wp

from beings_warp.device import cpu_thread_count, resolve_device, run_chunks, view_chunks
from beings_warp.kernels import composite, resample, splat
from beings_warp.render.camera import Camera, as_view_matrices, frustum_limits
from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.lod import level_stack, merge_large


@dataclass(frozen=True)
class RenderConfig:
    """Rasteriser settings. Defaults follow the Inria 3DGS code."""

    near: float = 0.2  # cull Gaussians with camera depth z <= near (Inria 0.2, gsplat 0.01)
    far: float = 1000.0  # and beyond far
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tile_size: int = splat.TILE_SIZE  # tile side in pixels: 16 as 3DGS; 8 composites fewer splats per pixel at low resolution
    # "pixels": one thread per pixel walks its tile's list (any tile size); "shared": the same, the list read in
    # batches gathered into shared memory by the tile's block, each lane projecting the Gaussian it gathers (GPUs,
    # tiles up to 32x32); "tiles": one thread per tile, each splat visiting only the pixels of its box (CPUs);
    # "auto": "tiles" on a CPU, "shared" on a GPU ("pixels" past 32x32 tiles), the fastest of the three on each.
    compositor: str = "auto"
    # Gaussians per chunk: the projection passes (one thread per (view, chunk) on GPUs) skip chunks whose bounding
    # ball is out of view. None picks 64 on CPUs, and on GPUs 4, or 16 with an LOD of 2 px or coarser (the fastest
    # measured on the test field's views; a larger chunk costs write_splats a walk over every member of a drawn chunk).
    chunk_size: int | None = None
    # The most (record, tile) pairs one pass sorts: a batch that needs more is rendered in view sub-batches
    # (the same images). None: as many as half the device's free memory holds (about 72 bytes a pair).
    max_pairs: int | None = None
    # Screen-space level of detail (lod.LevelStack): each cell of side lod_voxel 2^(lod_levels-1) is drawn
    # from the coarsest merge whose voxel projects to at most lod_pixels pixels there; None draws the
    # scene as given. Coarser is faster and further from the full render (tools/lod_quality.py measures both).
    lod_pixels: float | None = None
    lod_voxel: float = 0.06  # v_1, the finest merge's voxel (m)
    lod_levels: int = 3  # merges at v_1, 2 v_1, ..., 2^(L-1) v_1
    # Merge the large translucent splats (lod.merge_large) before anything else, None (the default) leaving them: the
    # splats of opacity below 1/2 are merged per size class and voxel of side rho s (rounded down to a power of 2, s
    # the splat's largest scale, rho this value), keeping their moments and optical depth. Fewer, more opaque layers
    # where a capture's faint large splats overlap hundreds deep (under-trained captures); the merged shapes are
    # rounder and smoother than the pairs they replace, at every distance: on `synthetic.big_splat_room` rho = 0.5
    # halves the splats and composites 2.5x faster (0.028 mean |RGB|, docs/performance.md).
    merge_large: float | None = None
    # Build the binning and blending kernels with fast math (approximate division, sqrt, log, exp; CUDA's
    # --use_fast_math, as gsplat builds its own): None, the default, on GPUs (faster there; the images differ from the
    # exact build's in the last bits), off on CPUs (exact, the same bits on any number of threads).
    fast_math: bool | None = None
    # How the (view, Gaussian) pairs are binned into tiles: "counted" counts them in parallel, scans the counts
    # and writes each pair's keys at its slot (the GPU's way; on a CPU it projects twice); "serial" counts and
    # writes in one pass on one thread (CPUs only: a CPU launch runs on one thread anyway); "auto": serial on a CPU,
    # counted on a GPU. The images are the same either way.
    binning: str = "auto"
    # The fewest top bits of a Gaussian's depth key (`splat.depth_key`) a sort key keeps: Gaussians of one tile whose
    # keys agree in those bits keep their record order. A call whose tile numbers need more than 32 - depth_key_bits
    # bits sorts in segments (or passes) of views that fit 32-bit keys. More bits order near-equal depths more finely
    # but split a call sooner; 16 keeps a depth step of 1.4e-4 t_z at the default near and far.
    depth_key_bits: int = splat.DEPTH_KEY_BITS
    # Early saturation (kernels/composite.py `blend_step`). None, the default: the published stop (a pixel stops before its
    # transmittance T would fall below 1e-4 and drops what is left, as the Inria code and gsplat do). A number tau in
    # (0, 0.5]: a pixel stops at the Gaussian that takes its T below tau, which absorbs the light left (C += T c,
    # depth += T z, alpha 1), in place of the Gaussians behind it. Where many translucent splats overlap (scenes of
    # large splats) each pixel then blends far fewer of them: ln(tau) / ln(1 - alpha) steps at a typical alpha in
    # place of ln(1e-4) / ln(1 - alpha): at tau = 0.05 it composites `synthetic.big_splat_room` 2.6x faster (0.011 mean
    # |RGB|, docs/performance.md). The image moves by at most T |c_k - C_rest| a pixel (T < tau / (1 - alpha_k)).
    saturate_below: float | None = None
    # Supersampling s: render at s times the width and height and average each s x s block of pixels
    # (kernels/resample.py), the image a camera integrates over its pixels' areas (as a larger image resized with
    # INTER_AREA, the way a camera's frames and goal photos reach the descriptor). 1, the default, samples each pixel at
    # its centre, as 3DGS does: at 64x48 its images of fine texture differ from the area-averaged ones (on the room
    # family's goals the VLAD's D between the goal photo and a render at its very pose is 0.04-0.21 at 1, 0.01-0.12 at
    # 2). Costs about s^2 the compositing.
    supersample: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.tile_size, int) or not 4 <= self.tile_size <= 64:
            raise ValueError(f"RenderConfig.tile_size must be an integer in 4..64, got {self.tile_size!r}")
        if not (0.0 < self.near < self.far):
            raise ValueError(f"RenderConfig: need 0 < near < far, got near={self.near}, far={self.far}")
        if self.chunk_size is not None and (not isinstance(self.chunk_size, int) or not 1 <= self.chunk_size <= 4096):
            raise ValueError(f"RenderConfig.chunk_size must be an integer in 1..4096 or None, got {self.chunk_size!r}")
        if self.max_pairs is not None and (not isinstance(self.max_pairs, int) or not 1 <= self.max_pairs <= _MAX_PAIRS // 2):
            raise ValueError(f"RenderConfig.max_pairs must be an integer in 1..{_MAX_PAIRS // 2} or None, got {self.max_pairs!r}")
        if self.lod_pixels is not None and not (isinstance(self.lod_pixels, (int, float)) and 0 < self.lod_pixels < 1e3):
            raise ValueError(f"RenderConfig.lod_pixels must be a number of pixels in (0, 1000) or None, got {self.lod_pixels!r}")
        if not (isinstance(self.lod_voxel, (int, float)) and self.lod_voxel > 0):
            raise ValueError(f"RenderConfig.lod_voxel must be > 0 (m), got {self.lod_voxel!r}")
        if not isinstance(self.lod_levels, int) or not 1 <= self.lod_levels <= 8:
            raise ValueError(f"RenderConfig.lod_levels must be an integer in 1..8, got {self.lod_levels!r}")
        if self.compositor not in COMPOSITORS:
            raise ValueError(f"RenderConfig.compositor must be one of {COMPOSITORS}, got {self.compositor!r}")
        if self.binning not in BINNINGS:
            raise ValueError(f"RenderConfig.binning must be one of {BINNINGS}, got {self.binning!r}")
        if not isinstance(self.depth_key_bits, int) or not 8 <= self.depth_key_bits <= 28:
            raise ValueError(f"RenderConfig.depth_key_bits must be an integer in 8..28, got {self.depth_key_bits!r}")
        if not (self.fast_math is None or isinstance(self.fast_math, bool)):
            raise ValueError(f"RenderConfig.fast_math must be True, False or None (None: on GPUs only), got {self.fast_math!r}")
        if self.merge_large is not None and not (isinstance(self.merge_large, (int, float)) and 0.0 < self.merge_large <= 64.0):
            raise ValueError(f"RenderConfig.merge_large must be None or a voxel-to-splat ratio in (0, 64], got {self.merge_large!r}")
        if self.saturate_below is not None and not (isinstance(self.saturate_below, (int, float)) and 0.0 < self.saturate_below <= 0.5):
            raise ValueError(f"RenderConfig.saturate_below must be None or a transmittance in (0, 0.5], got {self.saturate_below!r}")
        if not isinstance(self.supersample, int) or isinstance(self.supersample, bool) or not 1 <= self.supersample <= 8:
            raise ValueError(f"RenderConfig.supersample must be an integer in 1..8, got {self.supersample!r}")
        if len(self.background) != 3:
            raise ValueError(f"RenderConfig.background must be RGB, got {self.background}")


@dataclass
class RenderResult:
    """Rendered views as device arrays: rgb (V, H, W, 3) in [0, 1], alpha (V, H, W), depth (V, H, W).

    depth is the expected camera depth normalised by alpha (0 where alpha is 0).
    """

    rgb: wp.array
    alpha: wp.array
    depth: wp.array
    num_records: int = 0  # kept (view, Gaussian) pairs (-1 until `check()` when rendered with sync=False)
    num_intersections: int = 0  # (record, tile) pairs sorted (likewise)
    # sync=False renders: per view chunk, the host copy of the device scan's last entry (records, pairs), the reserve
    # it was given, its workspace and its number of views
    pending: list = field(default_factory=list)
    overflowed: bool = False  # after check(): a reserve was too small, the images are incomplete: render again with sync=True

    def check(self) -> bool:
        """Read the record and pair counts of a sync=False render (waiting for the device: its counts come back
        in the render's own copies) and size the renderer's next reserves from them; True when the images are
        complete. Free for sync=True renders. Call it before the next sync=False render of the renderer."""
        if self.pending:
            wp.synchronize_device(self.rgb.device)
            recs = pairs = 0
            for counted, (rec_cap, pair_cap), ws, views in self.pending:
                r, p = (int(x) for x in counted.numpy()[0])
                recs, pairs = recs + r, pairs + p
                self.overflowed |= r > rec_cap or p > pair_cap
                ws.reserve[views] = (r, p)
            self.num_records, self.num_intersections, self.pending = recs, pairs, []
        return not self.overflowed

    def numpy(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb, alpha, depth) as NumPy arrays (copies back from the device)."""
        return self.rgb.numpy(), self.alpha.numpy(), self.depth.numpy()

    def torch(self):
        """(rgb, alpha, depth) as torch tensors sharing the device memory (zero copy)."""
        return wp.to_torch(self.rgb), wp.to_torch(self.alpha), wp.to_torch(self.depth)


class KeyFormat(NamedTuple):
    """The sort keys of a render call whose tile numbers take b bits (`splat.sort_key`: tile << D | depth_q >> (32 - D)):
    uint32 with D = 32 - b where that leaves D >= the config's depth_key_bits (16), sorted from bit 0; else int64 with D = 32,
    sorted from bit min(b, 16). Either way the sort reads the tile and the depth key's top 32 - min(b, 16) bits."""

    dtype: type
    depth_bits: int  # D
    begin_bit: int  # the lowest key bit the sort reads

    @staticmethod
    def for_call(call_tile_bits: int, min_depth_bits: int = splat.DEPTH_KEY_BITS, narrow: bool = True) -> "KeyFormat":
        """The keys of a call of `call_tile_bits` tile bits keeping at least `min_depth_bits` depth bits (uint32 where
        they fit, unless not `narrow`)."""
        if narrow and call_tile_bits <= 32 - min_depth_bits:
            return KeyFormat(wp.uint32, 32 - call_tile_bits, 0)
        return KeyFormat(wp.int64, 32, min(call_tile_bits, 32 - min_depth_bits))


def sort_pairs(keys: wp.array, values: wp.array, count: int, fmt: KeyFormat, tile_bits: int) -> None:
    """Radix-sort the first `count` (key, record) pairs (stable) on key bits [fmt.begin_bit, D + tile_bits), tile_bits
    this pass's."""
    wp.utils.radix_sort_pairs(keys, values, count, begin_bit=fmt.begin_bit, end_bit=fmt.depth_bits + tile_bits)


_WARP_TYPE = {int: wp.int32, float: wp.float32}  # the array dtype Warp makes of a Python scalar type


class _Workspace:
    """Device buffers that grow with demand and are reused across calls."""

    def __init__(self, device) -> None:
        self.device = device
        self.bufs: dict[str, wp.array] = {}
        self.capacity: dict[str, int] = {}
        # (records, pairs) of the last counted render of each batch size, for sync=False renders of that size
        self.reserve: dict[int, tuple[int, int]] = {}
        # a sync=False render's (records, pairs) as counted on the device, copied back without waiting (pinned on GPUs)
        self.counted = wp.zeros(1, dtype=wp.vec2i, device="cpu", pinned=device.is_cuda)
        # a counted render's (records, pairs), copied back while write_splats runs (`Renderer._bin_counted`), and
        # the event after that copy
        self.early = wp.zeros(1, dtype=wp.vec2i, device="cpu", pinned=device.is_cuda)
        self.early_event = wp.Event(device) if device.is_cuda else None
        self._views: dict = {}  # (names, n) -> the buffers' first n elements (`first`), until a reallocation
        self.segments: tuple | None = None  # a segmented call's (segment views, key starts a_s), `Renderer._bin_counted`
        self._segment_buffers: dict = {}

    def segment_buffers(self, n: int) -> tuple[wp.array, wp.array]:
        """n segment starts on the device and their host copy (pinned on a GPU), kept per n."""
        if n not in self._segment_buffers:
            cuda = self.device.is_cuda
            self._segment_buffers[n] = (wp.empty(n, dtype=int, device=self.device), wp.zeros(n, dtype=int, device="cpu", pinned=cuda))
        return self._segment_buffers[n]

    generation = 0  # counts reallocations of any workspace (a captured CUDA graph holds their addresses)

    def ensure(self, group: str, n: int, fields: dict, factor: int = 1, zero: bool = False) -> None:
        """Make the arrays of `group` hold at least n elements (times factor) of their fields' types, growing by 1.25x
        (a field whose type changes, such as the sort keys', is reallocated)."""
        same_types = all(self.bufs[name].dtype == _WARP_TYPE.get(t, t) for name, t in fields.items() if name in self.bufs)
        if self.capacity.get(group, -1) >= n and same_types:
            return
        _Workspace.generation += 1
        self._views.clear()
        n = max(n, min(int(self.capacity.get(group, 0) * 1.25), _MAX_PAIRS // factor))  # grown, within Warp's 2^31 - 1 elements
        alloc = wp.zeros if zero else wp.empty
        for name, dtype in fields.items():
            self.bufs[name] = alloc(max(1, n) * factor, dtype=dtype, device=self.device)
        self.capacity[group] = n

    def first(self, names: tuple[str, ...], n: int) -> tuple:
        """The buffers `names`' first n elements as arrays (views, kept until a buffer is reallocated: a Warp slice
        costs about 10-20 us of Python, a render's launches take about ten)."""
        key = (names, n)
        views = self._views.get(key)
        if views is None:
            if len(self._views) > 64:  # (many batch sizes: a few views each, kept only for the latest ones)
                self._views.clear()
            views = self._views[key] = tuple(self.bufs[name][:n] for name in names)
        return views

    def records(self, fields: int) -> wp.array:
        """The record buffer as the kernels' (fields, R) array (`_records_view`), kept as `first`'s views are."""
        key = ("records", fields)
        view = self._views.get(key)
        if view is None:
            view = self._views[key] = _records_view(self.bufs["records"], fields)
        return view


def _span(array: wp.array, a: int, b: int) -> wp.array:
    """array[a:b] along its first axis; the array itself where that is all of it (no slice's Python)."""
    return array if a == 0 and b == array.shape[0] else array[a:b]


COMPOSITORS = ("auto", "pixels", "shared", "tiles")
BINNINGS = ("auto", "serial", "counted")
_MAX_PAIRS = 2**31 - 1
# the GPU binning's per-(view, chunk) buffers: counts and their scan, shown-member masks, the drawn-pair flags, their scan and list
_PAIR_FIELDS = {"counts": wp.vec2i, "ends": wp.vec2i, "shown": int, "drawn_flags": int, "drawn_ends": int, "drawn": int}
_PAIR_BYTES = sum(wp.types.type_size_in_bytes(t) for t in _PAIR_FIELDS.values())
# Warp's CPU tile kernels share one shared-memory arena per process on x86-64 (a static pointer), so two
# Python threads inside the shared compositor at once corrupt each other's tiles (the allocation counter
# runs past the 256 KiB arena and the process aborts, or images differ): its CPU launches take turns.
_CPU_TILE_KERNEL_LOCK = threading.Lock()
# Threads a block for count_splats and write_splats on a GPU (their registers bound the resident warps: tools/cuda_registers.py)
BINNING_BLOCK_DIM = 256
# The largest tile side the one-thread-a-tile compositor ("tiles", for CPUs) takes on a GPU: its thread keeps the
# tile's state in local memory, which the driver reserves for every thread the card can hold (sm_90: 5,120 bytes a
# thread for 16x16 tiles, 40,960 for 32x32, tools/cuda_registers.py). CPUs take every size RenderConfig allows.
CUDA_TILES_MAX_SIDE = 16


# Limits before allocating: a batch whose estimated bytes pass this share of the memory free on its device (GPU:
# Warp's free_memory; CPU: the host's available memory) is refused before anything is allocated (the rest is left
# for the buffers the estimate leaves out: pairs, sort, kernels, the interpreter).
MEMORY_SHARE = 0.8
# Bytes a rendered view keeps per pixel: rgb (3 floats), alpha and depth (1 float each).
VIEW_BYTES_PER_PIXEL = 5 * 4
# Warp's most elements a device array (the output images of one call must stay within it).
MAX_ARRAY_ELEMENTS = 2**31 - 1
# Requests below this many bytes skip the free-memory query (a render inside a CUDA graph capture makes none).
CHECK_FITS_FROM = 1 << 28


def free_memory(device) -> int | None:
    """Bytes free on `device` (a Warp device or its name): a GPU's free memory (Warp), on a CPU the host's
    available memory (psutil, else /proc/meminfo, else os.sysconf's free pages); None where it cannot be read."""
    dev = device if isinstance(device, wp.Device) else resolve_device(device)
    try:
        if dev.is_cuda:
            return int(dev.free_memory)
    except (AttributeError, RuntimeError):
        return None
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except (ImportError, OSError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def check_fits(what: str, nbytes: int, device, hint: str = "") -> None:
    """Refuse, before allocating, a request of `nbytes` on `device` past MEMORY_SHARE x `free_memory(device)`:
    one ValueError naming `what` (the value that asks for it), the estimate and the limit. Nothing is checked
    below CHECK_FITS_FROM bytes, or where the free memory cannot be read."""
    if nbytes < CHECK_FITS_FROM:
        return
    free = free_memory(device)
    if free is None:
        return
    limit = int(MEMORY_SHARE * free)
    if nbytes > limit:
        dev = device if isinstance(device, wp.Device) else resolve_device(device)
        raise ValueError(f"{what} needs about {nbytes / 2**30:.3g} GiB, more than the {limit / 2**30:.3g} GiB allowed on {dev} "
                         f"({MEMORY_SHARE:.0%} of its {free / 2**30:.3g} GiB free){'; ' + hint if hint else ''}")


def splat_device_bytes(sh_coefficients: int) -> int:
    """Device bytes a Renderer holds per splat: mean, scale, covariance halves (3 floats each), quaternion (4),
    opacity, largest scale, cut-off radius (1 each) and the SH coefficients (3 floats each)."""
    return 4 * (3 * 4 + 4 + 3 + 3 * int(sh_coefficients))


def check_render_size(num_views: int, camera: Camera, device, memory: bool = True) -> None:
    """Refuse a render of `num_views` views through `camera` whose outputs (VIEW_BYTES_PER_PIXEL a pixel) cannot
    fit: past Warp's 2^31 - 1 elements for the rgb array (V H W 3), or (with `memory`) past `check_fits`' share of
    the free memory."""
    pixels = int(num_views) * int(camera.width) * int(camera.height)
    if 3 * pixels > MAX_ARRAY_ELEMENTS:
        raise ValueError(f"a render of {num_views} views of {camera.width}x{camera.height} needs an rgb array of {3 * pixels:,} floats, more than Warp's "
                         f"{MAX_ARRAY_ELEMENTS:,} elements a device array; render fewer views a call, or smaller ones")
    if memory:
        check_fits(f"a render of {num_views} views of {camera.width}x{camera.height}", pixels * VIEW_BYTES_PER_PIXEL, device,
                   "render fewer views a call, or smaller ones")


def resolve_fast_math(fast_math: bool | None, device) -> bool:
    """Whether a renderer with RenderConfig.fast_math = `fast_math` on `device` builds with fast math (None: on GPUs)."""
    return bool(fast_math) if fast_math is not None else bool(device.is_cuda)


def fast_math_kernels() -> tuple:
    """The kernels a fast-math renderer launches as `splat.kernel_build(kernel, fast_math=True)` (the shared and tile
    compositors take it as a build option): the binning passes and the per-pixel compositor."""
    return (splat.chunk_visibility, splat.count_splats, splat.write_splats, splat.bin_splats_serial, composite.composite_pixels)


_BUDGET_CHECK_FROM = 1 << 22  # without RenderConfig.max_pairs, smaller passes (about 300 MB of buffers) skip the free-memory query


def _records_view(buffer: wp.array, fields: int = splat.REC_FIELDS) -> wp.array:
    """The flat record buffer as the kernels' (fields, R) records array (REC_FIELDS, or REC_BLEND without
    the extent rows the per-pixel compositor does not read)."""
    return buffer.reshape((fields, -1))


class _TooManyPairs(Exception):
    """A pass would sort more pairs than the budget: the caller splits the views."""

    def __init__(self, pairs: int) -> None:
        self.pairs = pairs


class _StageClock:
    """Adds synchronised stage times to a dict; does nothing (no syncs) without one."""

    def __init__(self, device, timings: dict[str, float] | None) -> None:
        self.device, self.timings = device, timings
        if timings is not None:
            wp.synchronize_device(device)
            self.t = time.perf_counter()

    def lap(self, stage: str) -> None:
        if self.timings is None:
            return
        wp.synchronize_device(self.device)
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - self.t
        self.t = now


def morton_order(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """Indices that sort points (G, 3) along a Z-order curve of their bounding box (2^bits cells a side)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / np.maximum(hi - lo, 1e-12) * (2**bits - 1)).astype(np.uint64)
    code = np.zeros(len(points), dtype=np.uint64)
    for bit in range(bits):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.argsort(code, kind="stable")


def chunk_starts(group: np.ndarray, chunk: int) -> np.ndarray:
    """Start indices (and the end) of chunks of at most `chunk` consecutive items, none spanning two groups
    (group: one label per item, equal labels consecutive)."""
    g = len(group)
    if g == 0:
        return np.zeros(2, np.int32)  # one empty chunk
    new_group = np.r_[True, group[1:] != group[:-1]]
    first = np.flatnonzero(new_group)
    pos = np.arange(g) - np.repeat(first, np.diff(np.r_[first, g]))  # index within its group
    return np.r_[np.flatnonzero(pos % chunk == 0), g].astype(np.int32)


def chunk_bounds(means: np.ndarray, s_max: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per chunk [starts[c], starts[c + 1]): the centre and radius of a ball holding its means, and its largest scale."""
    if len(means) == 0:
        return np.zeros((1, 3), np.float32), np.full(1, -1.0, np.float32), np.zeros(1, np.float32)  # a ball nothing sees
    m = means.astype(np.float64)
    first = starts[:-1]
    centre = 0.5 * (np.minimum.reduceat(m, first) + np.maximum.reduceat(m, first))
    owner = np.repeat(np.arange(len(first)), np.diff(starts))
    radius = np.maximum.reduceat(np.linalg.norm(m - centre[owner], axis=1), first)
    s = np.maximum.reduceat(s_max, first)
    return centre.astype(np.float32), (radius * (1 + 1e-6) + 1e-6).astype(np.float32), s.astype(np.float32)


def chunk_layout(means: np.ndarray, level: np.ndarray, cell: float | None, chunk: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(order, chunk starts, each chunk's cell centre) for Gaussians with these means and LOD levels: sorted
    by level, then cell of side `cell` (cells in Morton order), then along a Morton curve, so chunks are
    compact and none spans two levels or cells. cell None: one level, no cells (centres 0)."""
    rank = np.empty(len(means), np.int64)
    rank[morton_order(means)] = np.arange(len(means))
    if cell is None:
        return np.argsort(rank), chunk_starts(np.zeros(len(means), np.int8), chunk), None
    ijk = np.floor(means / cell).astype(np.int64)
    lo, span = ijk.min(axis=0), np.ptp(ijk, axis=0) + 1
    key = ((ijk[:, 0] - lo[0]) * span[1] + (ijk[:, 1] - lo[1])) * span[2] + (ijk[:, 2] - lo[2])  # one integer per cell
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    cells, inverse = ijk[first], inverse.reshape(-1)
    cell_rank = np.empty(len(cells), np.int64)
    cell_rank[morton_order(cells.astype(np.float64))] = np.arange(len(cells))
    order = np.lexsort((rank, cell_rank[inverse], level))
    group = level[order].astype(np.int64) * len(cells) + cell_rank[inverse[order]]
    starts = chunk_starts(group, chunk)
    centres = ((cells[inverse[order[starts[:-1]]]] + 0.5) * cell).astype(np.float32)
    return order, starts, centres


class Renderer:
    """Renders a GaussianScene through a pinhole Camera on one Warp device."""

    def __init__(
        self,
        scene: GaussianScene,
        camera: Camera,
        device: str | None = None,
        config: RenderConfig = RenderConfig(),
        cpu_threads: int | None = None,
    ) -> None:
        self.scene = scene
        self.camera = camera  # the images' camera; `raster`, s times its size, is the one the splats are drawn through
        self.raster = camera.scaled(camera.width * config.supersample, camera.height * config.supersample) if config.supersample > 1 else camera
        self.config = config
        self.device = resolve_device(device)
        d = self.device
        coarse_lod = config.lod_pixels is not None and config.lod_pixels >= 2.0
        self.chunk_size = config.chunk_size or (64 if d.is_cpu else 16 if coarse_lod else 4)
        drawn = scene  # what is drawn: the scene, its large translucent splats merged where asked
        if config.merge_large is not None and scene.num_gaussians > 0:
            drawn = merge_large(scene, float(config.merge_large))
        if config.lod_pixels is not None and scene.num_gaussians > 0:  # every level's Gaussians, each cell drawn at one level per view
            self.levels = level_stack(drawn, config.lod_voxel, config.lod_levels)
            parts, cell = self.levels.levels, self.levels.cell
            bands = self.levels.distance_bands(config.lod_pixels, max(camera.fx, camera.fy))
        else:
            self.levels, parts, cell, bands = None, (drawn,), None, np.array([[-1.0, np.inf]])
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        level = np.repeat(np.arange(len(parts), dtype=np.int32), [p.num_gaussians for p in parts])
        # chunks of consecutive Gaussians are then compact in space (and of one level and cell)
        all_means = cat("means")
        order, starts, cells = chunk_layout(all_means, level, cell, self.chunk_size)
        means = np.ascontiguousarray(all_means[order])
        scales_np = cat("scales")[order]
        check_fits(f"a renderer of {len(means):,} splats", len(means) * splat_device_bytes(scene.sh.shape[1]), d, "draw fewer splats (a coarser spacing, a merge)")
        self._means = wp.array(means, dtype=wp.vec3, device=d)
        quats = wp.array(cat("quats")[order], dtype=wp.vec4, device=d)
        scales = wp.array(scales_np, dtype=wp.vec3, device=d)
        self._opacities = wp.array(cat("opacities")[order], dtype=float, device=d)
        self._sh = wp.array(cat("sh")[order], dtype=wp.vec3, device=d)
        n = len(means)
        self.num_splats = n  # of every level
        self._cov_a = wp.empty(n, dtype=wp.vec3, device=d)
        self._cov_b = wp.empty(n, dtype=wp.vec3, device=d)
        self._s_max = wp.empty(n, dtype=float, device=d)
        self._r2 = wp.empty(n, dtype=float, device=d)
        if n > 0:
            wp.launch(splat.gaussian_covariances, dim=n, inputs=[quats, scales, self._opacities], outputs=[self._cov_a, self._cov_b, self._s_max, self._r2],
                      device=d)
        centre, radius, s_max = chunk_bounds(means, np.abs(scales_np).max(axis=1), starts)
        self._chunk_start = wp.array(starts, dtype=int, device=d)
        self._chunk_centre = wp.array(centre, dtype=wp.vec3, device=d)
        self._chunk_radius = wp.array(radius, dtype=float, device=d)
        self._chunk_s_max = wp.array(s_max, dtype=float, device=d)
        chunk_level = level[order][starts[:-1]] if n else np.zeros(1, np.int32)
        self._chunk_cell = wp.array(cells if cells is not None else np.zeros((len(centre), 3), np.float32), dtype=wp.vec3, device=d)
        range2 = np.where(bands < 0, -1.0, np.minimum(bands**2, 3.0e38))[chunk_level]  # squared, inf -> float32 max
        self._chunk_range2 = wp.array(range2.astype(np.float32), dtype=wp.vec2, device=d)
        self._splats = splat.Splats()  # what the binning kernels read
        for name in ("means", "cov_a", "cov_b", "s_max", "opacities", "r2", "sh", "chunk_start", "chunk_centre", "chunk_radius", "chunk_s_max",
                     "chunk_cell", "chunk_range2"):
            setattr(self._splats, name, getattr(self, "_" + name))
        self._splats.sh_degree = int(scene.sh_degree)
        self._optics = splat.Optics()
        raster = self.raster
        for name in ("fx", "fy", "cx", "cy"):
            setattr(self._optics, name, float(getattr(raster, name)))
        self._optics.width, self._optics.height = int(raster.width), int(raster.height)
        self._optics.near, self._optics.far = float(config.near), float(config.far)
        self._optics.tile = int(config.tile_size)
        self._optics.lim = wp.vec4(*frustum_limits(raster))
        self.tiles_x = (raster.width + config.tile_size - 1) // config.tile_size
        self.tiles_y = (raster.height + config.tile_size - 1) // config.tile_size
        # On "cpu" the views are split over `cpu_threads` Python threads (see cpu_thread_count).
        self.cpu_threads = cpu_thread_count(d, cpu_threads)
        fits_a_block = config.tile_size <= 32  # the shared compositor runs a tile's pixels as one block (<= 1024 threads)
        self.compositor = config.compositor if config.compositor != "auto" else ("tiles" if d.is_cpu else "shared" if fits_a_block else "pixels")
        if self.compositor == "shared" and not fits_a_block:
            raise ValueError(f"RenderConfig.compositor 'shared' needs tiles of at most 32x32 pixels (one block of threads), got tile_size {config.tile_size}")
        if self.compositor == "tiles" and d.is_cuda and config.tile_size > CUDA_TILES_MAX_SIDE:
            raise ValueError(f"RenderConfig.compositor 'tiles' on {d} needs tiles of at most {CUDA_TILES_MAX_SIDE}x{CUDA_TILES_MAX_SIDE} pixels (a thread holds "
                             f"its tile in local memory, which the driver reserves for every resident thread), got tile_size {config.tile_size}; "
                             "'shared' or 'pixels' take larger tiles")
        # floats a record: the per-pixel compositor never reads the extent's two rows (the tile one culls with them); the
        # shared one reads no records (its sort values are Gaussians, which it projects as it gathers them)
        self.record_fields = int(splat.REC_BLEND) if self.compositor == "pixels" else splat.REC_FIELDS
        self.gathers = self.compositor == "shared"
        self.binning = config.binning if config.binning != "auto" else ("serial" if d.is_cpu else "counted")
        if self.binning == "serial" and d.is_cuda:
            raise ValueError(f"RenderConfig.binning 'serial' runs on CPUs only (one thread), got device {d}; 'counted' bins on a GPU")
        self.fast_math = resolve_fast_math(config.fast_math, d)
        if self.fast_math:  # built and loaded here, not in the CPU threads a render runs in (two threads building one
            # kernel at once can leave it without Warp's launch metadata)
            unused = {splat.bin_splats_serial} if self.binning == "counted" else set()
            unused |= {composite.composite_pixels} if self.compositor != "pixels" else set()
            for kernel in (k for k in fast_math_kernels() if k not in unused):
                wp.load_module(self._kernel(kernel).module, device=d, block_dim=BINNING_BLOCK_DIM if kernel in (splat.count_splats, splat.write_splats) else None)
        # the tile-sized compositors' builds, made here too, not in those threads
        pixels = config.tile_size**2
        sat = config.saturate_below
        self._shared_kernel = composite.composite_shared(pixels, fast_math=self.fast_math, saturate_below=sat) if self.compositor == "shared" else None
        self._tiles_kernel = composite.composite_tiles(pixels, fast_math=self.fast_math, saturate_below=sat) if self.compositor == "tiles" else None
        t_stop, absorb = composite.stop_rule(sat)
        self._stop_rule = [float(t_stop), int(absorb)]  # the per-pixel compositor's arguments
        self._workspaces = [_Workspace(d) for _ in range(self.cpu_threads)]
        self.headroom = 1.25  # sync=False renders reserve this many times the last counted records and pairs
        self._pool = ThreadPoolExecutor(self.cpu_threads) if self.cpu_threads > 1 else None

    def buffers_generation(self) -> int:
        """Changes whenever a renderer's work buffers are reallocated (graphs captured before then are stale)."""
        return _Workspace.generation

    @property
    def tiles_per_view(self) -> int:
        return self.tiles_x * self.tiles_y

    def view_matrices(self, poses) -> wp.array:
        """Poses (V, 4) or camera-from-world (V, 4, 4) -> device array of mat44."""
        if isinstance(poses, wp.array) and poses.dtype == wp.mat44:
            return poses
        mats = as_view_matrices(poses)
        return wp.array(mats.astype(np.float32), dtype=wp.mat44, device=self.device)

    def render(self, poses, timings: dict[str, float] | None = None, sync: bool = True) -> RenderResult:
        """Render every pose in one batch. poses: (4,), (V, 4) as (x, y, z, yaw), or (V, 4, 4) camera-from-world.

        With a `timings` dict, the device is synchronised after each stage and
        the seconds of project / bin / sort / composite are added to it (for
        profiling; it slows the call).

        sync=False skips the one host sync (reading the record and pair counts
        to size the sort): the buffers are sized `headroom` x the counts of the
        last counted call with as many views (so batches of other sizes in
        between do not disturb it), the sort runs over that many keys (the unused ones
        padded into the spare tile), and the call enqueues everything without
        waiting, so it can be captured in a CUDA graph. The caller then reads
        `result.check()` when it syncs anyway; if False, a reserve was too
        small and the views must be rendered again with sync=True. The first
        call of each batch size always counts.
        """
        clock = _StageClock(self.device, timings)
        viewmats = self.view_matrices(poses)
        num_views = viewmats.shape[0]
        cam, d = self.raster, self.device
        h, w = cam.height, cam.width
        check_render_size(num_views, cam, d, memory=not (d.is_cuda and d.is_capturing))  # no memory query inside a graph capture
        rgb = wp.empty((num_views, h, w, 3), dtype=float, device=d)
        alpha = wp.empty((num_views, h, w), dtype=float, device=d)
        depth = wp.empty((num_views, h, w), dtype=float, device=d)
        if num_views == 0:
            return self._downsampled(RenderResult(rgb, alpha, depth))

        chunks = view_chunks(num_views, self.cpu_threads if timings is None else 1)
        workspace = {a: self._workspaces[i] for i, (a, _) in enumerate(chunks)}
        counts = run_chunks(
            self._pool, lambda a, b: self._render_span(_span(viewmats, a, b), workspace[a], _span(rgb, a, b), _span(alpha, a, b), _span(depth, a, b), clock, sync,
                                          num_views),
            chunks,
        )
        pending = [c[2] for c in counts if c[2] is not None]
        if pending:
            return self._downsampled(RenderResult(rgb, alpha, depth, -1, -1, pending))
        num_records, num_pairs = (sum(c[k] for c in counts) for k in range(2))
        return self._downsampled(RenderResult(rgb, alpha, depth, num_records, num_pairs))

    def _downsampled(self, result: RenderResult) -> RenderResult:
        """The raster's images averaged over s x s blocks into the camera's (`resample.box_downsample`); as drawn at s = 1."""
        s = self.config.supersample
        if s == 1:
            return result
        v, h, w = result.alpha.shape[0], self.camera.height, self.camera.width
        rgb = wp.empty((v, h, w, 3), dtype=float, device=self.device)
        alpha = wp.empty((v, h, w), dtype=float, device=self.device)
        depth = wp.empty((v, h, w), dtype=float, device=self.device)
        if v > 0:
            wp.launch(resample.box_downsample, dim=(v, h, w), inputs=[result.rgb, result.alpha, result.depth, s], outputs=[rgb, alpha, depth], device=self.device)
        return replace(result, rgb=rgb, alpha=alpha, depth=depth)

    def _free_bytes(self) -> int | None:
        """The device's free memory (bytes; None where it cannot be read)."""
        try:
            if self.device.is_cuda:
                return int(self.device.free_memory)
            return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            return None

    def pair_budget(self) -> int:
        """The most (record, tile) pairs one pass may sort: RenderConfig.max_pairs, else what half the device's free
        memory holds at about 72 bytes a pair (double-buffered key and value, and the record)."""
        if self.config.max_pairs is not None:
            return self.config.max_pairs
        free = self._free_bytes()
        return _MAX_PAIRS // 2 if not free else int(min(_MAX_PAIRS // 2, max(1 << 20, free // 2 // 72)))

    def _views_per_pass(self, n: int, ws: "_Workspace") -> int:
        """The most of n views one pass takes: (view, Gaussian) pairs (every LOD level's) under 2^31, and with counted binning the per-(view, chunk)
        buffers of `_PAIR_FIELDS` (32 bytes a pair) within half the free memory plus what this workspace holds for them
        (asked only past 256 MB: 2,048 views of a 1M-splat scene need 4.1 GB)."""
        per = max(1, min(n, _MAX_PAIRS // max(1, self.num_splats)))
        bytes_per_view = _PAIR_BYTES * self._chunk_centre.shape[0]
        if self.binning == "counted" and per * bytes_per_view > _BUDGET_CHECK_FROM * 64:
            free = self._free_bytes()
            if free:
                held = _PAIR_BYTES * max(0, ws.capacity.get("pairs", 0))
                per = max(1, min(per, (free // 2 + held) // bytes_per_view))
        return per

    def _render_span(self, viewmats: wp.array, ws: "_Workspace", rgb, alpha, depth, clock, sync: bool, call_views: int) -> tuple:
        """_render_views over `viewmats`, in consecutive view sub-batches (counted) when one pass would exceed
        2^31 (view, Gaussian) pairs, the pair budget or the memory for its counts; (records, pairs, pending)."""
        n = viewmats.shape[0]
        per = self._views_per_pass(n, ws)
        narrow = self._narrow_pass_views(call_views)
        if narrow and narrow < n and per == n and sync and self.binning == "counted":
            try:  # one pass, its keys sorted in segments that fit uint32 keys (serial binning and sync-free calls take passes)
                return self._render_views(viewmats, ws, rgb, alpha, depth, clock, sync, call_views, segment_views=narrow)
            except _TooManyPairs:
                per = max(1, n // 2)
        per = min(per, narrow or per)
        if per == n:
            try:
                return self._render_views(viewmats, ws, rgb, alpha, depth, clock, sync, call_views)
            except _TooManyPairs:
                per = max(1, n // 2)
        records = pairs = 0
        a = 0
        while a < n:
            b = min(n, a + per)
            try:
                r, p, _ = self._render_views(viewmats[a:b], ws, rgb[a:b], alpha[a:b], depth[a:b], clock, True, call_views)
            except _TooManyPairs as exc:
                if b - a == 1:
                    raise ValueError(f"one view needs {exc.pairs} tile intersections, more than RenderConfig.max_pairs allows") from None
                per = max(1, (b - a) // 2)
                continue
            records, pairs, a = records + r, pairs + p, b
        return records, pairs, None

    def _reserved(self, counts: tuple[int, int]) -> tuple[int, int]:
        """Buffer sizes (records, pairs) for a pass sized from an earlier one's counts: headroom x, within the array limits."""
        records, pairs = counts
        return min(int(records * self.headroom) + 64, _MAX_PAIRS // self.record_fields), min(int(pairs * self.headroom) + 64, _MAX_PAIRS // 2)

    def _check_sizes(self, num_records: int, num_pairs: int, gather: bool = False) -> None:
        """Raise _TooManyPairs (the caller splits the views) past RenderConfig.max_pairs or, without it, the memory
        budget (asked only for large passes), or where a buffer would pass 2^31 - 1 elements (Warp's array limit:
        the records' record_fields floats each, unless gather (no records), the sort's double buffer), or the int32
        scan overflowed (negative)."""
        cfg = self.config
        over = num_pairs > cfg.max_pairs if cfg.max_pairs is not None else num_pairs > _BUDGET_CHECK_FROM and num_pairs > self.pair_budget()
        too_big = num_pairs > _MAX_PAIRS // 2 or (not gather and num_records > _MAX_PAIRS // self.record_fields)
        if num_pairs < 0 or num_records < 0 or too_big or over:
            raise _TooManyPairs(num_pairs)

    def _bin_serial(self, viewmats: wp.array, ws: "_Workspace", clock, keys: KeyFormat, gather: bool = False) -> tuple[int, int]:
        """CPUs: records and sort keys in one serial pass (`bin_splats_serial`), its buffers sized from the last call
        with as many views (x headroom); a pass that finds them too small runs again at the exact size (the
        first call of a batch size: a pass that only counts, then one that writes). gather: keys whose values are
        Gaussians, no records (the shared compositor's). (records, pairs)."""
        num_views, d = viewmats.shape[0], self.device
        ws.ensure("totals", 2, {"totals": wp.int64})
        totals = ws.bufs["totals"]
        rec_cap = pair_cap = 0  # unknown: the first pass only counts
        if num_views in ws.reserve:
            rec_cap, pair_cap = self._reserved(ws.reserve[num_views])
        while True:
            ws.ensure("records", 1 if gather else rec_cap, {"records": float}, factor=self.record_fields)
            ws.ensure("keys", pair_cap, {"keys": keys.dtype, "values": int}, factor=2)  # radix sort double buffer
            b = ws.bufs
            wp.launch(
                self._kernel(splat.bin_splats_serial),
                dim=1,
                inputs=[self._splats, viewmats, self._optics, self.tiles_x, self.tiles_per_view, rec_cap, pair_cap, keys.depth_bits, int(gather)],
                outputs=[_records_view(b["records"], self.record_fields), b["keys"], b["values"], totals],
                device=d,
            )
            num_records, num_pairs = (int(x) for x in totals.numpy())
            self._check_sizes(num_records, num_pairs, gather)
            if (gather or num_records <= rec_cap) and num_pairs <= pair_cap:
                break
            rec_cap, pair_cap = num_records, num_pairs
        ws.reserve[num_views] = (num_records, num_pairs)
        clock.lap("project+bin")
        return num_records, num_pairs

    def _kernel(self, kernel):
        """`kernel` as this renderer launches it: built with fast math where `self.fast_math` (`splat.kernel_build`)."""
        return splat.kernel_build(kernel, fast_math=True) if self.fast_math else kernel

    def _key_format(self, call_views: int) -> KeyFormat:
        """The sort keys of a render call of call_views views: uint32 where its tile numbers fit them or it renders in
        segments or passes that fit them (`_narrow_pass_views`), int64 where one view's tiles alone do not."""
        min_bits = self.config.depth_key_bits
        if self._narrow_pass_views(call_views):
            return KeyFormat.for_call(32 - min_bits, min_bits)
        return KeyFormat.for_call(max(1, int(call_views * self.tiles_per_view).bit_length()), min_bits)

    def _narrow_pass_views(self, call_views: int) -> int:
        """The most views a segment or pass of a call of call_views views may take so that its tile numbers and the
        spare tile fit 32 - depth_key_bits bits, where the call's would not (0: no such split)."""
        limit = (1 << (32 - self.config.depth_key_bits)) - 1  # tile numbers 0 .. limit, the spare tile's among them
        if call_views * self.tiles_per_view <= limit:
            return 0
        return limit // self.tiles_per_view  # 0 where one view's tiles alone pass the limit: int64 keys then

    def _bin_counted(self, viewmats: wp.array, ws: "_Workspace", clock, sync: bool, keys: KeyFormat, gather: bool = False,
                     segment_views: int = 0) -> tuple:
        """Records and sort keys in two parallel passes (GPUs): the drawn (view, chunk) pairs packed in order
        (`chunk_visibility`, a scan, `compact_drawn`), `count_splats` over them, a scan, one host
        sync to size the buffers (none for sync=False: sized from the reserve), `write_splats` at the scanned
        slots (gather: keys only, their values Gaussians). A counted call of a batch size seen before launches
        write_splats sized from the reserve first and reads the counts while it runs (the device busy while the host waits).
        (records, pairs, pairs to sort, pending) with records = pairs = -1 and pending set for sync=False.
        segment_views > 0 (counted calls only): the keys of views [s S, s S + S) (S = segment_views) number their tiles
        from the segment's first and fill [2 a_s, 2 a_s + 2 n_s) of the key buffers (n_s keys and the sort's scratch);
        the counts are read with every a_s (`segment_starts`), kept as `ws.segments` for `_render_views`."""
        num_views = viewmats.shape[0]
        d = self.device
        num_chunks = self._chunk_centre.shape[0]
        num_tiles = num_views * self.tiles_per_view
        ws.ensure("pairs", num_views * num_chunks, _PAIR_FIELDS)
        b = ws.bufs
        n = num_views * num_chunks
        counts, ends, shown, flags, drawn_ends, drawn = ws.first(("counts", "ends", "shown", "drawn_flags", "drawn_ends", "drawn"), n)
        # the drawn (view, chunk) pairs packed in order, counted, scanned: no host sync, threads past the last pair stop at once
        wp.launch(self._kernel(splat.chunk_visibility), dim=(num_views, num_chunks), inputs=[self._splats, viewmats, self._optics], outputs=[flags], device=d)
        wp.utils.array_scan(flags, drawn_ends, inclusive=True)
        wp.launch(splat.compact_drawn, dim=n, inputs=[flags, drawn_ends], outputs=[drawn], device=d)
        wp.launch(self._kernel(splat.count_splats), dim=n, inputs=[self._splats, viewmats, self._optics, drawn, drawn_ends], outputs=[counts, shown], device=d,
                  block_dim=BINNING_BLOCK_DIM)
        wp.utils.array_scan(counts, ends, inclusive=True)
        pending = None
        ws.segments = host_starts = None
        if segment_views:  # (counted calls only) each segment's key offset a_s, copied back with the counts
            dev_starts, host_starts = ws.segment_buffers(-(-num_views // segment_views) + 1)
            wp.launch(splat.segment_starts, dim=dev_starts.shape[0], inputs=[drawn_ends, ends, num_views, num_chunks, segment_views], outputs=[dev_starts], device=d)
        early = sync and num_views in ws.reserve  # write_splats first, sized from the reserve
        if early or segment_views:  # the counts (and starts) copied back without waiting: write_splats' slots come from the device's scan
            wp.copy(ws.early, ends, src_offset=ends.shape[0] - 1, count=1)  # (pinned on a GPU: no wait here)
            if host_starts is not None:
                wp.copy(host_starts, dev_starts)
            if ws.early_event is not None:
                d.stream.record_event(ws.early_event)  # (the stream the copy and the launches use)
        if early:
            rec_cap, pair_cap = self._reserved(ws.reserve[num_views])
            num_records = num_pairs = -1
        elif segment_views:  # no reserve yet: wait for the counts
            if ws.early_event is not None:
                wp.synchronize_event(ws.early_event)
            num_records, num_pairs = self._counted(None, ws, num_views, gather)
            rec_cap, pair_cap = num_records, num_pairs
        elif sync or num_views not in ws.reserve:
            num_records, num_pairs = self._counted(ends, ws, num_views, gather)  # the one host sync: sizes the sort
            rec_cap, pair_cap = num_records, num_pairs
        else:  # sized from the last counted call of this many views; check() reads whether that sufficed
            rec_cap, pair_cap = self._reserved(ws.reserve[num_views])
            num_records, num_pairs = -1, -1
            wp.copy(ws.counted, ends, src_offset=ends.shape[0] - 1, count=1)  # read back by check(), no wait here
            pending = (ws.counted, (rec_cap, pair_cap), ws, num_views)
        clock.lap("project")
        binned = (drawn, drawn_ends, counts, shown, ends)
        write = lambda rec_cap, pair_cap: self._write_splats(viewmats, ws, binned, rec_cap, pair_cap, keys, gather, segment_views)  # noqa: E731
        b = write(rec_cap, pair_cap)
        if early:  # the counts, read while write_splats runs; the sort takes exactly the counted pairs
            if ws.early_event is not None:
                wp.synchronize_event(ws.early_event)
            num_records, num_pairs = self._counted(None, ws, num_views, gather)
            short = num_pairs > pair_cap or (not gather and num_records > rec_cap)
            pair_cap = num_pairs
            if short:  # the reserve was too small: write again at the counted size
                b = write(num_records, num_pairs)
        if host_starts is not None:  # (read after the event: the sorts need them)
            ws.segments = (segment_views, [int(a) for a in host_starts.numpy()])
        if pending is not None and pair_cap > 0:  # keys past the device's count go to the spare tile, sorted last
            wp.launch(splat.pad_keys, dim=pair_cap, inputs=[ends, num_tiles, keys.depth_bits], outputs=[b["keys"], b["values"]], device=d)
        if pair_cap > 0:
            clock.lap("bin")
        return num_records, num_pairs, pair_cap, pending

    def _counted(self, ends: wp.array | None, ws: "_Workspace", num_views: int, gather: bool) -> tuple[int, int]:
        """The scan's last entry (records, pairs): read from `ends` (a host sync), or with ends None from the copy
        `ws.early` already holds; checked (negative: the int32 scan overflowed; without max_pairs, free memory is
        asked only for large batches) and kept as the reserve of renders of num_views views."""
        counted = ws.early.numpy()[0] if ends is None else ends[-1:].numpy()[0]
        num_records, num_pairs = int(counted[0]), int(counted[1])
        self._check_sizes(num_records, num_pairs, gather)
        ws.reserve[num_views] = (num_records, num_pairs)
        return num_records, num_pairs

    def _write_splats(self, viewmats: wp.array, ws: "_Workspace", binned: tuple, rec_cap: int, pair_cap: int, keys: KeyFormat, gather: bool,
                      segment_views: int = 0) -> dict:
        """Launch write_splats over the (view, chunk) pairs `binned` (drawn, drawn_ends, counts, shown, ends) into
        buffers of at least rec_cap records (one where gather: none is written) and pair_cap keys (segment_views:
        their segments' keys, `_bin_counted`); the workspace's buffers."""
        if gather:  # no records: none is limited
            rec_cap = _MAX_PAIRS
        ws.ensure("records", 1 if gather else rec_cap, {"records": float}, factor=self.record_fields)
        ws.ensure("keys", pair_cap, {"keys": keys.dtype, "values": int}, factor=2)  # radix sort double buffer
        b = ws.bufs
        if pair_cap > 0:
            wp.launch(self._kernel(splat.write_splats), dim=binned[0].shape[0],
                      inputs=[self._splats, viewmats, self._optics, self.tiles_x, self.tiles_per_view, *binned, rec_cap, pair_cap, keys.depth_bits, int(gather),
                              segment_views],
                      outputs=[ws.records(self.record_fields), b["keys"], b["values"]], device=self.device, block_dim=BINNING_BLOCK_DIM)
        return b

    def _render_views(self, viewmats: wp.array, ws: "_Workspace", rgb, alpha, depth, clock, sync: bool = True, call_views: int | None = None,
                      segment_views: int = 0) -> tuple:
        """Project, bin, sort and composite `viewmats` into the given output arrays; (records, pairs, None), or for
        a sync=False call (-1, -1, (the device's last scan entry, the reserve used, ws)). call_views: the views of
        the render() call this pass is part of (default: this pass's), which set the sort's depth bits.
        segment_views > 0 (counted): its keys sorted in segments of that many views, each with uint32 keys of its
        own tiles, then composited in one launch (`_bin_counted`)."""
        num_views = viewmats.shape[0]
        cfg, d = self.config, self.device
        num_tiles = num_views * self.tiles_per_view
        ws.ensure("tiles", num_tiles + 1, {"tile_start": int, "tile_end": int})  # + the spare tile write_splats may use
        # the tile and the depth key's top 32 - b bits, b the tile bits of the whole call (at most 16): however
        # the call is split (CPU threads, memory, array limits) a view's image is the same (ties keep record order)
        keys = self._key_format(call_views or num_views)
        pixels = cfg.tile_size * cfg.tile_size
        shared, gather = self._shared_kernel, self.gathers  # a gathering compositor's keys' values are Gaussians: no records
        if self.binning == "serial" and sync and not segment_views:
            num_records, num_pairs = self._bin_serial(viewmats, ws, clock, keys, gather)
            pair_cap, pending = num_pairs, None
        else:
            num_records, num_pairs, pair_cap, pending = self._bin_counted(viewmats, ws, clock, sync, keys, gather, segment_views)
        b = ws.bufs
        records = ws.records(self.record_fields)
        b["tile_start"].zero_()
        b["tile_end"].zero_()
        if segment_views and pair_cap > 0:  # each segment's keys and scratch in [2 a_s, 2 a_{s+1}): sorted, ranged
            tpv = self.tiles_per_view
            starts = ws.segments[1]
            for s, (a, a_next) in enumerate(zip(starts[:-1], starts[1:])):
                n_s = a_next - a
                if n_s > 0:
                    sort_pairs(b["keys"][2 * a : 2 * a_next], b["values"][2 * a : 2 * a_next], n_s, keys, max(1, int(segment_views * tpv).bit_length()))
            clock.lap("sort")
            for s, (a, a_next) in enumerate(zip(starts[:-1], starts[1:])):
                if a_next > a:
                    seg_tiles = segment_views * tpv  # (the last segment's own tiles are fewer; its spare, write_splats', is this)
                    wp.launch(splat.tile_ranges, dim=a_next - a, inputs=[b["keys"], 2 * a, a_next - a, keys.depth_bits, s * segment_views * tpv, seg_tiles, num_tiles],
                              outputs=[b["tile_start"], b["tile_end"]], device=d)
        elif pair_cap > 0:
            sort_pairs(b["keys"], b["values"], pair_cap, keys, max(1, int(num_tiles).bit_length()))  # the spare tile num_tiles included
            clock.lap("sort")
            wp.launch(
                splat.tile_ranges,
                dim=pair_cap,
                inputs=[b["keys"], 0, pair_cap, keys.depth_bits, 0, num_tiles, num_tiles],
                outputs=[b["tile_start"], b["tile_end"]],
                device=d,
            )
        args = [b["values"], b["tile_start"], b["tile_end"], records, self.tiles_x, self.tiles_per_view, cfg.tile_size, wp.vec3(*cfg.background)]
        out = [rgb, alpha, depth]
        if self.compositor == "tiles":
            wp.launch(self._tiles_kernel, dim=(num_views, self.tiles_y, self.tiles_x), inputs=args, outputs=out, device=d)
        elif self.compositor == "shared":
            threads = shared.shared_threads  # a tile's block: a lane a pixel
            args[3:4] = [self._splats, viewmats, self._optics]  # (no records: what it projects the Gaussians it gathers from)
            with _CPU_TILE_KERNEL_LOCK if d.is_cpu else contextlib.nullcontext():
                wp.launch(shared, dim=(num_tiles, threads), inputs=args, outputs=out, block_dim=threads, device=d)
        else:
            wp.launch(self._kernel(composite.composite_pixels), dim=(num_tiles, pixels), inputs=[*args, *self._stop_rule], outputs=out, device=d)
        clock.lap("composite")
        return num_records, num_pairs, pending

