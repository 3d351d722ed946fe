"""Level of detail: merge the Gaussians in each voxel into one, for low-resolution predicted views.

At 64x48 a pixel of a 90-degree camera spans about 1.4 degrees (5 cm at 2 m),
so a field of splats 3.5 cm apart renders thousands of sub-pixel Gaussians per
tile. Merging them per voxel of size v keeps the image and cuts the work. For
the Gaussians i of one voxel, with weights w_i = o_i A_i (opacity times the
area pi s_1 s_2 of the two largest axes):

    mu  = sum w_i mu_i / W,                    W = sum w_i
    Sigma = sum w_i (Sigma_i + (mu_i - mu)(mu_i - mu)^T) / W   (moment matching)
    c   = sum w_i c_i / W                      (every SH coefficient)
    o   = min(o_max, sum o_i A_i / A)          (A the merged area: coverage is kept)

and Sigma = R diag(s^2) R^T gives the merged scale and rotation. A voxel
holding one Gaussian keeps it unchanged.

Large translucent splats (`merge_large`, RenderConfig.merge_large): an under-trained capture's views blend hundreds of
faint, overlapping splats a pixel, and merging per fixed voxel does not touch them. Each splat of opacity below
LARGE_MERGE_OPACITY and largest scale s is given a voxel of side relative to its size, v = 2^floor(log2(rho s))
(rho = the option), and the splats of one size class and one voxel are merged as above but for the opacity, which
keeps their summed optical depth tau = -ln(1 - o) over the covered area (overlapping layers multiply their
transmittances, where disjoint sub-pixel splats add their coverage):

    o = min(o_max, 1 - exp(-sum tau_i A_i / A))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat, rotmats_to_quats


def _areas(scales: np.ndarray) -> np.ndarray:
    s = np.sort(scales, axis=1)
    return np.pi * s[:, 1] * s[:, 2]


LARGE_MERGE_OPACITY = 0.5  # `merge_large` merges only splats below this opacity (the translucent ones)


def coverage_opacity(opacity: np.ndarray, area: np.ndarray, inverse: np.ndarray, merged_area: np.ndarray, max_opacity: float) -> np.ndarray:
    """Merged opacity keeping the covered area: o = clip(sum o_i A_i / A, 1e-4, o_max) (`merge_voxels`)."""
    cover = np.bincount(inverse, opacity * area, minlength=len(merged_area))
    return np.clip(cover / merged_area, 1e-4, max_opacity)


def optical_depth_opacity(opacity: np.ndarray, area: np.ndarray, inverse: np.ndarray, merged_area: np.ndarray, max_opacity: float) -> np.ndarray:
    """Merged opacity keeping the optical depth: o = clip(1 - exp(-sum tau_i A_i / A), 1e-4, o_max), tau_i = -ln(1 - o_i)
    (`merge_large`)."""
    depth = np.bincount(inverse, -np.log1p(-np.minimum(opacity, 1.0 - 1e-7)) * area, minlength=len(merged_area))
    return np.clip(-np.expm1(-depth / merged_area), 1e-4, max_opacity)


def merge_voxels(scene: GaussianScene, voxel: float, max_opacity: float = 0.99, min_scale: float = 1e-4) -> GaussianScene:
    """The scene with the Gaussians of each cube of side `voxel` (world-aligned grid) merged into one."""
    if not voxel > 0:
        raise ValueError(f"voxel must be > 0, got {voxel}")
    means = scene.means.astype(np.float64)
    ijk = np.floor(means / voxel).astype(np.int64)
    lo, span = ijk.min(axis=0), np.ptp(ijk, axis=0) + 1
    keys = ((ijk[:, 0] - lo[0]) * span[1] + (ijk[:, 1] - lo[1])) * span[2] + (ijk[:, 2] - lo[2])  # lexicographic in (i, j, k)
    return merge_groups(scene, keys, coverage_opacity, f"merged at {voxel} m", max_opacity, min_scale)


def large_merge_keys(scene: GaussianScene, ratio: float) -> np.ndarray:
    """`merge_large`'s groups: one integer a splat, equal for splats merged together. A splat of opacity below
    LARGE_MERGE_OPACITY and largest scale s falls in size class k = floor(log2(ratio s)) and the voxel floor(mu / 2^k)
    of that class's grid; every other splat is alone."""
    scales = scene.scales.astype(np.float64).max(axis=1)
    translucent = scene.opacities.astype(np.float64) < LARGE_MERGE_OPACITY
    k = np.floor(np.log2(np.maximum(ratio * scales, 1e-30))).astype(np.int64)
    ijk = np.floor(scene.means.astype(np.float64) / np.exp2(k)[:, None]).astype(np.int64)
    rows = np.column_stack([k, ijk])
    rows[~translucent] = np.column_stack([np.full((~translucent).sum(), np.iinfo(np.int64).min), np.flatnonzero(~translucent)[:, None].repeat(3, axis=1)])
    _, keys = np.unique(rows, axis=0, return_inverse=True)
    return keys.reshape(-1)


def merge_large(scene: GaussianScene, ratio: float, max_opacity: float = 0.99, min_scale: float = 1e-4) -> GaussianScene:
    """The scene with its large translucent splats merged (module docstring): the splats of opacity below
    LARGE_MERGE_OPACITY whose size class k = floor(log2(ratio s)) and voxel of side 2^k agree, merged by moment
    matching with the optical-depth opacity. ratio (> 0): the voxel's side in units of the splat's largest scale
    (up to a factor 2); larger merges more."""
    if not (isinstance(ratio, (int, float)) and ratio > 0):
        raise ValueError(f"merge_large: ratio must be > 0, got {ratio!r}")
    return merge_groups(scene, large_merge_keys(scene, float(ratio)), optical_depth_opacity, f"large splats merged at {ratio}", max_opacity, min_scale)


def merge_groups(scene: GaussianScene, keys: np.ndarray, opacity_rule, what: str, max_opacity: float = 0.99, min_scale: float = 1e-4) -> GaussianScene:
    """The scene with the Gaussians of equal `keys` merged into one by moment matching (module docstring), the
    merged opacity by `opacity_rule(o, A, inverse, merged A, max_opacity)`; a lone Gaussian kept bit for bit. The
    merged Gaussians come in the order of their keys."""
    means = scene.means.astype(np.float64)
    scales = scene.scales.astype(np.float64)
    opac = scene.opacities.astype(np.float64)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    m = len(counts)
    area = _areas(scales)
    w = np.maximum(opac * area, 1e-30)
    wsum = np.bincount(inverse, w, minlength=m)

    def wmean(x: np.ndarray) -> np.ndarray:
        flat = x.reshape(len(x), -1)
        out = np.stack([np.bincount(inverse, w * flat[:, j], minlength=m) for j in range(flat.shape[1])], axis=1)
        return (out / wsum[:, None]).reshape((m,) + x.shape[1:])

    mu = wmean(means)
    rot = quat_to_rotmat(scene.quats.astype(np.float64))
    cov = np.einsum("gij,gj,gkj->gik", rot, scales**2, rot)
    d = means - mu[inverse]
    cov_m = wmean(cov + d[:, :, None] * d[:, None, :])
    sh = wmean(scene.sh.astype(np.float64))
    lam, vec = np.linalg.eigh(cov_m)
    vec[np.linalg.det(vec) < 0, :, 0] *= -1.0  # a proper rotation
    s_m = np.sqrt(np.maximum(lam, min_scale**2))
    o_m = opacity_rule(opac, area, inverse, _areas(s_m), max_opacity)
    q_m = rotmats_to_quats(vec)

    single = counts == 1  # keep lone Gaussians bit for bit
    if single.any():
        first = np.full(m, -1, dtype=np.int64)
        first[inverse[::-1]] = np.arange(len(inverse))[::-1]
        src = first[single]
        merged = GaussianScene.from_raw(mu, np.log(s_m), q_m, np.log(o_m / (1 - o_m)), sh, scene.source)
        out = [merged.means, merged.log_scales, merged.quats, merged.opacity_logits, merged.sh]
        for arr, orig in zip(out, (scene.means, scene.log_scales, scene.quats, scene.opacity_logits, scene.sh)):
            arr[single] = orig[src]
        return GaussianScene.from_raw(*out, source=f"{scene.source} ({what})")
    return GaussianScene.from_raw(mu, np.log(s_m), q_m, np.log(o_m / (1 - o_m)), sh, f"{scene.source} ({what})")


@dataclass(frozen=True)
class LevelStack:
    """The scene (level 0) and its merges per voxel v_l = v_1 2^(l-1), l = 1..L, each merged from the
    level before (the voxels nest, and the merge weight o A is kept, so this equals merging the scene
    at v_l up to the opacity clamp). Every level's Gaussians lie in the same cells of side C = v_L,
    so a renderer can draw each cell at one level per view (`distance_bands`, `kernels.splat.chunk_drawn`)."""

    levels: tuple[GaussianScene, ...]
    base_voxel: float

    @property
    def cell(self) -> float:
        return self.base_voxel * 2 ** (len(self.levels) - 2)

    def voxel(self, level: int) -> float:
        return 0.0 if level == 0 else self.base_voxel * 2 ** (level - 1)

    def distance_bands(self, pixels: float, focal: float) -> np.ndarray:
        """(levels, 2): the camera-to-cell-centre distances [near, far) at which each level is drawn. A cell is
        drawn from the coarsest level whose voxel v_l = v_1 2^(l-1) projects to at most `pixels` px (focal
        length `focal` px) at the cell's nearest possible distance d - r (r its half diagonal): level l >= 1
        where focal v_l / (d - r) <= pixels, i.e. from d = r + focal v_l / pixels up to the next level's start
        (the last level: on to infinity); level 0 below level 1's start (near = -1: from any distance)."""
        n = len(self.levels)
        reach = self.cell * np.sqrt(3.0) / 2.0
        starts = [reach + focal * self.voxel(level) / pixels for level in range(1, n)]
        near = np.array([-1.0, *starts])
        far = np.array([*starts, np.inf])
        return np.stack([near, far], axis=1)


def level_stack(scene: GaussianScene, base_voxel: float, merged_levels: int) -> LevelStack:
    """`scene` and `merged_levels` merges of it at base_voxel, 2 base_voxel, 4 base_voxel, ..."""
    if not base_voxel > 0:
        raise ValueError(f"base_voxel must be > 0, got {base_voxel}")
    if not isinstance(merged_levels, int) or merged_levels < 1:
        raise ValueError(f"merged_levels must be an integer >= 1, got {merged_levels!r}")
    levels = [scene]
    for level in range(1, merged_levels + 1):
        levels.append(merge_voxels(levels[-1], base_voxel * 2 ** (level - 1)))
    return LevelStack(tuple(levels), float(base_voxel))
