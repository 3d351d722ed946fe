"""Scenes of large splats (issue 39): early saturation (RenderConfig.saturate_below), the merge of large translucent
splats (RenderConfig.merge_large, lod.merge_large) and the synthetic big-splat room, each against a plain NumPy
reference written from the definitions, on fresh random inputs (the seed is in every failure message)."""

import numpy as np
import pytest
from reference_render import reference_project

from beings_warp import Camera, RenderConfig, Renderer
from beings_warp.kernels import composite
from beings_warp.render.camera import as_view_matrices
from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat
from beings_warp.scene.lod import LARGE_MERGE_OPACITY, merge_large
from beings_warp.scene.synthetic import BIG_SPLAT_ROOM_SIZE, BIG_SPLAT_SEARCH, big_splat_room, random_scene


def _seed() -> int:
    return int(np.random.SeedSequence().entropy % (2**31))


def saturating_reference(scene: GaussianScene, camera: Camera, viewmats: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """rgb (V, H, W, 3) and alpha (V, H, W) in float64 under the absorbing stop: per pixel, the Gaussians in depth order
    with alpha = min(0.99, o exp(-sigma)) (0 past sigma > 4.5 or below 1/255), C += alpha T c, T *= 1 - alpha, until
    the Gaussian that would take T below tau, which adds T c and ends the pixel with T = 0; black background."""
    wd, ht = camera.width, camera.height
    jj, ii = np.meshgrid(np.arange(wd) + 0.5, np.arange(ht) + 0.5)
    px, py = jj.ravel(), ii.ravel()
    rgbs, alphas = [], []
    for vm in np.asarray(viewmats, dtype=np.float64):
        pr = reference_project(scene, camera, vm)
        idx = np.flatnonzero(pr["keep"])
        idx = idx[np.argsort(pr["tz"][idx], kind="stable")]
        trans, col, done = np.ones(px.size), np.zeros((px.size, 3)), np.zeros(px.size, bool)
        for g in idx:
            qa, qb, qc = pr["conic"][g]
            dx, dy = px - pr["u"][g], py - pr["v"][g]
            sigma = 0.5 * (qa * dx * dx + qc * dy * dy) + qb * dx * dy
            alpha = np.minimum(0.99, pr["opacity"][g] * np.exp(-sigma))
            hit = ~done & (sigma >= 0) & (sigma <= 4.5) & (alpha >= 1 / 255)
            nxt = trans * (1 - alpha)
            absorb = hit & (nxt < tau)
            weight = np.where(absorb, trans, np.where(hit, alpha * trans, 0.0))
            col += weight[:, None] * pr["colour"][g]
            trans = np.where(absorb, 0.0, np.where(hit, nxt, trans))
            done |= absorb
        rgbs.append(np.minimum(col, 1.0).reshape(ht, wd, 3))
        alphas.append((1 - trans).reshape(ht, wd))
    return np.stack(rgbs), np.stack(alphas)


def _dense_scene(seed: int) -> GaussianScene:
    """Overlapping translucent splats in front of the cameras: most pixels saturate."""
    return random_scene(500, seed=seed, sh_degree=1, lo=(1.5, -2.0, -1.5), hi=(5.0, 2.0, 1.5), scale_range=(0.1, 0.6))


POSES = np.array([[0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.1, 0.25], [-0.2, 0.3, -0.1, -0.3]])


@pytest.mark.parametrize("tau", [0.02, 0.2])
def test_saturate_below_matches_the_absorbing_reference_on_every_compositor(device, tau):
    seed = _seed()
    scene = _dense_scene(seed)
    camera = Camera.from_fov(48, 36, 80.0)
    mats = as_view_matrices(POSES)
    ref_rgb, ref_alpha = saturating_reference(scene, camera, mats, tau)
    assert (ref_alpha == 1.0).mean() > 0.3, f"seed {seed}: too few pixels saturate to test the rule"
    images = {}
    for compositor in ("tiles", "pixels", "shared"):
        for tile in (8, 16):
            out = Renderer(scene, camera, device=device, config=RenderConfig(tile_size=tile, compositor=compositor, saturate_below=tau)).render(mats)
            rgb, alpha, _ = out.numpy()
            err = np.abs(rgb - ref_rgb)
            # a pixel whose T lands within float32 rounding of tau may end one Gaussian sooner or later than in float64
            assert err.mean() < 1e-3 and (err > 0.01).mean() < 5e-3, f"seed {seed}, {compositor} {tile}: mean {err.mean():.2g}, max {err.max():.3g}"
            assert (np.abs(alpha - ref_alpha) > 1e-3).mean() < 5e-3, f"seed {seed}, {compositor} {tile}: alpha"
            assert np.logical_xor(alpha == 1.0, ref_alpha == 1.0).mean() < 5e-3, f"seed {seed}, {compositor} {tile}: saturated pixels"
            images[(compositor, tile)] = rgb
    if device == "cpu":  # the CPU's builds agree bit for bit (no fast math there)
        first = images[("tiles", 16)]
        assert all(np.array_equal(first, img) for img in images.values()), f"seed {seed}: compositors differ"


def test_saturate_below_is_off_by_default_and_checked(one_device):
    seed = _seed()
    scene = _dense_scene(seed)
    camera = Camera.from_fov(32, 24, 80.0)
    mats = as_view_matrices(POSES[:2])
    plain = Renderer(scene, camera, device=one_device).render(mats).rgb.numpy()
    assert RenderConfig().saturate_below is None and composite.stop_rule(None) == (composite.PUBLISHED_STOP, False)
    tight = Renderer(scene, camera, device=one_device, config=RenderConfig(saturate_below=1e-4)).render(mats).rgb.numpy()
    # 1e-4 with absorbing: the Gaussian that crosses adds its T < 1e-4 / (1 - alpha) of light; the published rule drops it
    assert np.abs(tight - plain).max() < 0.02 and np.abs(tight - plain).mean() < 1e-4, f"seed {seed}"
    for bad in (0.0, -0.1, 0.6, "0.1"):
        with pytest.raises(ValueError, match="RenderConfig.saturate_below must be None or a transmittance in"):
            RenderConfig(saturate_below=bad)
    with pytest.raises(ValueError, match="saturate_below must lie in"):
        composite.composite_tiles(64, saturate_below=0.9)
    assert composite.composite_tiles(64, saturate_below=0.05) is composite.composite_tiles(64, saturate_below=0.05)
    assert composite.composite_tiles(64, saturate_below=0.05) is not composite.composite_tiles(64)
    assert composite.composite_tiles(64).key.startswith("composite_tiles_64") and "_sat0p05" in composite.composite_tiles(64, saturate_below=0.05).key


def large_merge_reference(scene: GaussianScene, ratio: float) -> tuple[dict, np.ndarray]:
    """Per group (class k, voxel ijk) of the translucent splats (o < 1/2; k = floor(log2(ratio s_max)), voxel
    floor(mu / 2^k)), the float64 moments: weights w = o pi s_2 s_3 (the two largest scales), mean, covariance
    sum w (Sigma + d d^T) / W, SH mean, and the opacity 1 - exp(-sum -ln(1 - o_i) A_i / A) with A the merged area
    (clipped to [1e-4, 0.99]); and the indices of the opaque splats."""
    o = scene.opacities.astype(np.float64)
    s = scene.scales.astype(np.float64)
    mu = scene.means.astype(np.float64)
    r = quat_to_rotmat(scene.quats.astype(np.float64))
    cov = np.einsum("gij,gj,gkj->gik", r, s**2, r)
    ss = np.sort(s, axis=1)
    area = np.pi * ss[:, 1] * ss[:, 2]
    groups: dict[tuple, list[int]] = {}
    for i in range(scene.num_gaussians):
        if o[i] < 0.5:
            k = int(np.floor(np.log2(ratio * s[i].max())))
            key = (k, *np.floor(mu[i] / 2.0**k).astype(int))
            groups.setdefault(key, []).append(i)
    want = {}
    for key, idx in groups.items():
        w = o[idx] * area[idx]
        m = (w[:, None] * mu[idx]).sum(0) / w.sum()
        d = mu[idx] - m
        sig = (w[:, None, None] * (cov[idx] + d[:, :, None] * d[:, None, :])).sum(0) / w.sum()
        sm = np.sort(np.sqrt(np.linalg.eigvalsh(sig)))
        depth = (-np.log1p(-o[idx]) * area[idx]).sum() / (np.pi * sm[1] * sm[2])
        want[key] = {
            "idx": idx,
            "mean": m,
            "cov": sig,
            "sh": (w[:, None, None] * scene.sh[idx]).sum(0) / w.sum(),
            "opacity": float(np.clip(1 - np.exp(-depth), 1e-4, 0.99)),
        }
    return want, np.flatnonzero(o >= 0.5)


def test_merge_large_matches_a_float64_reference():
    seed = _seed()
    rng = np.random.default_rng(seed)
    scene = random_scene(600, seed=seed, sh_degree=2, lo=(-1.0, -1.0, -1.0), hi=(1.5, 1.5, 1.0), scale_range=(0.05, 0.8))
    ratio = float(rng.choice([0.5, 1.0, 2.0]))
    merged = merge_large(scene, ratio)
    want, opaque = large_merge_reference(scene, ratio)
    assert merged.num_gaussians == len(want) + len(opaque) < scene.num_gaussians, f"seed {seed}"
    # opaque splats, and lone translucent ones, are kept bit for bit
    fields = ("means", "log_scales", "quats", "opacity_logits", "sh")
    rows = {np.concatenate([getattr(merged, f)[j].ravel() for f in fields]).tobytes(): j for j in range(merged.num_gaussians)}
    original = lambda i: np.concatenate([getattr(scene, f)[i].ravel() for f in fields]).tobytes()  # noqa: E731
    assert all(original(i) in rows for i in opaque), f"seed {seed}: an opaque splat was changed"
    assert all(original(g["idx"][0]) in rows for g in want.values() if len(g["idx"]) == 1), f"seed {seed}"
    # each merged group: its moments (found by its mean, which lies inside its voxel)
    m_mu = merged.means.astype(np.float64)
    r = quat_to_rotmat(merged.quats.astype(np.float64))
    m_cov = np.einsum("gij,gj,gkj->gik", r, merged.scales.astype(np.float64) ** 2, r)
    for key, g in want.items():
        if len(g["idx"]) == 1:
            continue
        j = int(np.argmin(np.linalg.norm(m_mu - g["mean"], axis=1)))
        np.testing.assert_allclose(m_mu[j], g["mean"], rtol=1e-5, atol=1e-5, err_msg=f"seed {seed} {key}")
        np.testing.assert_allclose(m_cov[j], g["cov"], rtol=2e-4, atol=1e-6, err_msg=f"seed {seed} {key}")
        np.testing.assert_allclose(merged.sh[j], g["sh"], rtol=1e-4, atol=1e-5, err_msg=f"seed {seed} {key}")
        assert merged.opacities[j] == pytest.approx(g["opacity"], rel=1e-4, abs=1e-6), f"seed {seed} {key}"
    for bad in (0.0, -1.0, "1"):
        with pytest.raises(ValueError, match="merge_large: ratio must be > 0"):
            merge_large(scene, bad)
    assert LARGE_MERGE_OPACITY == 0.5


def test_renderer_merge_large_draws_the_merged_scene(device):
    seed = _seed()
    scene = _dense_scene(seed)
    camera = Camera.from_fov(48, 36, 80.0)
    mats = as_view_matrices(POSES)
    for lod in (None, 2.0):
        config = RenderConfig(merge_large=1.0, lod_pixels=lod, saturate_below=0.05)
        via_option = Renderer(scene, camera, device=device, config=config)
        assert via_option.scene is scene  # the scene as given (caches, rebuilds); what is drawn is merged
        drawn = Renderer(merge_large(scene, 1.0), camera, device=device, config=RenderConfig(lod_pixels=lod, saturate_below=0.05))
        assert via_option.num_splats == drawn.num_splats
        if lod is None:
            assert drawn.num_splats < scene.num_gaussians, f"seed {seed}: nothing merged"
        a, b = via_option.render(mats).rgb.numpy(), drawn.render(mats).rgb.numpy()
        assert np.array_equal(a, b), f"seed {seed}, lod {lod}"
    for bad in (0.0, -1.0, 100.0, "1"):
        with pytest.raises(ValueError, match="RenderConfig.merge_large must be None or a voxel-to-splat ratio"):
            RenderConfig(merge_large=bad)


def test_big_splat_room_is_the_issue_scene():
    room = big_splat_room()
    assert room.num_gaussians == 9080 and room.sh_degree == 3
    opaque = room.opacities >= 0.5
    assert 0.05 < opaque.mean() < 0.2
    assert np.median(room.scales[opaque].max(axis=1)) == pytest.approx(0.44, rel=0.08)
    lo, hi = np.array(BIG_SPLAT_SEARCH[0]), np.array(BIG_SPLAT_SEARCH[1])
    size = np.array(BIG_SPLAT_ROOM_SIZE)
    box_lo, box_hi = np.array([-size[0] / 2, -size[1] / 2, 0.0]) - 1e-5, np.array([size[0] / 2, size[1] / 2, size[2]]) + 1e-5
    inside = np.all((room.means >= box_lo) & (room.means <= box_hi), axis=1)
    assert inside.all() and np.all(lo < hi) and np.all(np.abs(lo[:2]) < size[:2] / 2)
    again = big_splat_room()
    assert np.array_equal(again.means, room.means) and np.array_equal(again.sh, room.sh)  # the same scene every time
    assert not np.array_equal(big_splat_room(seed=1).means, room.means)
    with pytest.raises(ValueError, match="at least 16 splats"):
        big_splat_room(num_gaussians=4)


def test_the_navigator_draws_its_rollouts_with_the_large_splat_options(tmp_path, monkeypatch):
    """`beings run --prediction-saturate 0.05 --prediction-merge-large 0.5` reaches the navigator's rollout renderer
    (with and without the level of detail), and only that one: the robot's own views keep the published rule."""
    from beings_warp import Camera, Navigator
    from beings_warp.cli import parse
    from beings_warp.device import resolve_device
    from beings_warp.scene.synthetic import random_scene

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    config = parse(["run", "--device", "cpu", "--prediction-saturate", "0.05", "--prediction-merge-large", "0.5"]).navigator_config(resolve_device("cpu"))
    assert (config.prediction_saturate, config.prediction_merge_large, config.prediction_lod) == (0.05, 0.5, 2.0)
    scene = random_scene(300, seed=1, lo=(-2.0, -2.0, 0.2), hi=(2.0, 2.0, 2.0))
    lo, hi = np.array([-1.0, -1.0, 0.8]), np.array([1.0, 1.0, 1.4])
    from dataclasses import replace

    for cfg in (config, replace(config, prediction_lod=None)):
        nav = Navigator(scene, np.zeros((48, 64, 3)), Camera.from_fov(64, 48), lo, hi, cfg, device="cpu")
        rollouts, own = nav.rollout_renderer.config, nav.renderer.config
        assert (rollouts.saturate_below, rollouts.merge_large, rollouts.lod_pixels) == (0.05, 0.5, cfg.prediction_lod)
        assert (own.saturate_below, own.merge_large, own.lod_pixels) == (None, None, None)
