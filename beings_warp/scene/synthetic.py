"""Synthetic Gaussian scenes for tests, benchmarks and the built-in demo.

`random_scene` draws anisotropic, rotated Gaussians in a box; `demo_room`
builds a small textured room (floor, walls, a few coloured boxes) so that
`beings render` has something to show with no PLY at hand; `big_splat_room` is a
room of 9,080 large, mostly faint splats (an under-trained capture's, issue 39).
"""

from __future__ import annotations

import numpy as np

from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat, rotmat_to_quat, rotmats_to_quats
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


# The big-splat room's box (x, y, z) in metres, origin at the floor centre (`big_splat_room`'s default size), and its
# shelves: (centre, half sizes) of two blocks flanking an aisle along x, |y| < 1 m, and one across its far end
BIG_SPLAT_ROOM_SIZE = (8.0, 6.0, 3.0)
BIG_SPLAT_SHELVES = (((0.0, 1.5, 0.9), (3.0, 0.5, 0.9)), ((0.0, -1.5, 0.9), (3.0, 0.5, 0.9)), ((3.6, 0.0, 0.7), (0.3, 1.0, 0.7)))
BIG_SPLAT_SEARCH = ((-2.5, -0.5, 0.9), (2.5, 0.5, 1.5))  # a search box (lo, hi) in the aisle


def big_splat_room(
    num_gaussians: int = 9080,
    seed: int = 0,
    size: tuple[float, float, float] = BIG_SPLAT_ROOM_SIZE,
    median_sigma: float = 0.44,
    sigma_spread: float = 0.6,
    opaque_share: float = 0.1,
    translucent_opacity: tuple[float, float] = (0.005, 0.04),
    translucent_sigma: float = 2.5,
    clutter_share: float = 0.3,
    sh_degree: int = 3,
) -> GaussianScene:
    """A room of large splats standing in for an under-trained capture (issue 39's shop: 9,080 splats, SH degree 3,
    median largest sigma 0.44 m among the opaque ones), whose 64x48 views from its aisle have about 1,400 splats of
    alpha >= 1/255 over every pixel (docs/performance.md, "Scenes of large splats").

    Box [-L/2, L/2] x [-W/2, W/2] x [0, H] (`size`), z up. A share 1 - `clutter_share` of the splats lie on its six
    faces (means uniform by area, flat: the smallest axis along the face normal, the largest at a random angle in the
    face), the rest uniform inside the shelf blocks `BIG_SPLAT_SHELVES` (random rotations): a shop's aisle along x,
    searched over `BIG_SPLAT_SEARCH`. A share `opaque_share` of the splats is opaque, opacity U(0.5, 0.99), largest
    scale sigma with ln sigma ~ N(ln `median_sigma`, `sigma_spread`^2); the others are faint, opacity
    U(`translucent_opacity`), and `translucent_sigma` times larger (the same log-normal, scaled). The other two scales
    are sigma U(0.3, 1) and sigma U(0.05, 0.4) on the faces, sigma U(0.2, 1) each in the blocks. Colour: a smooth
    pattern per face, a hue per block, N(0, 0.08^2) noise, as the DC band; higher bands N(0, 0.1^2) (view-dependent
    noise). The same scene for the same arguments."""
    rng = np.random.default_rng(seed)
    g = int(num_gaussians)
    if g < 16:
        raise ValueError(f"big_splat_room: need at least 16 splats, got {g}")
    lx, ly, lz = (float(v) for v in size)
    n_clutter = round(g * clutter_share)
    n_faces = g - n_clutter
    # faces: (centre, u, v, extent u, extent v), normal u x v
    faces = [
        ((0, 0, 0), (1, 0, 0), (0, 1, 0), lx, ly), ((0, 0, lz), (0, 1, 0), (1, 0, 0), ly, lx),
        ((lx / 2, 0, lz / 2), (0, 1, 0), (0, 0, 1), ly, lz), ((-lx / 2, 0, lz / 2), (0, -1, 0), (0, 0, 1), ly, lz),
        ((0, ly / 2, lz / 2), (-1, 0, 0), (0, 0, 1), lx, lz), ((0, -ly / 2, lz / 2), (1, 0, 0), (0, 0, 1), lx, lz),
    ]  # fmt: skip
    areas = np.array([f[3] * f[4] for f in faces])
    face = rng.choice(len(faces), size=n_faces, p=areas / areas.sum())
    a, b = rng.uniform(-0.5, 0.5, n_faces), rng.uniform(-0.5, 0.5, n_faces)
    centre, u, v, su, sv = (np.array([f[k] for f in faces], dtype=np.float64)[face] for k in range(5))
    means = [centre + (a * su)[:, None] * u + (b * sv)[:, None] * v]
    angle = rng.uniform(0.0, np.pi, n_faces)  # the splat's long axis within the face
    e1 = np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v
    normal = np.cross(u, v)
    rots = [np.stack([e1, np.cross(normal, e1), normal], axis=2)]  # columns: the local axes
    shape = [np.column_stack([np.ones(n_faces), rng.uniform(0.3, 1.0, n_faces), rng.uniform(0.05, 0.4, n_faces)])]
    pattern = 0.5 + 0.35 * np.sin(2.0 * np.pi * (a[:, None] * (1 + face[:, None]) + np.array([0.0, 0.33, 0.67]) + 0.2 * b[:, None] * face[:, None]))
    colours = [pattern]
    # clutter: the shelf blocks, splats uniform inside each
    which = rng.integers(0, len(BIG_SPLAT_SHELVES), n_clutter)
    bc = np.array([blk[0] for blk in BIG_SPLAT_SHELVES])[which]
    bh = np.array([blk[1] for blk in BIG_SPLAT_SHELVES])[which]
    means.append(bc + rng.uniform(-1.0, 1.0, (n_clutter, 3)) * bh)
    q = rng.normal(size=(n_clutter, 4))
    rots.append(quat_to_rotmat(q / np.linalg.norm(q, axis=1, keepdims=True)))
    shape.append(np.column_stack([np.ones(n_clutter), rng.uniform(0.2, 1.0, (n_clutter, 2))]))
    block_rgb = np.array([(0.8, 0.25, 0.2), (0.2, 0.4, 0.85), (0.25, 0.75, 0.3)])[: len(BIG_SPLAT_SHELVES)]
    colours.append(block_rgb[which] * rng.uniform(0.7, 1.1, (n_clutter, 1)))
    means, rots, shape, rgb = (np.concatenate(x) for x in (means, rots, shape, colours))
    opaque = rng.uniform(size=g) < opaque_share
    sigma = np.exp(rng.normal(np.log(median_sigma), sigma_spread, g)) * np.where(opaque, 1.0, translucent_sigma)
    scales = np.maximum(shape * sigma[:, None], 1e-3)
    opacities = np.where(opaque, rng.uniform(0.5, 0.99, g), rng.uniform(*translucent_opacity, g))
    sh = rng.normal(0.0, 0.1, size=(g, num_sh_coeffs(sh_degree), 3))
    sh[:, 0, :] = (np.clip(rgb + rng.normal(0.0, 0.08, rgb.shape), 0.0, 1.0) - 0.5) / C0
    quats = rotmats_to_quats(rots)
    return GaussianScene.from_arrays(means, scales, quats, opacities, sh, source=f"<big_splat_room seed={seed}>")
