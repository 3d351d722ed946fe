"""The map's best view of the goal: where a render of the splats looks most like the goal image.

The similarity prior renders every belief cell's centre at a few headings and one height; its least D is a coarse
sample of the map's best view D* (the goal pose itself may lie up to half a cell, half a heading bin and some height
away from every sample). The arrival check compares the last mile's rendered D with D*, and a rejected arrival
drives to the best view's pose, so both want D* sharp. `refine_best_view` re-renders the K best-scored cells of the
prior on a finer local grid around their best sample, and around the pose where the robot's descent stopped (a
look-alike elsewhere then beats it only where its views really are closer to the goal image than any near it):

    D* = min over s_c in {best samples of the top-K cells, the robot's pose}, (dx, dy, dz, dpsi) in G of D(I_g, render(s_c + (dx, dy, dz, dpsi))),

G = {-1/3, 0, 1/3}^2 of the cell in x, y x {-dz, 0, dz} in z x {-1/2, -1/4, 0, 1/4, 1/2} of the heading spacing in
yaw (135 poses a cell by default), poses in occupied space or outside the search box left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.checks import check_int, check_number


@dataclass(frozen=True)
class BestViewConfig:
    # K: the prior's best cells re-rendered (0, the default: the prior's best sample is D* as it is). On the dev split
    # K = 8 gained 1 Medium and 2 Hard episodes of 60, but on a capture whose views look alike all round (the object
    # fixture of tests/test_capture_run.py) the least D of ~1,000 renders lies at a look-alike below the photo's own
    # pose, and the robot is sent there from beside the photo
    candidates: int = 0
    xy_steps: int = 3  # offsets a side in x and y over the cell's middle 2/3 (3: -1/3, 0, 1/3 of the cell)
    heights: int = 3  # offsets in z: `heights` values over [-dz, dz]
    dz: float = 0.25  # metres
    yaw_steps: int = 5  # offsets in yaw over [-1/2, 1/2] of the prior's heading spacing

    def __post_init__(self) -> None:
        check_int("BestViewConfig", "candidates", self.candidates, 0)
        for name in ("xy_steps", "heights", "yaw_steps"):
            check_int("BestViewConfig", name, getattr(self, name), 1)
        check_number("BestViewConfig", "dz", self.dz, 0.0)


def local_offsets(cell: float, heading_spacing: float, config: BestViewConfig) -> np.ndarray:
    """G: the (|G|, 4) offsets (dx, dy, dz, dpsi) around a sample, the zero offset among them."""

    def spread(n: int, half: float) -> np.ndarray:
        return np.linspace(-half, half, n) if n > 1 else np.zeros(1)

    xy = spread(config.xy_steps, cell / 3.0)
    z = spread(config.heights, config.dz)
    yaw = spread(config.yaw_steps, heading_spacing / 2.0)
    grid = np.meshgrid(xy, xy, z, yaw, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def top_cells(dissimilarities: np.ndarray, free: np.ndarray, k: int) -> np.ndarray:
    """Indices (cell, heading) of the best sample of each of the k cells with the least D (`dissimilarities` is
    (M, headings); occupied cells never chosen), best first."""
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
    keep = np.all((poses[:, :3] >= lo) & (poses[:, :3] <= hi), axis=1)
    keep[keep] = ~np.asarray(occupied(poses[keep, :3]), dtype=bool)
    poses = poses[keep]
    if len(poses) == 0:
        raise ValueError("refine_best_view: no candidate pose is free and inside the search box")
    d = np.asarray(goal_dissimilarity(describe_poses(poses)), dtype=np.float64)
    best = int(np.argmin(d))
    return poses[best].copy(), float(d[best])
