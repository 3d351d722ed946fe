"""Synthetic Gaussian scenes for tests, benchmarks and the built-in demo.

`random_scene` draws anisotropic, rotated Gaussians in a box; `demo_room`
builds a small textured room (floor, walls, a few coloured boxes) so that
`beings render` has something to show with no PLY at hand.
"""

from __future__ import annotations

import numpy as np

from beings_warp.scene.gaussians import GaussianScene, rotmat_to_quat
from beings_warp.scene.sh import C0, num_sh_coeffs


def random_scene(
    num_gaussians: int,
    seed: int = 0,
    sh_degree: int = 0,
    lo=(1.0, -2.5, -1.5),
    hi=(6.0, 2.5, 1.5),
    scale_range=(0.03, 0.3),
) -> GaussianScene:
    """G Gaussians uniform in the box [lo, hi]: log-uniform anisotropic scales, random rotations,
    opacities in (0.05, 0.99), SH DC ~ N(0, 0.8^2), higher bands ~ N(0, 0.25^2)."""
    rng = np.random.default_rng(seed)
    g = int(num_gaussians)
    means = rng.uniform(lo, hi, size=(g, 3))
    scales = np.exp(rng.uniform(np.log(scale_range[0]), np.log(scale_range[1]), size=(g, 3)))
    quats = rng.normal(size=(g, 4))
    opacities = rng.uniform(0.05, 0.99, size=g)
    sh = rng.normal(0.0, 0.25, size=(g, num_sh_coeffs(sh_degree), 3))
    sh[:, 0, :] = rng.normal(0.0, 0.8, size=(g, 3))
    return GaussianScene.from_arrays(means, scales, quats, opacities, sh, source=f"<random_scene seed={seed}>")


def _surface(rng, centre, axis_u, axis_v, size_u, size_v, spacing, colour_fn, thickness=0.01) -> dict:
    """Flat Gaussians tiling a rectangle centre + a u + b v, |a| <= size_u/2, |b| <= size_v/2."""
    nu, nv = max(1, int(size_u / spacing)), max(1, int(size_v / spacing))
    a = (np.arange(nu) + 0.5) / nu - 0.5
    b = (np.arange(nv) + 0.5) / nv - 0.5
    aa, bb = np.meshgrid(a * size_u, b * size_v, indexing="ij")
    aa, bb = aa.ravel(), bb.ravel()
    u, v = np.asarray(axis_u, float), np.asarray(axis_v, float)
    n = np.cross(u, v)
    means = np.asarray(centre, float) + aa[:, None] * u + bb[:, None] * v
    means += rng.normal(0, spacing * 0.05, means.shape)
    rot = np.stack([u, v, n], axis=1)  # columns: local x, y, z axes
    q = np.tile(rotmat_to_quat(rot), (len(means), 1))
    scales = np.tile([spacing * 0.7, spacing * 0.7, thickness], (len(means), 1))
    rgb = np.clip(colour_fn(aa / size_u + 0.5, bb / size_v + 0.5), 0.0, 1.0)
    return {"means": means, "scales": scales, "quats": q, "rgb": rgb}


def demo_room(seed: int = 0, size: float = 6.0, height: float = 2.5, spacing: float = 0.06) -> GaussianScene:
    """A closed size x size x height room, z up, origin at the floor centre: checker floor,
    four walls with distinct stripe and gradient patterns, and three coloured boxes."""
    rng = np.random.default_rng(seed)
    h, s = height, size
    parts = []
    checker = lambda a, b: 0.25 + 0.5 * ((np.floor(a * 12) + np.floor(b * 12)) % 2)[:, None] * np.ones(3)  # noqa: E731
    parts.append(_surface(rng, (0, 0, 0), (1, 0, 0), (0, 1, 0), s, s, spacing, checker))
    parts.append(_surface(rng, (0, 0, h), (0, 1, 0), (1, 0, 0), s, s, spacing, lambda a, b: 0.8 * np.ones((len(a), 3))))
    wall_colours = [
        lambda a, b: np.stack([0.9 * np.ones_like(a), 0.3 + 0.5 * (np.sin(a * 20) > 0), 0.2 * np.ones_like(a)], 1),
        lambda a, b: np.stack([0.2 + 0.6 * a, 0.3 * np.ones_like(a), 0.9 - 0.6 * b], 1),
        lambda a, b: np.stack([0.2 * np.ones_like(a), 0.7 * (np.cos(b * 25) > 0) + 0.2, 0.4 + 0.4 * a], 1),
        lambda a, b: np.stack([0.5 + 0.4 * (np.sin(a * 9) * np.sin(b * 9) > 0), 0.5 * a, 0.6 * np.ones_like(a)], 1),
    ]
    for k, (cx, cy, ux, uy) in enumerate([(s / 2, 0, 0, 1), (0, s / 2, -1, 0), (-s / 2, 0, 0, -1), (0, -s / 2, 1, 0)]):
        parts.append(_surface(rng, (cx, cy, h / 2), (ux, uy, 0), (0, 0, 1), s, h, spacing, wall_colours[k]))
    for bx, by, colour in [(1.2, 1.0, (0.9, 0.1, 0.1)), (-1.0, -1.3, (0.1, 0.3, 0.9)), (1.5, -1.5, (0.1, 0.8, 0.2))]:
        w, bh = 0.5, 1.5
        solid = lambda a, b, c=colour: np.tile(c, (len(a), 1)) * (0.8 + 0.2 * b)[:, None]  # noqa: E731
        for cx, cy, ux, uy in [(w / 2, 0, 0, 1), (0, w / 2, -1, 0), (-w / 2, 0, 0, -1), (0, -w / 2, 1, 0)]:
            parts.append(_surface(rng, (bx + cx, by + cy, bh / 2), (ux, uy, 0), (0, 0, 1), w, bh, spacing, solid))
        parts.append(_surface(rng, (bx, by, bh), (1, 0, 0), (0, 1, 0), w, w, spacing, solid))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    sh = ((cat["rgb"] - 0.5) / C0)[:, None, :]
    opac = np.full(len(cat["means"]), 0.95)
    return GaussianScene.from_arrays(cat["means"], cat["scales"], cat["quats"], opac, sh, source=f"<demo_room seed={seed}>")
