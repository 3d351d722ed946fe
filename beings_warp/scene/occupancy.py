"""Occupancy of the scene for the planner, built from the splats (not from ground truth).

A voxel is occupied when the robot (a ball of radius r) centred there would
touch an opaque Gaussian: within r + 2 sigma_max of its mean. Built by a Warp
kernel over the Gaussians; anything outside the grid counts as occupied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from beings_warp.device import resolve_device
from beings_warp.kernels import mpc as mk
from beings_warp.scene.gaussians import GaussianScene


@dataclass
class Occupancy:
    grid: wp.array  # (nx, ny, nz) uint8
    origin: np.ndarray  # (3,) corner of voxel (0, 0, 0)
    voxel: float
    radius: float

    @classmethod
    def from_splats(
        cls,
        scene: GaussianScene,
        radius: float,
        voxel: float = 0.1,
        min_opacity: float = 0.5,
        margin: float = 0.5,
        device: str | None = None,
    ) -> "Occupancy":
        d = resolve_device(device)
        lo, hi = scene.bounds()
        origin = np.asarray(lo, dtype=np.float64) - margin
        shape = tuple(int(n) for n in np.ceil((np.asarray(hi) + margin - origin) / voxel))
        grid = wp.zeros(shape, dtype=wp.uint8, device=d)
        wp.launch(
            mk.splat_occupancy,
            dim=scene.num_gaussians,
            inputs=[
                wp.array(scene.means, dtype=wp.vec3, device=d),
                wp.array(scene.scales, dtype=wp.vec3, device=d),
                wp.array(scene.opacities, dtype=float, device=d),
                float(min_opacity),
                float(radius),
                wp.vec3(*origin),
                float(voxel),
                *shape,
            ],
            outputs=[grid],
            device=d,
        )
        return cls(grid, origin, float(voxel), float(radius))

    def host_grid(self) -> np.ndarray:
        """The grid on the host, copied from the device once (the grid does not change after it is built)."""
        if getattr(self, "_host", None) is None:
            self._host = self.grid.numpy()
        return self._host

    def occupied(self, points) -> np.ndarray:
        """Host-side lookup for points (N, 3)."""
        occ = self.host_grid()
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        ijk = np.floor((p - self.origin) / self.voxel).astype(int)
        inside = np.all((ijk >= 0) & (ijk < np.array(occ.shape)), axis=1)
        out = np.ones(len(p), dtype=bool)
        out[inside] = occ[tuple(ijk[inside].T)] > 0
        return out
