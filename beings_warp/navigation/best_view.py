"""The map's best view of the goal elsewhere: the arrival check's rival for the place where the robot stopped.

The similarity prior renders every belief cell's centre at a few headings and one height; its least D is a coarse
sample of the map's best view (the goal pose itself may lie up to half a cell, half a heading bin and some height
away from every sample, and a look-alike's sample may happen to lie closer to its own best pose). The arrival check
(ours) compares like with like: the least D on a local grid G around the pose where the last mile stopped, against
the least D on the same grid around the best sample of each of the prior's K best cells farther than `apart` from it:

    D_here = min over g in G of D(I_g, render(s + g)),
    D_else = min over c in top-K cells with |c - s|_xy > apart, g in G of D(I_g, render(s_c + g)),

G = {-1/3, 0, 1/3}^2 of the cell in x, y x {-dz, 0, dz} in z x {-1/2, -1/4, 0, 1/4, 1/2} of the heading spacing in
yaw (135 poses a sample by default), poses in occupied space or outside the search box left out. A place within
`apart` of the robot is the last mile's to judge; one beyond it is where the robot drives next when D_here exceeds
D_else by the arrival slack.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.checks import check_int, check_number
from beings_warp.scene.occupancy import free_in_box


@dataclass(frozen=True)
class BestViewConfig:
    # K: the prior's best cells farther than `apart` re-rendered (0: the arrival check compares the last mile's D with
    # the prior's best sample as it is, wherever it lies). K = 8 set on the dev split (docs/results.md, "What was tuned
    # on what")
    candidates: int = 8
    apart: float = 1.5  # metres (x, y) from the robot beyond which a cell counts as elsewhere
    xy_steps: int = 3  # offsets a side in x and y over the cell's middle 2/3 (3: -1/3, 0, 1/3 of the cell)
    heights: int = 3  # offsets in z: `heights` values over [-dz, dz]
    dz: float = 0.25  # metres
    yaw_steps: int = 5  # offsets in yaw over [-1/2, 1/2] of the prior's heading spacing

    def __post_init__(self) -> None:
        check_int("BestViewConfig", "candidates", self.candidates, 0)
        for name in ("xy_steps", "heights", "yaw_steps"):
            check_int("BestViewConfig", name, getattr(self, name), 1)
        check_number("BestViewConfig", "dz", self.dz, 0.0)
        check_number("BestViewConfig", "apart", self.apart, 0.0)


def local_offsets(cell: float, heading_spacing: float, config: BestViewConfig) -> np.ndarray:
    """G: the (|G|, 4) offsets (dx, dy, dz, dpsi) around a sample, the zero offset among them."""

    def spread(n: int, half: float) -> np.ndarray:
        return np.linspace(-half, half, n) if n > 1 else np.zeros(1)

    xy = spread(config.xy_steps, cell / 3.0)
    z = spread(config.heights, config.dz)
    yaw = spread(config.yaw_steps, heading_spacing / 2.0)
    grid = np.meshgrid(xy, xy, z, yaw, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def cells_apart(centres: np.ndarray, here: np.ndarray, apart: float) -> np.ndarray:
    """(M,) whether each cell centre (M, >= 2) lies farther than `apart` from `here` in x, y."""
    gap = np.asarray(centres, dtype=np.float64)[:, :2] - np.asarray(here, dtype=np.float64)[:2]
    return np.hypot(gap[:, 0], gap[:, 1]) > apart


def top_cells(dissimilarities: np.ndarray, free: np.ndarray, k: int) -> np.ndarray:
    """Indices (cell, heading) of the best sample of each of the k cells with the least D (`dissimilarities` is
    (M, headings); cells where `free` is False never chosen), best first."""
    d = np.where(free[:, None], dissimilarities, np.inf)
    per_cell = d.min(axis=1)
    cells = np.argsort(per_cell, kind="stable")[: min(k, int(np.isfinite(per_cell).sum()))]
    return np.stack([cells, d[cells].argmin(axis=1)], axis=1)


def refine_best_view(describe_poses, goal_dissimilarity, samples: np.ndarray, offsets: np.ndarray, occupied, lo, hi) -> tuple[np.ndarray, float]:
    """(pose, D*): the least-D pose of every sample in `samples` (C, 4) moved by every offset (`local_offsets`),
    inside [lo, hi] and free (`occupied(points)` False). describe_poses(poses) -> descriptors and
    goal_dissimilarity(descriptors) -> (P,) D do the rendering (with odd step counts the samples themselves are
    among the poses)."""
    poses = (samples[:, None, :] + offsets[None, :, :]).reshape(-1, 4)
    poses[:, 3] = (poses[:, 3] + np.pi) % (2.0 * np.pi) - np.pi
    poses = poses[free_in_box(poses, occupied, lo, hi)]
    if len(poses) == 0:
        raise ValueError("refine_best_view: no candidate pose is free and inside the search box")
    d = np.asarray(goal_dissimilarity(describe_poses(poses)), dtype=np.float64)
    best = int(np.argmin(d))
    return poses[best].copy(), float(d[best])
