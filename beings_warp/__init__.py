"""beings-warp: BEINGS image-goal navigation with 3D Gaussian Splatting, batched in NVIDIA Warp."""

from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import Navigator, NavigatorConfig
from beings_warp.render.camera import (
    Camera,
    as_view_matrices,
    camera_from_world,
    look_at,
    world_from_camera,
)
from beings_warp.render.renderer import RenderConfig, Renderer, RenderResult
from beings_warp.scene.gaussians import GaussianScene, SceneError

__version__ = "0.1.0"

__all__ = [
    "Camera",
    "GaussianScene",
    "MPCConfig",
    "Navigator",
    "NavigatorConfig",
    "RenderConfig",
    "RenderResult",
    "Renderer",
    "SceneError",
    "as_view_matrices",
    "camera_from_world",
    "look_at",
    "world_from_camera",
]
