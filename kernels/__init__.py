"""Warp kernels of beings-warp; installed as `beings_warp.kernels`.

Kernels are pure functions of arrays and never choose a device: the Python
side (beings_warp) allocates arrays on the caller's device and launches there.
"""

if __name__ == "kernels":  # this folder imported under its own name (a script that puts the repo root on sys.path):
    # hand out the package's modules, so each kernel exists once, as the renderer launches it
    import importlib as _importlib
    import sys as _sys

    for _name in ("intrinsics", "splat", "composite", "descriptors", "mpc"):
        _sys.modules[f"kernels.{_name}"] = _importlib.import_module(f"beings_warp.kernels.{_name}")
    _sys.modules["kernels"] = _importlib.import_module("beings_warp.kernels")
