"""beings-warp: BEINGS image-goal navigation with 3D Gaussian Splatting, batched in NVIDIA Warp."""

import os as _os

# Installed, `beings_warp.kernels` is the top-level kernels/ folder mapped by
# setuptools. Run from a source tree (PYTHONPATH=repo), map it here too.
_here = _os.path.dirname(__file__)
if not _os.path.isdir(_os.path.join(_here, "kernels")) and _os.path.isfile(
    _os.path.join(_here, _os.pardir, "kernels", "splat.py")
):
    __path__.append(_os.path.join(_here, _os.pardir))  # type: ignore[name-defined]

from .camera import Camera, as_view_matrices, camera_from_world, look_at, world_from_camera  # noqa: E402
from .render import RenderConfig, Renderer, RenderResult  # noqa: E402
from .scene import GaussianScene, SceneError  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "GaussianScene",
    "RenderConfig",
    "RenderResult",
    "Renderer",
    "SceneError",
    "as_view_matrices",
    "camera_from_world",
    "look_at",
    "world_from_camera",
]
