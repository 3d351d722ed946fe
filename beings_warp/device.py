"""Device selection: the caller names a Warp device, or gets CUDA when present."""

from __future__ import annotations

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
