"""Limits before allocating (renders, rollout batches, scene builds), damaged images, and cache entries that must
hold what their keys claim (issue 41, items 3 and 4). Memory limits are checked against a pinned free memory
(renderer.free_memory monkeypatched), so the outcomes do not depend on the machine."""

import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

import beings_warp.render.renderer as renderer_module
from beings_warp.cli import main
from beings_warp.navigation import similarity
from beings_warp.navigation.mpc import check_rollout_fits, view_descriptor_bytes
from beings_warp.navigation.navigator import as_rgb_image
from beings_warp.navigation.similarity import VladConfig, VladExtractor, describe_poses_cached, fit_or_load_vocabulary, vocabulary_cache_path
from beings_warp.render.camera import Camera
from beings_warp.render.images import read_image, truncated_image
from beings_warp.render.renderer import MEMORY_SHARE, RenderConfig, Renderer, check_render_size
from beings_warp.scene import builder
from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.manifest import ManifestError, load_manifest
from beings_warp.scene.synthetic import random_scene

SCENES = Path(__file__).resolve().parents[1] / "scenes"
GiB = 2**30


@pytest.fixture
def free_8gib(monkeypatch):
    """Every limit sees 8 GiB free, whatever the machine has."""
    monkeypatch.setattr(renderer_module, "free_memory", lambda device: 8 * GiB)
    return 8 * GiB


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))


def _field_copy(tmp_path: Path, edit=None) -> Path:
    """The test field's manifest and assets in tmp_path, the manifest's text passed through `edit`."""
    shutil.copytree(SCENES / "assets", tmp_path / "assets")
    text = (SCENES / "test-field.toml").read_text()
    out = tmp_path / "field.toml"
    out.write_text(edit(text) if edit else text)
    return out


# ------------------------------------------------------------------ limits
def test_a_camera_past_warps_array_limit_is_refused():
    with pytest.raises(ValueError, match=r"Camera: 64000x48000 is 3,072,000,000 pixels, more than the 715,827,882") as exc:
        Camera.from_fov(64000, 48000, 90.0)
    assert "\n" not in str(exc.value)
    side = int(np.sqrt((2**31 - 1) // 3))  # the largest square camera whose rgb fits 2^31 - 1 floats
    assert Camera.from_fov(side, side, 90.0).width == side
    with pytest.raises(ValueError, match="pixels"):
        Camera.from_fov(side + 1, side + 1, 90.0)


def test_a_render_that_cannot_fit_is_refused_before_allocating(one_device, free_8gib, monkeypatch):
    cam = Camera.from_fov(640, 480, 90.0)
    fits = int(MEMORY_SHARE * free_8gib) // (640 * 480 * 5 * 4)  # rgb, alpha and depth: 5 floats a pixel
    check_render_size(fits, cam, one_device)  # at the limit: accepted
    with pytest.raises(ValueError, match=rf"a render of {fits + 1} views of 640x480 needs about .* GiB, more than the 6\.4 GiB allowed"):
        check_render_size(fits + 1, cam, one_device)
    with pytest.raises(ValueError, match=r"more than Warp's 2,147,483,647 elements"):
        check_render_size(2400, cam, one_device)  # 2400 x 640 x 480 x 3 floats > 2^31 - 1
    r = Renderer(random_scene(50, seed=3), cam, one_device)
    allocated = []
    monkeypatch.setattr(renderer_module.wp, "empty", lambda *a, **k: allocated.append(a) or pytest.fail("allocated"))
    with pytest.raises(ValueError, match=r"a render of 2000 views of 640x480"):
        r.render(np.tile([0.0, 0.0, 0.0, 0.0], (2000, 1)))
    assert allocated == []


def test_a_renderer_whose_splats_cannot_fit_is_refused(one_device, monkeypatch):
    scene = random_scene(200, seed=8, sh_degree=1)
    monkeypatch.setattr(renderer_module, "CHECK_FITS_FROM", 0)  # (small requests skip the query otherwise)
    need = 200 * (4 * (3 + 3 + 3 + 3 + 4 + 1 + 1 + 1) + 4 * 3 * 4)  # means, scales, two covariance halves, quats, 3 scalars, 4 SH vec3
    monkeypatch.setattr(renderer_module, "free_memory", lambda device: int(need / MEMORY_SHARE) + 16)
    Renderer(scene, Camera.from_fov(32, 24, 90.0), one_device)
    monkeypatch.setattr(renderer_module, "free_memory", lambda device: int(need / MEMORY_SHARE) - 16)
    with pytest.raises(ValueError, match=r"a renderer of 200 splats needs about .* GiB, more than .*draw fewer splats"):
        Renderer(scene, Camera.from_fov(32, 24, 90.0), one_device)


def test_the_rollout_estimate_bounds_what_a_step_allocates(one_device):
    """view_descriptor_bytes + the render's 20 bytes a pixel is at least what one view's render and VLAD take."""
    cam, cfg = Camera.from_fov(64, 48, 90.0), VladConfig(words=4)
    r = Renderer(random_scene(200, seed=1), cam, one_device)
    ex = VladExtractor(np.random.default_rng(0).normal(size=(cfg.words, cfg.local_dim)), cfg, one_device)
    views = 6
    out = r.render(np.column_stack([np.zeros((views, 3)), np.linspace(0, 6, views)]))
    local = ex.local_descriptors(out.rgb)
    vlad = ex.describe(out.rgb)
    rows, cols = (48 - cfg.patch) // cfg.stride + 1, (64 - cfg.patch) // cfg.stride + 1
    assert local.shape == (views, rows * cols, cfg.local_dim)
    held = sum(a.capacity for a in (out.rgb, out.alpha, out.depth, local, vlad)) / views
    assert 64 * 48 * 20 + view_descriptor_bytes(cam, cfg) >= held
    # the per-pixel gradients (3 x 4 bytes a pixel) are in it too, beyond what is kept
    assert view_descriptor_bytes(cam, cfg) >= 12 * 64 * 48 + (local.capacity + vlad.capacity) / views


def test_a_rollout_batch_that_cannot_fit_is_refused(one_device, free_8gib):
    cam = Camera.from_fov(64, 48, 90.0)
    per_view = 64 * 48 * 20 + view_descriptor_bytes(cam, VladConfig())
    n = int(MEMORY_SHARE * free_8gib) // per_view // 8
    check_rollout_fits(n, 8, cam, one_device, VladConfig())
    with pytest.raises(ValueError, match=rf"a rollout batch of N={n + 1} x K=8 = {8 * (n + 1):,} views of 64x48 needs about .*lower --samples"):
        check_rollout_fits(n + 1, 8, cam, one_device, VladConfig())


def test_run_with_100000_samples_is_one_line(one_device, free_8gib, capsys):
    argv = ["run", "--task", "easy", "--device", one_device, "--spacing", "0.3", "--max-steps", "1", "--samples", "100000"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("beings: error:")]
    assert len(errors) == 1 and err.splitlines()[-1] == errors[0] and "Traceback" not in err, err  # progress lines, then one error line
    assert "a rollout batch of N=100000 x K=" in errors[0] and "GiB allowed" in errors[0], err


def test_splat_count_is_exact_and_a_build_that_cannot_fit_is_refused(tmp_path, free_8gib, monkeypatch):
    m = load_manifest(SCENES / "test-field.toml")
    for spacing in (0.3, 0.15):
        assert builder.splat_count(m, m.task_boxes("hard"), spacing) == builder.build_splats(m, m.task_boxes("hard"), spacing).scene.num_gaussians
    # 2 mm splats over the 10 x 10 x 2 m field: the floor alone is 5000 x 5000
    assert builder.splat_count(m, spacing=0.002) > 2 * 5000 * 5000
    monkeypatch.setattr(builder, "_rectangle", lambda *a: pytest.fail("allocated"))
    with pytest.raises(ValueError, match=r"test-field\.toml: building [\d,]+ splats \(room 10 x 10 x 2 m at splat_spacing 0\.002 m\) needs about .* GiB, more than"):
        builder.build_splats(m, spacing=0.002)


def test_a_10_km_room_and_half_millimetre_splats_are_refused_in_one_line(tmp_path, capsys, one_device):
    huge = _field_copy(tmp_path / "a", lambda t: t.replace("max = [5.0, 5.0, 2.0]", "max = [10000.0, 5.0, 2.0]"))
    assert "10000.0" in huge.read_text()
    with pytest.raises(ManifestError, match=r"field\.toml: room\.max: a room side of 10005 m .* is longer than the 1000 m"):
        load_manifest(huge)
    fine = _field_copy(tmp_path / "b", lambda t: t.replace("splat_spacing = 0.035", "splat_spacing = 0.0005"))
    with pytest.raises(ManifestError, match=r"field\.toml: splat_spacing: must be at least 0\.001 m"):
        load_manifest(fine)
    wide = _field_copy(tmp_path / "c", lambda t: t.replace("width = 320\nheight = 240", "width = 64000\nheight = 48000"))
    with pytest.raises(ManifestError, match=r"field\.toml: camera\.width: 64000x48000 is 3,072,000,000 pixels, more than the 715,827,882"):
        load_manifest(wide)
    for path in (huge, fine, wide):
        assert main(["render", "--scene", str(path), "--width", "32", "--height", "24", "--out", str(tmp_path / "x.png"), "--device", one_device]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err and "field.toml" in err, err


# ----------------------------------------------------------- damaged images
def _encoded(suffix: str) -> bytes:
    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur((rng.random((96, 128, 3)) * 255).astype(np.uint8), (0, 0), 3)
    ok, enc = cv2.imencode(suffix, img)
    assert ok
    return enc.tobytes()


def _damaged() -> dict[str, tuple[bytes, str]]:
    jpg, png = _encoded(".jpg"), _encoded(".png")
    scan = jpg.rfind(b"\xff\xda")
    idat = png.find(b"IDAT")
    return {
        "no_end_marker.jpg": (jpg[:-40], "truncated JPEG"),
        "middle_cut.jpg": (jpg[: scan + 400] + jpg[scan + 1400 :], "damaged JPEG (libjpeg: Corrupt JPEG data"),  # decode fails partway
        "half_with_end.jpg": (jpg[: len(jpg) // 2] + b"\xff\xd9", "damaged JPEG (libjpeg: Corrupt JPEG data"),
        "bad_marker.jpg": (jpg[: scan + 500] + b"\xff\x01\x00\x00\x00\x00" + jpg[scan + 506 :], "JPEG"),
        "short_segment.jpg": (jpg[:30], "truncated JPEG"),
        "cut.png": (png[: len(png) // 2], "truncated PNG (no IEND chunk)"),
        "flipped.png": (png[: idat + 40] + bytes([png[idat + 40] ^ 0x10]) + png[idat + 41 :], "damaged PNG (chunk 'IDAT' at byte"),
        "cut_kept_iend.png": (png[: idat + 40] + png[-12:], "truncated PNG"),
    }


def test_intact_images_pass_and_every_scene_asset_is_whole():
    for suffix in (".jpg", ".png"):
        assert truncated_image(_encoded(suffix)) is None
    for asset in (SCENES / "assets").glob("*.jpg"):
        assert truncated_image(asset.read_bytes()) is None, asset


@pytest.mark.parametrize("name", sorted(_damaged()))
def test_a_damaged_image_is_refused_naming_its_file(name, tmp_path):
    data, message = _damaged()[name]
    path = tmp_path / name
    path.write_bytes(data)
    problem = truncated_image(data)
    assert problem is not None and message in problem, problem
    with pytest.raises(ValueError, match=rf"goal image {path}: .*{message[:12]}"):
        as_rgb_image(path, "goal image")
    with pytest.raises(ValueError, match=rf"asset {path}: .*copy or export the file again"):
        read_image(path, "asset")


def test_read_image_decodes_as_opencv_does(tmp_path):
    for suffix in (".jpg", ".png"):
        path = tmp_path / f"whole{suffix}"
        path.write_bytes(_encoded(suffix))
        np.testing.assert_array_equal(read_image(path, flags=cv2.IMREAD_COLOR), cv2.imread(str(path), cv2.IMREAD_COLOR))


def test_a_damaged_asset_stops_the_scene_build_naming_the_file(tmp_path):
    path = _field_copy(tmp_path)
    brick = tmp_path / "assets" / "brick.jpg"
    data = brick.read_bytes()
    brick.write_bytes(data[: len(data) // 2] + b"\xff\xd9")
    m = load_manifest(path)
    with pytest.raises(ValueError, match=rf"field\.toml: asset {brick}: damaged JPEG"):
        builder.build_splats(m, spacing=0.3)


# -------------------------------------------------------------- cache keys
def _perturbed(scene: GaussianScene, name: str) -> GaussianScene:
    arrays = {k: np.array(getattr(scene, k)) for k in ("means", "log_scales", "quats", "opacity_logits", "sh")}
    a = arrays[name].reshape(-1)
    a[7] += 0.25  # one entry: an opacity, a scale, a quaternion component, or one (higher) SH coefficient
    if name == "sh":
        arrays["sh"][3, -1, 2] += 0.25  # and the last SH coefficient of one splat
    return replace(scene, **arrays)


def test_cache_keys_change_with_every_scene_array():
    scene, cam = random_scene(30, seed=2, sh_degree=2), Camera.from_fov(64, 48, 90.0)
    base = vocabulary_cache_path(scene, cam, VladConfig())
    assert base == vocabulary_cache_path(replace(scene), cam, VladConfig())
    for name in ("means", "log_scales", "quats", "opacity_logits", "sh"):
        assert vocabulary_cache_path(_perturbed(scene, name), cam, VladConfig()) != base, name
    one_sh = {k: np.array(getattr(scene, k)) for k in ("sh",)}
    one_sh["sh"][11, 8, 0] += 1e-3  # one degree-2 coefficient of one splat
    assert vocabulary_cache_path(replace(scene, **one_sh), cam, VladConfig()) != base
    assert vocabulary_cache_path(scene, Camera(64, 48, 32.0, 30.0, 32.0, 24.0), VladConfig()) != vocabulary_cache_path(
        scene, Camera(64, 48, 32.0, 32.0, 32.0, 24.0), VladConfig())  # fy too


def test_cache_keys_cover_the_code_the_device_and_fast_math(monkeypatch, one_device):
    import beings_warp
    from beings_warp import kernels

    files = {p.resolve() for p in Path(kernels.__file__).parent.glob("*.py")}
    assert {"splat.py", "composite.py", "descriptors.py"} <= {p.name for p in files}
    package = Path(beings_warp.__file__).resolve().parent
    read = []
    original = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: read.append(self.resolve()) or original(self))
    similarity._kernel_code_hash.cache_clear()
    try:
        similarity._kernel_code_hash()
    finally:
        similarity._kernel_code_hash.cache_clear()
    assert files | {package / "render" / "renderer.py", package / "render" / "camera.py"} <= set(read)
    cam = Camera.from_fov(64, 48, 90.0)
    scene = random_scene(20, seed=4)
    exact = Renderer(scene, cam, one_device, RenderConfig(fast_math=False))
    ids = {similarity.render_identity(exact)}
    for cfg in (RenderConfig(fast_math=True), RenderConfig(fast_math=False, tile_size=8), RenderConfig(fast_math=False, saturate_below=0.1)):
        ids.add(similarity.render_identity(type("R", (), {"config": cfg, "device": exact.device, "fast_math": bool(cfg.fast_math)})()))
    assert len(ids) == 4
    assert similarity.device_kind("cpu") == "cpu"
    assert "cpu" in similarity.render_identity(type("R", (), {"config": RenderConfig(), "device": "cpu", "fast_math": False})())


def test_a_planted_vocabulary_or_descriptor_file_is_refused_and_recomputed(one_device):
    scene, cam = random_scene(400, seed=6), Camera.from_fov(64, 48, 90.0)
    r = Renderer(scene, cam, one_device)
    cfg = VladConfig(words=4, fit_views=6)

    def poses(n, seed):
        rng = np.random.default_rng(seed)
        return np.column_stack([rng.uniform(-0.3, 0.3, (n, 3)), rng.uniform(-np.pi, np.pi, n)])

    fitted = fit_or_load_vocabulary(r, poses, cfg).vocabulary
    path = vocabulary_cache_path(scene, cam, cfg)
    assert path.is_file()
    np.testing.assert_array_equal(fit_or_load_vocabulary(r, poses, cfg).vocabulary, fitted)  # loaded
    planted = np.ones_like(fitted)
    np.savez(path, array=planted)  # right shape, no key
    np.testing.assert_array_equal(fit_or_load_vocabulary(r, poses, cfg).vocabulary, fitted)
    with np.load(path) as z:
        key, kind, sha = str(z["key"]), str(z["device"]), str(z["sha256"])
    for forged in ({"key": key, "device": kind, "sha256": sha},  # the true key and hash, other values
                   {"key": "0" * 64, "device": kind, "sha256": sha}, {"key": key, "device": "cuda sm_1", "sha256": sha}):
        np.savez(path, array=planted, **{k: np.array(v) for k, v in forged.items()})
        np.testing.assert_array_equal(fit_or_load_vocabulary(r, poses, cfg).vocabulary, fitted)
    ex = VladExtractor(fitted, cfg, one_device)
    views = poses(5, 9)
    fresh = ex.describe(r.render(views).rgb).numpy()
    np.testing.assert_array_equal(describe_poses_cached(r, ex, views), fresh)
    (desc_file,) = (path.parent.parent / "descriptors").glob("desc-*.npz")
    with np.load(desc_file) as z:
        meta = {k: z[k] for k in ("key", "device", "sha256")}
    np.savez(desc_file, array=np.zeros_like(fresh), **meta)  # a planted file of the right shape
    np.testing.assert_array_equal(describe_poses_cached(r, ex, views), fresh)
    other = Renderer(scene, cam, one_device, RenderConfig(tile_size=8))
    describe_poses_cached(other, ex, views)
    assert len(list((path.parent.parent / "descriptors").glob("desc-*.npz"))) == 2  # another renderer, another entry


def test_the_scene_cache_refuses_a_planted_ply_and_keys_every_box(tmp_path):
    m = load_manifest(SCENES / "test-field.toml")
    built, ply, cached = builder.build_cached(m, spacing=0.3)
    assert not cached and builder.build_cached(m, spacing=0.3)[2]
    planted = replace(built.scene, opacity_logits=np.full_like(built.scene.opacity_logits, -3.0))
    planted.to_ply(ply)  # the same splat count, other opacities
    again, _, cached = builder.build_cached(m, spacing=0.3)
    assert not cached
    np.testing.assert_array_equal(again.scene.opacity_logits, built.scene.opacity_logits)
    box = m.boxes[0]
    moved = (replace(box, centre=(box.centre[0] + 0.1, box.centre[1])), *m.boxes[1:])
    assert builder.cache_key(m, moved, 0.3) != builder.cache_key(m, m.boxes, 0.3)
    assert builder.cache_key(m, m.boxes, 0.3) == builder.cache_key(load_manifest(SCENES / "test-field.toml"), m.boxes, 0.3)
