"""Image dissimilarity D(I_g, I) in [0, 1] (and Q = 1 - D) for whole batches of views.

The default is a weight-free VLAD (docs/design.md): dense SIFT-like patch
descriptors, a vocabulary of K visual words fitted by k-means on renders of
the scene itself (cached per scene), residual aggregation with intra- and L2
normalisation, and D = (1 - cos) / 2. Everything per view runs in Warp on the
renders' device (kernels/descriptors.py).

A learned extractor plugs in through `TorchExtractor`: any torch module that
maps images (V, 3, H, W) in [0, 1] to global descriptors (V, C) (or feature
maps (V, C, h, w), average-pooled), e.g. a DINO / AnyLoc checkpoint loaded
from disk by the user (`TorchExtractor.load`: torch.export .pt2 or TorchScript),
given to `Navigator(..., extractor=...)`.
"""

from __future__ import annotations

import functools
import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import warp as wp

from beings_warp.atomic import private_sibling, replace_from
from beings_warp.checks import check_int, check_number
from beings_warp.device import cpu_thread_count, resolve_device, run_chunks, view_chunks
from beings_warp.kernels import descriptors as dk
from beings_warp.render.renderer import RenderConfig


class Extractor(Protocol):
    """Global descriptors of a batch of RGB views (V, H, W, 3) on a device: unit rows (V, C)."""

    def describe(self, rgb: wp.array) -> wp.array: ...


@dataclass(frozen=True)
class VladConfig:
    patch: int = 24  # descriptor window, pixels
    stride: int = 4  # window spacing, pixels
    cells: int = 3  # cells x cells spatial bins per window
    bins: int = 8  # orientation bins
    words: int = 16  # vocabulary size K
    min_energy: float = 0.5  # windows with less weighted gradient magnitude are ignored
    colour_weight: float = 2.0  # weight of the 3 chromaticity dims appended to each patch descriptor
    fit_views: int = 160  # renders used to fit the vocabulary
    kmeans_iters: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("patch", "stride", "cells", "bins", "words", "fit_views", "kmeans_iters"):
            check_int("VladConfig", name, getattr(self, name), 1)
        check_number("VladConfig", "min_energy", self.min_energy, 0.0)
        check_number("VladConfig", "colour_weight", self.colour_weight, 0.0)
        check_int("VladConfig", "seed", self.seed, 0)
        if self.patch % self.cells:
            raise ValueError(f"VladConfig.patch ({self.patch}) must be a multiple of cells ({self.cells})")

    @property
    def local_dim(self) -> int:
        return self.cells * self.cells * self.bins + 3


def kmeans(x: np.ndarray, k: int, iters: int, seed: int) -> np.ndarray:
    """Lloyd's k-means with k-means++ seeding (float64, deterministic for a seed) -> centres (k, d)."""
    rng = np.random.default_rng(seed)
    x = np.asarray(x, dtype=np.float64)
    if len(x) < k:
        raise ValueError(f"k-means needs at least k={k} descriptors, got {len(x)}")
    centres = [x[rng.integers(len(x))]]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else None
        centres.append(x[rng.choice(len(x), p=p)])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(1))
    c = np.array(centres)
    for _ in range(iters):
        dist = (x**2).sum(1)[:, None] - 2 * x @ c.T + (c**2).sum(1)[None]
        a = np.argmin(dist, axis=1)
        new = np.array([x[a == j].mean(0) if np.any(a == j) else c[j] for j in range(k)])
        if np.allclose(new, c):
            break
        c = new
    return c


class VladExtractor:
    """Weight-free VLAD descriptors in Warp: describe(rgb (V, H, W, 3)) -> unit rows (V, K * local_dim)."""

    def __init__(
        self, vocabulary: np.ndarray, config: VladConfig = VladConfig(), device: str | None = None, cpu_threads: int | None = None
    ) -> None:
        self.config = config
        self.device = resolve_device(device)
        vocab = np.asarray(vocabulary, dtype=np.float32)
        if vocab.shape != (config.words, config.local_dim):
            raise ValueError(f"vocabulary must have shape ({config.words}, {config.local_dim}), got {vocab.shape}")
        self.vocabulary = vocab
        self._vocab = wp.array(vocab, dtype=float, device=self.device)
        self._window = wp.empty((config.patch, config.patch), dtype=float, device=self.device)
        wp.launch(dk.gaussian_window, dim=(config.patch, config.patch), inputs=[config.patch], outputs=[self._window], device=self.device)
        self.cpu_threads = cpu_thread_count(self.device, cpu_threads)  # on "cpu", views are split over this many threads
        self._pool = ThreadPoolExecutor(self.cpu_threads) if self.cpu_threads > 1 else None

    @property
    def dim(self) -> int:
        return self.config.words * self.config.local_dim

    def _in_parallel(self, job, num_views: int) -> None:
        """job(a, b) for every chunk of views, on the thread pool when there is more than one chunk."""
        run_chunks(self._pool, job, view_chunks(num_views, self.cpu_threads))

    def _patch_grid(self, rgb: wp.array) -> tuple[int, int]:
        """(rows, columns) of descriptor windows on views rgb (V, H, W, 3)."""
        cfg = self.config
        h, w = rgb.shape[1], rgb.shape[2]
        if h < cfg.patch or w < cfg.patch:
            raise ValueError(f"views of {w}x{h} are smaller than the descriptor patch ({cfg.patch} px)")
        return (h - cfg.patch) // cfg.stride + 1, (w - cfg.patch) // cfg.stride + 1

    def local_descriptors(self, rgb: wp.array) -> wp.array:
        """Patch descriptors (V, N, local_dim) of views rgb (V, H, W, 3)."""
        py, px = self._patch_grid(rgb)
        desc = wp.empty((rgb.shape[0], py * px, self.config.local_dim), dtype=float, device=self.device)
        self._in_parallel(lambda a, b: self._local_into(rgb[a:b], desc[a:b]), rgb.shape[0])
        return desc

    def _local_into(self, rgb: wp.array, desc: wp.array) -> None:
        cfg, d = self.config, self.device
        v, h, w = rgb.shape[0], rgb.shape[1], rgb.shape[2]
        if v == 0:
            return
        mag = wp.empty((v, h, w), dtype=float, device=d)
        ori_bin = wp.empty((v, h, w), dtype=int, device=d)
        ori_frac = wp.empty((v, h, w), dtype=float, device=d)
        wp.launch(dk.image_gradients, dim=(v, h, w), inputs=[rgb, cfg.bins], outputs=[mag, ori_bin, ori_frac], device=d)
        py, px = self._patch_grid(rgb)
        cells = cfg.cells * cfg.cells
        energy = wp.empty((v, py * px, cells), dtype=float, device=d)
        colour = wp.empty((v, py * px, cells), dtype=wp.vec3, device=d)
        wp.launch(
            dk.cell_histograms(cfg.bins),
            dim=(v, py * px, cells),
            inputs=[rgb, mag, ori_bin, ori_frac, self._window, cfg.stride, cfg.cells, px],
            outputs=[desc, energy, colour],
            device=d,
        )
        wp.launch(
            dk.finish_patches,
            dim=(v, py * px),
            inputs=[energy, colour, cfg.min_energy, cfg.colour_weight, cells * cfg.bins],
            outputs=[desc],
            device=d,
        )

    def describe(self, rgb: wp.array) -> wp.array:
        """VLAD rows (V, K * local_dim) of views rgb (V, H, W, 3)."""
        cfg, v = self.config, rgb.shape[0]
        py, px = self._patch_grid(rgb)
        desc = wp.empty((v, py * px, cfg.local_dim), dtype=float, device=self.device)
        words = wp.empty((v, py * px), dtype=int, device=self.device)
        vlad = wp.empty((v, self.dim), dtype=float, device=self.device)
        nonempty = wp.empty((v, cfg.words), dtype=int, device=self.device)

        def job(a: int, b: int) -> None:
            if b <= a:
                return
            d = self.device
            self._local_into(rgb[a:b], desc[a:b])
            wp.launch(dk.assign_words, dim=(b - a, py * px), inputs=[desc[a:b], self._vocab], outputs=[words[a:b]], device=d)
            wp.launch(dk.vlad_residuals, dim=(b - a, cfg.local_dim), inputs=[desc[a:b], self._vocab, words[a:b]], outputs=[vlad[a:b]], device=d)
            wp.launch(dk.intra_normalise, dim=(b - a, cfg.words), inputs=[vlad[a:b], cfg.local_dim], outputs=[nonempty[a:b]], device=d)
            wp.launch(dk.normalise_rows, dim=(b - a, self.dim), inputs=[vlad[a:b], nonempty[a:b]], device=d)

        self._in_parallel(job, v)
        return vlad

    # ------------------------------------------------------------- fitting
    @classmethod
    def fit(cls, renderer, poses: np.ndarray, config: VladConfig = VladConfig(), batch: int = 64) -> "VladExtractor":
        """Fit the vocabulary by k-means on the patch descriptors of renders at `poses`."""
        threads = getattr(renderer, "cpu_threads", None)
        probe = cls(np.zeros((config.words, config.local_dim)), config, str(renderer.device), threads)
        chunks = []
        for i in range(0, len(poses), batch):
            desc = probe.local_descriptors(renderer.render(poses[i : i + batch]).rgb).numpy()
            desc = desc.reshape(-1, config.local_dim)
            chunks.append(desc[np.linalg.norm(desc, axis=1) > 0])
        vocab = kmeans(np.concatenate(chunks), config.words, config.kmeans_iters, config.seed)
        return cls(vocab, config, str(renderer.device), threads)


# Source files whose code changes a render or a descriptor: every Warp kernel module, the renderer, the camera
# conventions, the levels of detail and this module (VladExtractor); their digest is part of every cache key.
CODE_FILES = ("render/renderer.py", "render/camera.py", "scene/lod.py", "scene/gaussians.py", "navigation/similarity.py")


@functools.lru_cache(maxsize=1)
def _kernel_code_hash() -> bytes:
    """Digest of the code a render or a descriptor runs: every file of beings_warp/kernels (the rasteriser,
    composite.py, the descriptors, ...) and CODE_FILES; renders and descriptors cached by older code are not reused."""
    import beings_warp
    from beings_warp import kernels

    package = Path(beings_warp.__file__).parent
    h = hashlib.sha256()
    for name, path in [(f"kernels/{p.name}", p) for p in sorted(Path(kernels.__file__).parent.glob("*.py"))] + [(n, package / n) for n in CODE_FILES]:
        h.update(name.encode())
        h.update(path.read_bytes())
    return h.digest()


def scene_digest(scene) -> bytes:
    """Digest of every array of a scene that changes its renders: means, log scales, quaternions, opacity logits
    and all SH coefficients (with their shapes and the SH degree)."""
    h = hashlib.sha256()
    for name in ("means", "log_scales", "quats", "opacity_logits", "sh"):
        a = np.ascontiguousarray(getattr(scene, name))
        h.update(repr((name, a.shape, a.dtype.str)).encode())
        h.update(a.tobytes())
    return h.digest()


# The renderer's default clipping planes (RenderConfig.near, far, metres).
DEFAULT_CLIP = (RenderConfig.near, RenderConfig.far)


def render_clip(renderer) -> tuple[float, float]:
    """The (near, far) planes a renderer clips its views at (DEFAULT_CLIP for one without a RenderConfig)."""
    config = getattr(renderer, "config", None)
    return (float(config.near), float(config.far)) if config is not None else DEFAULT_CLIP


def supersample_extra(supersample: int) -> str:
    """The part of a vocabulary's cache key that says its renders were supersampled ("" at 1: the keys as before)."""
    return "" if int(supersample) == 1 else f"supersample {int(supersample)}"


def render_supersample(renderer) -> int:
    """A renderer's RenderConfig.supersample (1 for one without a RenderConfig)."""
    return int(getattr(getattr(renderer, "config", None), "supersample", 1))


def device_kind(device) -> str:
    """The kind of device a render ran on, as a cache key holds it: "cpu", or "cuda sm_<arch>" (the GPU's arch)."""
    dev = resolve_device(str(device)) if device is not None else None
    if dev is None or dev.is_cpu:
        return "cpu"
    return f"cuda sm_{getattr(dev, 'arch', '?')}"


def render_identity(renderer) -> str:
    """What of a renderer changes its images' bits, for cache keys: the device kind, whether it builds with fast
    math, and its whole RenderConfig (clipping planes, tile size, compositor, LOD, merges, early saturation)."""
    from beings_warp.render.renderer import resolve_fast_math

    config = getattr(renderer, "config", None)
    dev = getattr(renderer, "device", None)
    kind = device_kind(dev)
    fast = bool(getattr(renderer, "fast_math", resolve_fast_math(config.fast_math, resolve_device(str(dev))) if config is not None and dev is not None else False))
    return repr((kind, fast, sorted(asdict(config).items()) if config is not None else None))


def _digest_path(kind: str, scene, camera, config: VladConfig, extra: str, clip: tuple[float, float]) -> tuple[Path, str]:
    """(cache file, its full key): the key a SHA-256 of the code (`_kernel_code_hash`), every scene array
    (`scene_digest`), the camera's intrinsics, the VLAD config, `extra` and the clipping planes."""
    from beings_warp.scene.builder import cache_dir

    h = hashlib.sha256(_kernel_code_hash())
    h.update(scene_digest(scene))
    optics = (camera.width, camera.height, float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy))
    h.update(repr((optics, sorted(asdict(config).items()), extra, ("clip", (float(clip[0]), float(clip[1]))))).encode())
    key = h.hexdigest()
    return cache_dir().parent / kind / f"{'vlad' if kind == 'vocabularies' else 'desc'}-{key[:16]}.npz", key


def vocabulary_cache_path(scene, camera, config: VladConfig, extra: str = "", clip: tuple[float, float] = DEFAULT_CLIP) -> Path:
    """Cache file for a scene's vocabulary: keyed by every scene array, the camera's intrinsics, the config, the
    code (`_kernel_code_hash`) and the views' clipping planes; the file holds its full key and the device kind it
    was fitted on (`fit_or_load_vocabulary` checks both)."""
    return _digest_path("vocabularies", scene, camera, config, extra, clip)[0]


def _save_entry(path: Path, array: np.ndarray, key: str, device: str) -> None:
    """Write a cache entry: the array, the key it answers, the device kind and a SHA-256 of the array's bytes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = private_sibling(path, ".part.npz")
    a = np.ascontiguousarray(array)
    with open(tmp, "wb") as f:
        np.savez(f, array=a, key=np.array(key), device=np.array(device), sha256=np.array(hashlib.sha256(a.tobytes()).hexdigest()))
    replace_from(tmp, path)


def _load_entry(path: Path, key: str, device: str, shape: tuple[int, ...]) -> np.ndarray | None:
    """A cache entry's array where the file holds exactly what its key claims (the same full key, device kind and
    shape, and its bytes' SHA-256 as stored), None otherwise (a missing, damaged, stale or planted file)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            a = z["array"]
            stored = (str(z["key"]), str(z["device"]), str(z["sha256"]))
    except (ValueError, OSError, KeyError, EOFError):
        return None
    if stored != (key, device, hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()) or a.shape != tuple(shape):
        return None
    return a


def fit_or_load_vocabulary(renderer, sample_poses, config: VladConfig = VladConfig()) -> VladExtractor:
    """The scene's VLAD extractor, from the cache (an entry whose stored key, device kind and hash match) or fitted
    on renders at sample_poses() and cached. The key leaves fast math out because a vocabulary is always fitted on
    exact renders: a fast-math renderer's exact twin (RenderConfig.fast_math=False) renders the fit."""
    path, key = _digest_path("vocabularies", renderer.scene, renderer.camera, config, supersample_extra(render_supersample(renderer)), render_clip(renderer))
    kind = device_kind(renderer.device)
    vocab = _load_entry(path, key, kind, (config.words, config.local_dim))
    if vocab is not None:
        return VladExtractor(vocab, config, str(renderer.device), getattr(renderer, "cpu_threads", None))
    fit_renderer = renderer
    if getattr(renderer, "fast_math", False) and getattr(renderer, "config", None) is not None:
        from beings_warp.render.renderer import Renderer

        fit_renderer = Renderer(renderer.scene, renderer.camera, str(renderer.device), replace(renderer.config, fast_math=False),
                                cpu_threads=getattr(renderer, "cpu_threads", None))
    extractor = VladExtractor.fit(fit_renderer, sample_poses(config.fit_views, config.seed), config)
    _save_entry(path, extractor.vocabulary, key, kind)
    return extractor


def describe_poses(renderer, extractor, poses: np.ndarray, batch: int = 256) -> np.ndarray:
    """Descriptors (V, dim) of renders at `poses`, `batch` views a call (no cache)."""
    out = [extractor.describe(renderer.render(poses[i : i + batch]).rgb).numpy() for i in range(0, len(poses), batch)]
    return np.concatenate(out) if out else np.zeros((0, 0), np.float32)


def describe_poses_cached(renderer, extractor, poses: np.ndarray, batch: int = 256) -> np.ndarray:
    """Descriptors (V, dim) of renders at `poses`, from the cache when the same scene, view size, renderer
    (`render_identity`: device kind, fast math, RenderConfig), code, vocabulary and poses were described before
    and the entry holds what its key claims (a VladExtractor's only; others are not cached)."""
    poses = np.ascontiguousarray(poses, dtype=np.float64)

    def compute() -> np.ndarray:
        return describe_poses(renderer, extractor, poses, batch)

    vocab = getattr(extractor, "vocabulary", None)
    if vocab is None:
        return compute()
    h = hashlib.sha256(np.ascontiguousarray(vocab).tobytes())
    h.update(poses.tobytes())
    h.update(render_identity(renderer).encode())
    path, key = _digest_path("descriptors", renderer.scene, renderer.camera, extractor.config, h.hexdigest(), render_clip(renderer))
    kind = device_kind(renderer.device)
    cached = _load_entry(path, key, kind, (len(poses), extractor.dim))
    if cached is not None:
        return cached
    desc = compute()
    _save_entry(path, desc, key, kind)
    return desc


class TorchExtractor:
    """A torch module as descriptor: images (V, 3, H, W) in [0, 1] -> (V, C) or (V, C, h, w) (average-pooled),
    each row L2-normalised. `module` is an nn.Module or a torch.export ExportedProgram (exported with a dynamic
    batch dimension, at the views' H x W).

    Runs on the renders' device with zero-copy exchange (wp.to_torch / wp.from_torch).
    """

    def __init__(self, module, device: str | None = None) -> None:
        import torch

        self.device = resolve_device(device)
        self.source = f"<{type(module).__name__}>"  # load(): the file
        self.torch_device = torch.device("cuda" if self.device.is_cuda else "cpu", self.device.ordinal if self.device.is_cuda else None)
        if isinstance(module, torch.export.ExportedProgram):  # its train / eval mode was fixed when it was exported
            from torch.export.passes import move_to_device_pass

            self.module = move_to_device_pass(module, self.torch_device).module()
        else:
            self.module = module.to(self.torch_device).eval()

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | None = None) -> "TorchExtractor":
        """A module from disk (no network, no hub): a .pt2 file of torch.export.save, or a TorchScript file of
        torch.jit.save (which torch 2.13 deprecates; still read).

        Security: loading either format runs code stored in the file (torch.export.load unpickles objects,
        torch.jit.load runs TorchScript), so a crafted file can do anything this process may: load only files
        from a trusted source."""
        import zipfile

        import torch

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such module file (.pt2 from torch.export.save, or TorchScript)")
        if not zipfile.is_zipfile(path):  # both formats are zip archives; torch would log a traceback first
            raise ValueError(f"{path}: not a torch.export (.pt2) or TorchScript module (not a zip archive)")
        try:
            if path.suffix == ".pt2":
                module = torch.export.load(str(path))
            else:
                module = torch.jit.load(str(path), map_location="cpu")
        except Exception as exc:  # torch raises RuntimeError / ValueError / KeyError for other archives
            kind = "torch.export (.pt2)" if path.suffix == ".pt2" else "TorchScript"
            raise ValueError(f"{path}: not a loadable {kind} module ({type(exc).__name__}: {str(exc)[:200]})") from None
        extractor = cls(module, device)
        extractor.source = str(path)
        return extractor

    def describe(self, rgb: wp.array) -> wp.array:
        import torch

        x = wp.to_torch(rgb).permute(0, 3, 1, 2).contiguous()
        try:
            with torch.no_grad():
                f = self.module(x)
        except Exception as exc:  # e.g. an exported module's shape guard: another view size, or a static batch
            raise ValueError(
                f"descriptor module failed on images (V, 3, H, W) = {tuple(x.shape)}: {type(exc).__name__}: {str(exc)[:300]}"
                " (an exported module needs a dynamic batch dimension and the views' H x W)"
            ) from None
        if f.ndim == 4:
            f = f.mean(dim=(2, 3))
        if f.ndim != 2 or f.shape[0] != x.shape[0]:
            raise ValueError(f"extractor returned shape {tuple(f.shape)}; expected (V, C) or (V, C, h, w) for V={x.shape[0]}")
        f = torch.nn.functional.normalize(f.float(), dim=1).contiguous()
        return wp.from_torch(f)


def dissimilarity(goal_descriptor: wp.array, descriptors: wp.array) -> wp.array:
    """D(I_g, I_v) = (1 - cos) / 2 in [0, 1] for unit descriptors: goal (1, C) or (C,), views (V, C) -> (V,)."""
    g = goal_descriptor
    if g.ndim == 1:
        g = g.reshape((1, g.shape[0]))
    if g.shape[1] != descriptors.shape[1]:
        raise ValueError(f"goal descriptor has {g.shape[1]} dims, views have {descriptors.shape[1]}")
    v, d = descriptors.shape[0], descriptors.device
    blocks = (descriptors.shape[1] + dk.DOT_BLOCK - 1) // dk.DOT_BLOCK
    partial = wp.empty((v, max(1, blocks)), dtype=float, device=d)
    out = wp.empty(v, dtype=float, device=d)
    wp.launch(dk.partial_dots, dim=(v, blocks), inputs=[g, descriptors], outputs=[partial], device=d)
    wp.launch(dk.cosine_dissimilarity, dim=v, inputs=[partial[:, :blocks]], outputs=[out], device=d)
    return out
