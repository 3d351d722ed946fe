"""VLAD similarity kernels against NumPy float64 references, and the torch extractor seam."""

import numpy as np
import pytest
import warp as wp

from beings_warp.navigation.similarity import (
    TorchExtractor,
    VladConfig,
    VladExtractor,
    dissimilarity,
    kmeans,
)


def _reference_descriptors(rgb: np.ndarray, cfg: VladConfig) -> np.ndarray:
    """Plain float64 version of image_gradients + cell_histograms + finish_patches."""
    v, h, w, _ = rgb.shape
    g = rgb.astype(np.float64) @ [0.299, 0.587, 0.114]
    gp = np.pad(g, ((0, 0), (1, 1), (1, 1)), mode="edge")
    gx = gp[:, 1:-1, 2:] - gp[:, 1:-1, :-2]
    gy = gp[:, 2:, 1:-1] - gp[:, :-2, 1:-1]
    mag = np.hypot(gx, gy)
    ori = np.mod(np.arctan2(gy, gx), 2 * np.pi)
    py, px = (h - cfg.patch) // cfg.stride + 1, (w - cfg.patch) // cfg.stride + 1
    out = np.zeros((v, py * px, cfg.local_dim))  # SIFT dims, then 3 chromaticity dims
    half = cfg.patch / 2
    di, dj = np.meshgrid(np.arange(cfg.patch), np.arange(cfg.patch), indexing="ij")
    win = np.exp(-((dj + 0.5 - half) ** 2 + (di + 0.5 - half) ** 2) / (2 * half * half))
    cell = (di * cfg.cells // cfg.patch) * cfg.cells + dj * cfg.cells // cfg.patch
    for a in range(v):
        for y in range(py):
            for x in range(px):
                m = mag[a, y * cfg.stride : y * cfg.stride + cfg.patch, x * cfg.stride : x * cfg.stride + cfg.patch] * win
                o = ori[a, y * cfg.stride : y * cfg.stride + cfg.patch, x * cfg.stride : x * cfg.stride + cfg.patch]
                b = o / (2 * np.pi) * cfg.bins
                b0 = np.floor(b).astype(int)
                frac = b - b0
                b0 %= cfg.bins
                d = np.zeros(cfg.local_dim - 3)
                np.add.at(d, cell * cfg.bins + b0, m * (1 - frac))
                np.add.at(d, cell * cfg.bins + (b0 + 1) % cfg.bins, m * frac)
                if m.sum() < cfg.min_energy:
                    continue
                d /= max(np.linalg.norm(d), 1e-6)
                d = np.minimum(d, 0.2)
                sift = d / max(np.linalg.norm(d), 1e-6)
                c = (rgb[a, y * cfg.stride : y * cfg.stride + cfg.patch, x * cfg.stride : x * cfg.stride + cfg.patch] * win[..., None]).sum((0, 1))
                out[a, y * px + x] = np.concatenate([sift, cfg.colour_weight * (c / c.sum() - 1 / 3)])
    return out


def _reference_vlad(desc: np.ndarray, vocab: np.ndarray) -> np.ndarray:
    v, n, dim = desc.shape
    out = np.zeros((v, len(vocab) * dim))
    for a in range(v):
        valid = np.linalg.norm(desc[a], axis=1) > 0
        x = desc[a][valid]
        nn = np.argmin(((x[:, None] - vocab[None]) ** 2).sum(-1), axis=1)
        blocks = np.zeros((len(vocab), dim))
        for k in range(len(vocab)):
            r = (x[nn == k] - vocab[k]).sum(0)
            blocks[k] = r / np.linalg.norm(r) if np.linalg.norm(r) > 0 else 0
        vec = blocks.ravel()
        out[a] = vec / np.linalg.norm(vec) if np.linalg.norm(vec) > 0 else vec
    return out


def _images(rng, v=3, h=40, w=48):
    img = rng.uniform(0, 1, (v, h, w, 3)) * 0.3
    yy, xx = np.mgrid[0:h, 0:w]
    for a in range(v):  # smooth structure plus noise, so gradients have directions
        img[a] += 0.5 + 0.3 * np.sin(xx / rng.uniform(2, 6) + a)[..., None] * np.cos(yy / rng.uniform(2, 6))[..., None]
    return np.clip(img, 0, 1).astype(np.float32)


@pytest.mark.parametrize("bins", [8, 5])
def test_patch_descriptors_match_reference(device, bins):
    rng = np.random.default_rng()
    cfg = VladConfig(patch=16, stride=8, cells=2, words=4, bins=bins)
    ex = VladExtractor(np.zeros((4, cfg.local_dim)), cfg, device)
    rgb = _images(rng)
    desc = ex.local_descriptors(wp.array(rgb, dtype=float, device=device)).numpy()
    ref = _reference_descriptors(rgb, cfg)
    np.testing.assert_allclose(desc, ref, atol=2e-4)
    assert (np.linalg.norm(ref, axis=2) > 0).mean() > 0.9


def test_vlad_and_dissimilarity_match_reference(device):
    rng = np.random.default_rng()
    cfg = VladConfig(patch=16, stride=4, cells=2, words=6)
    rgb = _images(rng, v=4)
    ref_desc = _reference_descriptors(rgb, cfg)
    # the vocabulary from other images: fitted on these, a word's residual sum is near zero by construction
    # (its centre is their mean) and its intra-normalisation then amplifies float32 rounding (2 % of seeds failed)
    fit = _reference_descriptors(_images(rng, v=4), cfg).reshape(-1, cfg.local_dim)
    vocab = kmeans(fit[np.linalg.norm(fit, axis=1) > 0], 6, 20, 0)
    ex = VladExtractor(vocab, cfg, device)
    vlad = ex.describe(wp.array(rgb, dtype=float, device=device))
    ref = _reference_vlad(ref_desc, vocab)
    np.testing.assert_allclose(vlad.numpy(), ref, atol=2e-3)
    d = dissimilarity(vlad[:1], vlad).numpy()
    np.testing.assert_allclose(d, np.clip((1 - ref @ ref[0]) / 2, 0, 1), atol=2e-3)
    assert d[0] == pytest.approx(0.0, abs=1e-5) and (d[1:] > 0.01).all() and (d <= 1).all()


def test_kmeans_finds_separated_clusters():
    rng = np.random.default_rng()
    centres = rng.normal(0, 10, (4, 3))
    x = np.concatenate([c + rng.normal(0, 0.1, (50, 3)) for c in centres])
    found = kmeans(x, 4, 50, seed=1)
    dist = np.linalg.norm(found[:, None] - centres[None], axis=2)
    assert np.all(dist.min(axis=0) < 0.1)
    np.testing.assert_array_equal(kmeans(x, 4, 50, seed=1), found)  # deterministic for a seed


def _tiny_module(torch):
    class Tiny(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = torch.nn.Conv2d(3, 8, 3, stride=2)

        def forward(self, x):
            return torch.relu(self.conv(x))  # (V, 8, h, w): average-pooled by the extractor

    torch.manual_seed(int(np.random.default_rng().integers(1 << 30)))
    return Tiny().eval()


def _check_extractor(torch, ex, model, device):
    """The extractor's unit descriptors against the module's own output (float64 reference of the pooling)."""
    rgb = _images(np.random.default_rng(), v=3)
    f = ex.describe(wp.array(rgb, dtype=float, device=device))
    with torch.no_grad():
        ref = model(torch.from_numpy(rgb).permute(0, 3, 1, 2)).double().mean(dim=(2, 3))
    ref = (ref / ref.norm(dim=1, keepdim=True)).numpy()
    np.testing.assert_allclose(wp.to_torch(f).cpu().numpy(), ref, atol=1e-5)
    d = dissimilarity(f[:1], f).numpy()
    assert d[0] == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(d, (1.0 - ref @ ref[0]) / 2.0, atol=1e-6)  # D of the float64 reference (views can be near-equal)
    one = ex.describe(wp.array(rgb[:1], dtype=float, device=device))  # the goal image: a batch of one
    np.testing.assert_allclose(wp.to_torch(one).cpu().numpy(), ref[:1], atol=1e-5)


def test_torch_extractor_plugs_in(device, tmp_path):
    """An exported program (.pt2, torch.export) with a dynamic batch, from disk and as an object; a view size
    other than the export's and a file that is no module fail with one error each."""
    torch = pytest.importorskip("torch")
    model = _tiny_module(torch)
    rgb = _images(np.random.default_rng(), v=2)  # (2, H, W, 3)
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).contiguous()
    program = torch.export.export(model, (x,), dynamic_shapes={"x": {0: torch.export.Dim("views")}})
    path = tmp_path / "tiny.pt2"
    torch.export.save(program, str(path))
    for ex in (TorchExtractor.load(path, device), TorchExtractor(program, device)):
        _check_extractor(torch, ex, model, device)
    h, w = rgb.shape[1] // 2, rgb.shape[2] // 2
    small = wp.array(np.ascontiguousarray(rgb[:, :h, :w]), dtype=float, device=device)
    with pytest.raises(ValueError, match=rf"descriptor module failed on images \(V, 3, H, W\) = \(2, 3, {h}, {w}\)"):
        TorchExtractor(program, device).describe(small)
    for name, text in (("bad.pt2", "not a module"), ("bad.pt", "not torchscript")):
        bad = tmp_path / name
        bad.write_text(text)
        with pytest.raises(ValueError, match=rf"{name}: not a torch.export \(.pt2\) or TorchScript module"):
            TorchExtractor.load(bad, device)
    import zipfile

    archive = tmp_path / "other.pt2"  # a zip archive, but no exported program
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("notes.txt", "not a module")
    with pytest.raises(ValueError, match=r"other.pt2: not a loadable torch.export \(.pt2\) module"):
        TorchExtractor.load(archive, device)
    with pytest.raises(ValueError, match="no such module file"):
        TorchExtractor.load(tmp_path / "missing.pt2", device)


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_torch_extractor_reads_torchscript(device, tmp_path):
    """TorchScript files (torch.jit.save, deprecated by torch 2.13) still load."""
    torch = pytest.importorskip("torch")
    model = _tiny_module(torch)
    path = tmp_path / "tiny.pt"
    torch.jit.save(torch.jit.script(model), str(path))
    _check_extractor(torch, TorchExtractor.load(path, device), model, device)


def test_cpu_threads_give_the_same_descriptors(cpu_only):
    rng = np.random.default_rng()
    cfg = VladConfig(patch=16, stride=4, cells=2, words=6)
    rgb = wp.array(_images(rng, v=13), dtype=float, device="cpu")
    vocab = rng.normal(0, 0.3, (6, cfg.local_dim))
    one = VladExtractor(vocab, cfg, "cpu", cpu_threads=1)
    three = VladExtractor(vocab, cfg, "cpu", cpu_threads=3)
    from beings_warp.device import view_chunks

    assert view_chunks(13, three.cpu_threads) == [(0, 4), (4, 8), (8, 13)]
    np.testing.assert_array_equal(one.local_descriptors(rgb).numpy(), three.local_descriptors(rgb).numpy())
    np.testing.assert_array_equal(one.describe(rgb).numpy(), three.describe(rgb).numpy())
    with pytest.raises(ValueError, match="cpu_threads"):
        VladExtractor(vocab, cfg, "cpu", cpu_threads=0)


def test_cache_keys_change_with_the_kernels_code(monkeypatch):
    import beings_warp.navigation.similarity as similarity
    from beings_warp.render.camera import Camera
    from beings_warp.scene.synthetic import random_scene

    scene, cam = random_scene(20, seed=1), Camera.from_fov(64, 48, 90.0)
    now = similarity.vocabulary_cache_path(scene, cam, VladConfig())
    assert now == similarity.vocabulary_cache_path(scene, cam, VladConfig())
    monkeypatch.setattr(similarity, "_kernel_code_hash", lambda: b"other kernels")
    assert similarity.vocabulary_cache_path(scene, cam, VladConfig()) != now
