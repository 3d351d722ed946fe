"""Warp kernels of beings-warp; installed as `beings_warp.kernels` (import them by that name).

Kernels are pure functions of arrays and never choose a device: the Python
side (beings_warp) allocates arrays on the caller's device and launches there.
"""
