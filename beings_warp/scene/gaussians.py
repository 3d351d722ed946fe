"""A 3D Gaussian Splatting scene in world frame, and its standard PLY format.

Each Gaussian i has a mean mu_i (3,), linear scales s_i (3,), a unit rotation
quaternion q_i = (w, x, y, z), an opacity o_i in (0, 1) and SH coefficients
c_i (K, 3) with K = (d + 1)^2 for degree d in 0..3, so that

    Sigma_i = R(q_i) diag(s_i)^2 R(q_i)^T,   colour_i(v) = max(0, sum_k c_ik Y_k(v) + 0.5).

The scene stores log-scales and opacity logits, the parameters a 3DGS PLY holds
(Inria, nerfstudio splatfacto, gsplat exporter), so PLY -> scene -> PLY is
bit-exact; `scales` and `opacities` give the activated values.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beings_warp.atomic import private_sibling, replace_from
from beings_warp.scene.sh import rotate_sh, sh_degree_from_coeffs


class SceneError(ValueError):
    """A scene (PLY file or arrays) that cannot be used; the message names the source and the problem."""


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    return np.log(p) - np.log1p(-p)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.asarray(x, dtype=np.float64)))


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in w, x, y, z order."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def rotmats_to_quats(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (M, 4), w x y z, of rotation matrices (M, 3, 3); the largest component picked per matrix (Shepperd)."""
    r = np.asarray(r, dtype=np.float64)
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    cand = np.stack([1 + tr, 1 + 2 * r[:, 0, 0] - tr, 1 + 2 * r[:, 1, 1] - tr, 1 + 2 * r[:, 2, 2] - tr], 1)  # 4 x each component^2
    k = np.argmax(cand, axis=1)
    big = 0.5 * np.sqrt(np.maximum(cand[np.arange(len(r)), k], 1e-300))
    f = 0.25 / big
    q = np.empty((len(r), 4))
    wx, wy, wz = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    xy, xz, yz = r[:, 0, 1] + r[:, 1, 0], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1]
    rows = {
        0: (big, wx * f, wy * f, wz * f),
        1: (wx * f, big, xy * f, xz * f),
        2: (wy * f, xy * f, big, yz * f),
        3: (wz * f, xz * f, yz * f, big),
    }
    for case, comps in rows.items():
        sel = k == case
        q[sel] = np.stack([c[sel] for c in comps], 1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotmat_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of one rotation matrix (3, 3), w >= 0."""
    return rotmats_to_quats(np.asarray(r, dtype=np.float64)[None])[0]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b for quaternions (..., 4) in w, x, y, z order."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def split_similarity(matrix: np.ndarray, source: str = "world_from_ply") -> tuple[float, np.ndarray, np.ndarray]:
    """Split a 4x4 similarity M = [s R | t; 0 0 0 1] into (s, R, t); refuse anything else."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        raise SceneError(f"{source}: expected a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise SceneError(f"{source}: matrix has NaN or infinite entries")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise SceneError(f"{source}: bottom row must be (0, 0, 0, 1), got {m[3].tolist()}")
    det = np.linalg.det(m[:3, :3])
    if det <= 0:
        raise SceneError(f"{source}: rotation part has determinant {det:.6g}; a reflection or collapse is no pose")
    s = float(np.cbrt(det))
    r = m[:3, :3] / s
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-5):
        raise SceneError(f"{source}: the 3x3 part is not a uniform scale times a rotation (shear or anisotropic scale)")
    return s, r, m[:3, 3].copy()


@dataclass(frozen=True, eq=False)
class GaussianScene:
    """Gaussians in world frame. Build with `from_arrays`, `from_ply` or `from_raw`."""

    means: np.ndarray  # (G, 3) float32, metres
    log_scales: np.ndarray  # (G, 3) float32, log of the standard deviations along the local axes
    quats: np.ndarray  # (G, 4) float32, unit, w x y z
    opacity_logits: np.ndarray  # (G,) float32
    sh: np.ndarray  # (G, K, 3) float32, K = (d+1)^2
    source: str = "<arrays>"

    # ----------------------------------------------------------------- build
    @classmethod
    def from_raw(
        cls,
        means,
        log_scales,
        quats,
        opacity_logits,
        sh,
        source: str = "<arrays>",
        normalise_quats: bool = True,
    ) -> "GaussianScene":
        """A scene from stored parameters (log-scales, opacity logits), validated."""
        means = np.ascontiguousarray(means, dtype=np.float32)
        log_scales = np.ascontiguousarray(log_scales, dtype=np.float32)
        quats = np.ascontiguousarray(quats, dtype=np.float32)
        opacity_logits = np.ascontiguousarray(opacity_logits, dtype=np.float32).reshape(-1)
        sh = np.ascontiguousarray(sh, dtype=np.float32)
        if means.ndim != 2 or means.shape[1] != 3:
            raise SceneError(f"{source}: means must have shape (G, 3), got {means.shape}")
        g = means.shape[0]
        if g == 0:
            raise SceneError(f"{source}: the scene is empty (0 Gaussians)")
        if sh.ndim == 2 and sh.shape[1] == 3:
            sh = sh[:, None, :]
        for name, arr, shape in (
            ("scales", log_scales, (g, 3)),
            ("quats", quats, (g, 4)),
            ("opacities", opacity_logits, (g,)),
        ):
            if arr.shape != shape:
                raise SceneError(f"{source}: {name} must have shape {shape}, got {arr.shape}")
        if sh.ndim != 3 or sh.shape[0] != g or sh.shape[2] != 3 or sh_degree_from_coeffs(sh.shape[1]) is None:
            raise SceneError(f"{source}: sh must have shape (G, (d+1)^2, 3) with d in 0..3 and G={g}, got {sh.shape}")
        for name, arr in (
            ("means", means),
            ("scales", log_scales),
            ("quats", quats),
            ("opacities", opacity_logits),
            ("sh", sh),
        ):
            bad = ~np.isfinite(arr)
            if bad.any():
                idx = int(np.argwhere(bad.reshape(g, -1).any(axis=1))[0, 0])
                kind = "NaN" if np.isnan(arr).any() else "infinite"
                raise SceneError(f"{source}: {name} has {kind} values ({int(bad.sum())} entries, first at Gaussian {idx})")
        norms = np.linalg.norm(quats.astype(np.float64), axis=1)
        if (norms < 1e-12).any():
            idx = int(np.argwhere(norms < 1e-12)[0, 0])
            raise SceneError(f"{source}: quats has a zero quaternion at Gaussian {idx} ({int((norms < 1e-12).sum())} in all)")
        if normalise_quats:
            # Leave quaternions that are unit to float32 precision as stored, so
            # normalising is idempotent and PLY round trips stay bit-exact.
            off = np.abs(norms - 1.0) > 1e-6
            if off.any():
                quats = quats.copy()
                quats[off] = (quats[off] / norms[off, None]).astype(np.float32)
        return cls(means, log_scales, quats, opacity_logits, sh, source)

    @classmethod
    def from_arrays(
        cls,
        means,
        scales,
        quats,
        opacities,
        sh,
        source: str = "<arrays>",
    ) -> "GaussianScene":
        """A scene from activated values: linear scales > 0, opacities in (0, 1), SH (G, K, 3) or RGB-DC (G, 3)."""
        scales = np.asarray(scales, dtype=np.float64)
        opacities = np.asarray(opacities, dtype=np.float64)
        if np.any(scales <= 0):
            raise SceneError(f"{source}: scales must be > 0 (min is {scales.min():.6g})")
        if np.any((opacities <= 0) | (opacities >= 1)):
            raise SceneError(f"{source}: opacities must lie in (0, 1) (range {opacities.min():.6g}..{opacities.max():.6g})")
        return cls.from_raw(means, np.log(scales), quats, _logit(opacities), sh, source)

    # ------------------------------------------------------------ properties
    @property
    def num_gaussians(self) -> int:
        return int(self.means.shape[0])

    @property
    def sh_degree(self) -> int:
        return int(sh_degree_from_coeffs(self.sh.shape[1]))

    @property
    def scales(self) -> np.ndarray:
        """Linear scales exp(log_scales), (G, 3) float32."""
        return np.exp(self.log_scales.astype(np.float64)).astype(np.float32)

    @property
    def opacities(self) -> np.ndarray:
        """sigmoid(opacity_logits), (G,) float32."""
        return _sigmoid(self.opacity_logits).astype(np.float32)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box (min, max) of the Gaussian means, world frame."""
        return self.means.min(axis=0), self.means.max(axis=0)

    def __repr__(self) -> str:
        lo, hi = self.bounds()
        box = " x ".join(f"[{a:.2f}, {b:.2f}]" for a, b in zip(lo, hi))
        return f"GaussianScene({self.num_gaussians} Gaussians, SH degree {self.sh_degree}, means in {box}, from {self.source})"

    # --------------------------------------------------------------- editing
    def transformed(self, world_from_this: np.ndarray) -> "GaussianScene":
        """The scene under a similarity x' = s R x + t; SH rotated so view-dependent colour follows."""
        s, r, t = split_similarity(world_from_this, f"{self.source}: world_from_ply")
        means = self.means.astype(np.float64) @ (s * r).T + t
        quats = quat_multiply(rotmat_to_quat(r), self.quats)
        sh = rotate_sh(self.sh, r) if self.sh_degree > 0 else self.sh
        return GaussianScene.from_raw(
            means, self.log_scales + np.float32(np.log(s)), quats, self.opacity_logits, sh, self.source
        )

    def subset(self, index) -> "GaussianScene":
        """The Gaussians selected by a boolean mask or index array."""
        return GaussianScene.from_raw(
            self.means[index], self.log_scales[index], self.quats[index], self.opacity_logits[index], self.sh[index], self.source
        )

    @staticmethod
    def concatenate(scenes: list["GaussianScene"], source: str = "<concatenated>") -> "GaussianScene":
        """One scene of all Gaussians; SH padded with zeros to the highest degree."""
        k = max(s.sh.shape[1] for s in scenes)
        sh = [np.pad(s.sh, ((0, 0), (0, k - s.sh.shape[1]), (0, 0))) for s in scenes]
        return GaussianScene.from_raw(
            np.concatenate([s.means for s in scenes]),
            np.concatenate([s.log_scales for s in scenes]),
            np.concatenate([s.quats for s in scenes]),
            np.concatenate([s.opacity_logits for s in scenes]),
            np.concatenate(sh),
            source,
        )

    # ------------------------------------------------------------------- PLY
    @classmethod
    def from_ply(cls, path: str | os.PathLike, world_from_ply: np.ndarray | None = None) -> "GaussianScene":
        """Read a 3DGS PLY (activations: opacity sigmoid, scale exp, rot normalised), then map it to world frame."""
        from plyfile import PlyData

        path = Path(path)
        src = str(path)
        if not path.is_file():
            raise SceneError(f"{src}: no such file")
        try:
            ply = PlyData.read(str(path))  # memory-mapped (fast); the data is copied out below
        except Exception as exc:  # plyfile raises several types for bad headers and bodies
            reason = str(exc).strip() or type(exc).__name__
            raise SceneError(f"{src}: not a readable PLY file ({reason})") from None
        names = [el.name for el in ply.elements]
        if "vertex" not in names:
            raise SceneError(f"{src}: no 'vertex' element (elements: {names})")
        vertex = ply["vertex"]
        props = [p.name for p in vertex.properties]
        required = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity"]
        required += [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
        missing = [p for p in required if p not in props]
        if missing:
            raise SceneError(f"{src}: vertex element lacks properties {missing} (has {props})")
        rest = sorted((p for p in props if p.startswith("f_rest_")), key=lambda p: (len(p), p))
        expected = [f"f_rest_{i}" for i in range(len(rest))]
        if rest != expected:
            raise SceneError(f"{src}: f_rest properties are not f_rest_0..f_rest_{len(rest) - 1} (got {rest[:6]}...)")
        if len(rest) % 3 or sh_degree_from_coeffs(len(rest) // 3 + 1) is None:
            raise SceneError(f"{src}: {len(rest)} f_rest properties is no SH degree (expected 0, 9, 24 or 45)")
        g = vertex.count
        if g == 0:
            raise SceneError(f"{src}: the scene is empty (0 vertices)")
        data = np.array(vertex.data)  # copy out of the memory map
        del ply, vertex

        def col(name: str) -> np.ndarray:
            return np.asarray(data[name], dtype=np.float32)

        k = len(rest) // 3 + 1
        sh = np.zeros((g, k, 3), dtype=np.float32)
        for c in range(3):
            sh[:, 0, c] = col(f"f_dc_{c}")
            for j in range(k - 1):
                sh[:, 1 + j, c] = col(f"f_rest_{c * (k - 1) + j}")
        # Name the PLY field on bad values, before the generic array checks.
        for name in required + rest:
            v = col(name)
            bad = ~np.isfinite(v)
            if bad.any():
                kind = "NaN" if np.isnan(v).any() else "infinite"
                raise SceneError(f"{src}: property '{name}' has {kind} values ({int(bad.sum())}, first at vertex {int(np.argmax(bad))})")
        scene = cls.from_raw(
            np.stack([col("x"), col("y"), col("z")], 1),
            np.stack([col(f"scale_{i}") for i in range(3)], 1),
            np.stack([col(f"rot_{i}") for i in range(4)], 1),
            col("opacity"),
            sh,
            source=src,
        )
        if world_from_ply is not None:
            scene = scene.transformed(world_from_ply)
        return scene

    def to_ply(self, path: str | os.PathLike) -> Path:
        """Write the standard binary 3DGS PLY (the layout of the Inria code); returns the path.

        The file is written beside the target and renamed into place, so an
        interrupted write never leaves a half file under the final name.
        """
        from plyfile import PlyData, PlyElement

        path = Path(path)
        k = self.sh.shape[1]
        fields = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
        fields += [f"f_rest_{i}" for i in range(3 * (k - 1))]
        fields += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
        rest = self.sh[:, 1:, :].transpose(0, 2, 1).reshape(self.num_gaussians, -1)  # channel-major
        cols = np.concatenate(
            [
                self.means,
                np.zeros_like(self.means),
                self.sh[:, 0, :],
                rest,
                self.opacity_logits[:, None],
                self.log_scales,
                self.quats,
            ],
            axis=1,
        ).astype(np.float32)
        table = np.empty(self.num_gaussians, dtype=[(f, "f4") for f in fields])
        for i, f in enumerate(fields):
            table[f] = cols[:, i]
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = private_sibling(path)
        PlyData([PlyElement.describe(table, "vertex")], text=False).write(str(tmp))
        replace_from(tmp, path)
        return path

