"""Level of detail: merged Gaussians match moment-matched float64 references, and render like the original."""

import numpy as np
import pytest

from beings_warp import Camera, Renderer
from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat, rotmats_to_quats
from beings_warp.scene.lod import merge_voxels
from beings_warp.scene.synthetic import demo_room, random_scene


def covariances(scene: GaussianScene) -> np.ndarray:
    r = quat_to_rotmat(scene.quats.astype(np.float64))
    s = scene.scales.astype(np.float64)
    return np.einsum("gij,gj,gkj->gik", r, s**2, r)


def test_rotation_matrices_to_quaternions_round_trip():
    rng = np.random.default_rng()
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:5] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0.6, 0.8, 0]]  # every branch
    back = rotmats_to_quats(quat_to_rotmat(q))
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)  # same rotation (q ~ -q)
    np.testing.assert_allclose(quat_to_rotmat(back), quat_to_rotmat(q), atol=1e-12)


def test_merged_voxels_match_a_float64_moment_reference():
    rng = np.random.default_rng()
    scene = random_scene(400, seed=int(rng.integers(1 << 30)), sh_degree=2)
    voxel = 0.7
    merged = merge_voxels(scene, voxel)
    keys = np.floor(scene.means.astype(np.float64) / voxel).astype(int)
    groups: dict[tuple, list[int]] = {}
    for i, k in enumerate(map(tuple, keys)):
        groups.setdefault(k, []).append(i)
    assert merged.num_gaussians == len(groups) < scene.num_gaussians
    cov = covariances(scene)
    o = scene.opacities.astype(np.float64)
    s = np.sort(scene.scales.astype(np.float64), axis=1)
    area = np.pi * s[:, 1] * s[:, 2]
    mkeys = {tuple(np.floor(mu / voxel).astype(int)): j for j, mu in enumerate(merged.means.astype(np.float64))}
    mcov = covariances(merged)
    for k, idx in groups.items():
        j = mkeys[k]  # the merged mean stays inside its voxel (a convex combination)
        w = o[idx] * area[idx]
        mu = (w[:, None] * scene.means[idx]).sum(0) / w.sum()
        d = scene.means[idx] - mu
        sig = (w[:, None, None] * (cov[idx] + d[:, :, None] * d[:, None, :])).sum(0) / w.sum()
        np.testing.assert_allclose(merged.means[j], mu, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(mcov[j], sig, rtol=2e-4, atol=1e-6)
        np.testing.assert_allclose(merged.sh[j], (w[:, None, None] * scene.sh[idx]).sum(0) / w.sum(), rtol=1e-4, atol=1e-5)
        if len(idx) == 1:  # a lone Gaussian is kept bit for bit
            i = idx[0]
            assert merged.means[j].tobytes() == scene.means[i].tobytes() and merged.opacity_logits[j] == scene.opacity_logits[i]
        else:
            ms = np.sort(merged.scales[j].astype(np.float64))
            want = min(0.99, (o[idx] * area[idx]).sum() / (np.pi * ms[1] * ms[2]))
            assert merged.opacities[j] == pytest.approx(max(want, 1e-4), rel=1e-4)
    with pytest.raises(ValueError, match="voxel"):
        merge_voxels(scene, 0.0)


def test_merged_room_renders_like_the_room_at_low_resolution(one_device):
    room = demo_room(seed=0, spacing=0.05)
    merged = merge_voxels(room, 0.1)
    assert merged.num_gaussians < 0.5 * room.num_gaussians
    cam = Camera.from_fov(64, 48, 90.0)
    poses = np.array([[0.0, 0.0, 1.2, 0.3], [-1.5, 1.0, 1.0, -0.8], [1.0, -1.5, 1.5, 2.2]])
    full = Renderer(room, cam, device=one_device).render(poses).numpy()[0]
    lod = Renderer(merged, cam, device=one_device).render(poses).numpy()[0]
    assert np.abs(full - lod).mean() < 0.04
    assert np.abs(full.mean(axis=(1, 2)) - lod.mean(axis=(1, 2))).max() < 0.03  # same brightness per view


def _levels_reference(stack, eye: np.ndarray, tau: float, f: float) -> list[np.ndarray]:
    """float64 reference of the renderer's level choice: per level, the mask of its Gaussians drawn from `eye`
    (each cell of side C from the coarsest level whose voxel projects to <= tau pixels at the cell's nearest
    possible distance); also returns how close any cell came to a level boundary (relative)."""
    cell, v1, n = stack.cell, stack.base_voxel, len(stack.levels)
    masks, margin = [], np.inf
    for level, s in enumerate(stack.levels):
        centre = (np.floor(s.means.astype(np.float64) / cell) + 0.5) * cell
        x = (np.linalg.norm(centre - eye, axis=1) - cell * np.sqrt(3) / 2) * tau / (f * v1)
        want = np.where(x >= 1, np.minimum(np.floor(np.log2(np.maximum(x, 1e-300))) + 1, n - 1), 0)
        masks.append(want == level)
        edges = 2.0 ** np.arange(n - 1)  # x at which the choice changes
        margin = min(margin, float(np.min(np.abs(x[:, None] / edges[None] - 1))))
    return masks, margin


def test_screen_space_lod_draws_each_cell_at_its_level(device):
    """RenderConfig(lod_pixels=tau): every view equals the render of exactly the Gaussians the float64 rule picks
    (per cell, one level), and near and far views use different levels."""
    from beings_warp import RenderConfig
    from beings_warp.scene.gaussians import GaussianScene
    from beings_warp.scene.lod import level_stack

    rng = np.random.default_rng()
    scene = random_scene(3000, seed=int(rng.integers(1 << 30)), sh_degree=1, lo=(2.0, -1.0, -0.5), hi=(5.0, 1.0, 0.5), scale_range=(0.01, 0.06))
    cam = Camera.from_fov(64, 48, 90.0)
    tau, voxel, merges = 4.0, 0.25, 2  # per metre tau / (f v1) = 0.5: level 1 from ~2.4 m, level 2 from ~4.4 m
    config = RenderConfig(lod_pixels=tau, lod_voxel=voxel, lod_levels=merges)
    lod = Renderer(scene, cam, device=device, config=config)
    assert lod.levels.cell == pytest.approx(0.5) and len(lod.levels.levels) == 3
    assert lod.num_splats == sum(s.num_gaussians for s in lod.levels.levels) > scene.num_gaussians
    stack = level_stack(scene, voxel, merges)
    poses = np.array([[rng.uniform(-2.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.4)] for _ in range(6)])
    poses[0] = [1.2, 0.0, 0.0, 0.0]  # near: mostly level 0
    out = lod.render(poses)
    got = out.rgb.numpy()
    used, checked, records = set(), 0, 0
    for v, pose in enumerate(poses):
        masks, margin = _levels_reference(stack, pose[:3], tau, cam.fx)
        used |= {level for level, m in enumerate(masks) if m.any()}
        picked = GaussianScene.concatenate([s.subset(m) for s, m in zip(stack.levels, masks) if m.any()])
        ref = Renderer(picked, cam, device=device).render(pose[None])
        records += ref.num_records
        if margin < 1e-4:  # a cell at a level boundary: float32 may pick the other side
            continue
        checked += 1
        np.testing.assert_allclose(got[v], ref.rgb.numpy()[0], atol=2e-4)
    assert checked >= 4
    assert used == {0, 1, 2}
    if checked == len(poses):
        assert out.num_records == records
    full = Renderer(scene, cam, device=device).render(poses)
    assert out.num_records < 0.8 * full.num_records  # the far cells cost less


def test_lod_options_are_checked():
    from beings_warp import RenderConfig

    for bad in ({"lod_pixels": 0.0}, {"lod_pixels": float("nan")}, {"lod_voxel": -0.1}, {"lod_levels": 0}, {"lod_levels": 2.5}):
        with pytest.raises(ValueError, match="RenderConfig.lod_"):
            RenderConfig(**bad)
