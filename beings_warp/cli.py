"""The `beings` command line (tyro): one dataclass per subcommand, each with a `main()`.

    beings render --scene room.ply --pose 0 0 1.2 0.5 --out view.png
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Union

import numpy as np


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


@dataclass
class RenderCommand:
    """Render the view from one pose of a 3DGS scene to an image file."""

    scene: Path | None = None
    """3DGS PLY file (Inria / splatfacto / gsplat layout). Default: the built-in demo room."""
    pose: tuple[float, float, float, float] = (-2.0, -2.0, 1.2, 0.8)
    """Camera pose x y z yaw (metres, radians; yaw 0 looks along +x, z up)."""
    width: int = 320
    height: int = 240
    fov: float = 90.0
    """Horizontal field of view in degrees."""
    out: Path = Path("render.png")
    """Output image (.png, .jpg, ...)."""
    depth_out: Path | None = None
    """Optional 16-bit PNG of depth in millimetres."""
    device: str = "auto"
    """Warp device: auto (CUDA when present), cpu, cuda, cuda:N."""

    def main(self, say) -> None:
        from .camera import Camera
        from .device import resolve_device
        from .images import save_image
        from .render import Renderer
        from .scene import GaussianScene
        from .synthetic import demo_room

        if self.width <= 0 or self.height <= 0:
            raise CliError(f"--width and --height must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fov < 180.0:
            raise CliError(f"--fov must lie in (0, 180) degrees, got {self.fov}")
        if not np.all(np.isfinite(self.pose)):
            raise CliError(f"--pose must be finite numbers, got {self.pose}")
        device = resolve_device(self.device)
        t0 = time.perf_counter()
        scene = demo_room() if self.scene is None else GaussianScene.from_ply(self.scene)
        say(f"scene: {scene}  ({time.perf_counter() - t0:.2f} s)")
        renderer = Renderer(scene, Camera.from_fov(self.width, self.height, self.fov), device=device)
        say(f"rendering {self.width}x{self.height} on {renderer.device} (first use compiles kernels)")
        t1 = time.perf_counter()
        out = renderer.render(np.asarray(self.pose)[None])
        rgb, alpha, depth = out.numpy()
        say(f"rendered in {time.perf_counter() - t1:.2f} s: {out.num_records} splats in view, coverage {alpha.mean():.0%}")
        save_image(self.out, rgb[0])
        say(f"wrote {self.out}")
        if self.depth_out is not None:
            import cv2

            self.depth_out.parent.mkdir(parents=True, exist_ok=True)
            mm = np.clip(depth[0] * 1000.0, 0, 65535).astype(np.uint16)
            if not cv2.imwrite(str(self.depth_out), mm):
                raise CliError(f"{self.depth_out}: could not write the depth image (use .png)")
            say(f"wrote {self.depth_out}")


@dataclass
class DevicesCommand:
    """List the Warp devices this machine offers, and versions."""

    def main(self, say) -> None:
        import warp as wp

        from .device import resolve_device

        default = resolve_device("auto")
        print(f"beings-warp {__import__('beings_warp').__version__}, warp-lang {wp.__version__}")
        for d in wp.get_devices():
            print(f"{d.alias:8s} {d.name}{'   (default)' if d == default else ''}")


COMMANDS = {"render": RenderCommand, "devices": DevicesCommand}


def main(argv: list[str] | None = None) -> int:
    import tyro  # imported here so the library core runs where tyro is not installed

    from .scene import SceneError

    command = tyro.cli(
        Union[tuple(Annotated[cls, tyro.conf.subcommand(name)] for name, cls in COMMANDS.items())],  # noqa: UP007
        args=argv,
        prog="beings",
        description="BEINGS image-goal navigation with 3D Gaussian Splatting in NVIDIA Warp.",
    )
    say = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    try:
        command.main(say)
    except (CliError, SceneError, ValueError, OSError) as exc:
        print(f"beings: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("beings: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
