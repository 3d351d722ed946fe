"""beings-warp: BEINGS image-goal navigation with 3D Gaussian Splatting, batched in NVIDIA Warp."""

from .camera import Camera, as_view_matrices, camera_from_world, look_at, world_from_camera
from .render import RenderConfig, Renderer, RenderResult
from .scene import GaussianScene, SceneError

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
