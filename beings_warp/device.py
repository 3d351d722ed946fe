"""Device selection: the caller names a Warp device, or gets CUDA when present; each kind's defaults."""

from __future__ import annotations

import os
from dataclasses import dataclass

import warp as wp

wp.config.log_level = wp.LOG_WARNING  # no greeting or per-module load lines; warnings still show


def resolve_device(device: str | None = None) -> wp.context.Device:
    """The Warp device for `device` ("cpu", "cuda", "cuda:N", or None/"auto" for CUDA when present)."""
    wp.init()
    if device in (None, "auto"):
        return wp.get_device("cuda" if wp.is_cuda_available() else "cpu")
    if str(device).startswith("cuda") and not wp.is_cuda_available():
        raise ValueError(f"device {device!r}: no CUDA device is available here (use 'cpu')")
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises RuntimeError/ValueError for unknown aliases
        raise ValueError(f"device {device!r}: unknown Warp device ({exc})") from None


@dataclass(frozen=True)
class DeviceDefaults:
    """What runs when the caller does not say, per kind of device: the MPC's N control sequences of horizon K
    and the navigator's rasteriser tile side (pixels). Where a caller gives a value, it is used as given.

    CPU: 32 x 5 (a step in about 0.2 s on 2 cores) and 16 px tiles; CUDA: 64 x 8 and 8 px tiles (faster at the
    64x48 predicted views there). BENCHMARKS.md has the timings behind them."""

    samples: int  # N
    horizon: int  # K
    tile_size: int  # RenderConfig.tile_size of the navigator's renderers

    @classmethod
    def for_device(cls, device: wp.Device | str) -> DeviceDefaults:
        """The defaults of a Warp device, or of one named by its alias ("cpu", "cuda", "cuda:N")."""
        on_cpu = device.is_cpu if isinstance(device, wp.Device) else str(device).startswith("cpu")
        return cls(samples=32, horizon=5, tile_size=16) if on_cpu else cls(samples=64, horizon=8, tile_size=8)


def cpu_thread_count(device: wp.context.Device, requested: int | None = None) -> int:
    """Python threads a CPU batch is split over: `requested`, else the core count (at most 8); 1 on CUDA.

    Warp runs a CPU kernel on one thread but releases the GIL while it runs, so
    kernels launched from several Python threads on disjoint slices use several cores.
    """
    if requested is not None and (not isinstance(requested, int) or requested < 1):
        raise ValueError(f"cpu_threads must be an integer >= 1, got {requested!r}")
    if not device.is_cpu:
        return 1
    return requested if requested is not None else min(os.cpu_count() or 1, 8)


def view_chunks(num_views: int, threads: int) -> list[tuple[int, int]]:
    """[a, b) view ranges, one per thread, at least a few views each (a single range when that is all there is)."""
    n = max(1, min(threads, num_views // 4))
    bounds = [i * num_views // n for i in range(n + 1)]
    return list(zip(bounds[:-1], bounds[1:]))


def run_chunks(pool, job, chunks: list[tuple[int, int]]) -> list:
    """[job(a, b) for each chunk], on `pool` when there is more than one chunk (and a pool)."""
    if pool is None or len(chunks) == 1:
        return [job(a, b) for a, b in chunks]
    return [f.result() for f in [pool.submit(job, a, b) for a, b in chunks]]
