"""Real spherical harmonics as 3DGS uses them (degree 0..3), in NumPy float64.

The basis and its constants are those of the Inria 3DGS code (and gsplat):
colour(d) = sum_k c_k Y_k(d) + 0.5, with d the unit view direction
(mean - camera centre) in the frame the coefficients live in.

`rotate_sh` re-expresses coefficients under a rotation of the frame, so a scene
loaded with a world_from_ply transform is stored fully in world frame.
"""

from __future__ import annotations

import numpy as np

C0 = 0.28209479177387814
C1 = 0.4886025119029199
C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
C3 = (
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
)


def num_sh_coeffs(degree: int) -> int:
    """K = (d + 1)^2 coefficients per colour channel for SH degree d."""
    return (degree + 1) ** 2


def sh_degree_from_coeffs(k: int) -> int | None:
    """The degree d with (d + 1)^2 == k, or None when k is no square of 1..4."""
    for d in range(4):
        if num_sh_coeffs(d) == k:
            return d
    return None


def sh_basis(dirs: np.ndarray, degree: int) -> np.ndarray:
    """Y_k(d) for unit directions (..., 3) -> (..., (degree+1)^2), float64."""
    d = np.asarray(dirs, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = [np.full_like(x, C0)]
    if degree >= 1:
        out += [-C1 * y, C1 * z, -C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        out += [
            C2[0] * x * y,
            C2[1] * y * z,
            C2[2] * (2.0 * zz - xx - yy),
            C2[3] * x * z,
            C2[4] * (xx - yy),
        ]
    if degree >= 3:
        out += [
            C3[0] * y * (3.0 * xx - yy),
            C3[1] * x * y * z,
            C3[2] * y * (4.0 * zz - xx - yy),
            C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
            C3[4] * x * (4.0 * zz - xx - yy),
            C3[5] * z * (xx - yy),
            C3[6] * x * (xx - 3.0 * yy),
        ]
    return np.stack(out, axis=-1)


def eval_sh_colour(sh: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """max(0, sum_k c_k Y_k(d) + 0.5) for sh (G, K, 3), unit dirs (G, 3) -> (G, 3)."""
    degree = sh_degree_from_coeffs(sh.shape[1])
    basis = sh_basis(dirs, degree)  # (G, K)
    return np.maximum(np.einsum("gk,gkc->gc", basis, sh) + 0.5, 0.0)


def sh_rotation_matrices(rotation: np.ndarray, degree: int) -> list[np.ndarray]:
    """Per-band matrices M_l with sum_k (M_l c)_k Y_k(d) = sum_k c_k Y_k(R^T d).

    Each band spans a rotation-invariant space, so fitting on 64 random
    directions by least squares is exact up to float64 round-off.
    """
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(64, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    basis = sh_basis(dirs, degree)
    basis_rot = sh_basis(dirs @ np.asarray(rotation, dtype=np.float64), degree)  # rows are R^T d
    mats = []
    for band in range(degree + 1):
        sl = slice(band * band, (band + 1) ** 2)
        m, *_ = np.linalg.lstsq(basis[:, sl], basis_rot[:, sl], rcond=None)
        mats.append(m)
    return mats


def rotate_sh(sh: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """SH coefficients (G, K, 3) of a frame rotated by `rotation` (3x3, new_from_old)."""
    degree = sh_degree_from_coeffs(sh.shape[1])
    if degree is None:
        raise ValueError(f"SH coefficient count {sh.shape[1]} is no (d+1)^2 for d in 0..3")
    out = np.array(sh, dtype=np.float64, copy=True)
    for band, m in enumerate(sh_rotation_matrices(rotation, degree)):
        if band == 0:
            continue
        sl = slice(band * band, (band + 1) ** 2)
        out[:, sl, :] = np.einsum("ij,gjc->gic", m, out[:, sl, :])
    return out
