"""Gaussian splats from a scene manifest's surfaces, with per-splat semantic labels.

Every surface (floor, ceiling, walls, pictures, the five visible faces of each
box) is tiled on a jittered grid of spacing h by flat Gaussians: in-plane
standard deviations 0.55 h (neighbours overlap, so surfaces look solid),
0.004 m across, opacity 0.98, colour = the material's colour times its
texture (normalised to mean 1), or a picture's pixels, sampled after a blur
that matches h (no aliasing). The same manifest and seed give the same splats.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beings_warp.atomic import private_sibling, replace_from
from beings_warp.scene.gaussians import GaussianScene, rotmat_to_quat
from beings_warp.scene.manifest import Box, Manifest, Material, object_table
from beings_warp.scene.sh import C0

BUILDER_VERSION = 1
PICTURE_SPACING = 0.02  # pictures are finer than walls so that they stay recognisable
WALL_OFFSET = 0.01  # pictures hang this far in front of their wall


@dataclass(frozen=True)
class LabelledSplats:
    """A scene with one label per Gaussian: labels index `names` (object ids) and `classes`."""

    scene: GaussianScene
    labels: np.ndarray  # (G,) int32
    names: tuple[str, ...]
    classes: tuple[str, ...]

    def class_of(self) -> np.ndarray:
        """(G,) class name per Gaussian."""
        return np.asarray(self.classes)[self.labels]


def _load_image(manifest: Manifest, name: str) -> np.ndarray:
    """An asset as float RGB in [0, 1]; a missing, cut short or damaged file is refused naming it (images.read_image)."""
    import cv2

    from beings_warp.render.images import read_image

    assets = manifest.path.parent / "assets"
    for ext in (".jpg", ".png"):
        p = assets / f"{name}{ext}"
        if p.is_file():
            img = read_image(p, f"{manifest.path}: asset", cv2.IMREAD_COLOR)
            return img[..., ::-1].astype(np.float64) / 255.0
    raise ValueError(f"{manifest.path}: no asset {name!r} in {assets}")


def _sample(img: np.ndarray, s: np.ndarray, t: np.ndarray, texels_per_sample: float, wrap: bool) -> np.ndarray:
    """Bilinear samples of img at normalised coordinates (s right, t down), prefiltered to the sample rate:
    area-downscaled to about 2 texels per sample, then a Gaussian blur of 1 texel."""
    import cv2

    img = img.astype(np.float32)
    if texels_per_sample > 2.0:
        f = 2.0 / texels_per_sample
        size = (max(2, round(img.shape[1] * f)), max(2, round(img.shape[0] * f)))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    if texels_per_sample > 1.0:
        if wrap:  # periodic blur: pad by wrapping, blur, crop
            img = cv2.GaussianBlur(np.pad(img, ((3, 3), (3, 3), (0, 0)), mode="wrap"), (0, 0), 1.0)[3:-3, 3:-3]
        else:
            img = cv2.GaussianBlur(img, (0, 0), 1.0, borderType=cv2.BORDER_REFLECT)
    img = img.astype(np.float64)
    h, w = img.shape[:2]
    x = s * w - 0.5
    y = t * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def at(yy, xx):
        if wrap:
            return img[yy % h, xx % w]
        return img[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]

    return (
        at(y0, x0) * (1 - fx) * (1 - fy)
        + at(y0, x0 + 1) * fx * (1 - fy)
        + at(y0 + 1, x0) * (1 - fx) * fy
        + at(y0 + 1, x0 + 1) * fx * fy
    )


def _rectangle(rng, origin, u_axis, v_axis, spacing: float):
    """Jittered grid on origin + a u + b v, a, b in [0, 1]; returns points, (a, b) and the splat frame."""
    u_axis, v_axis = np.asarray(u_axis, float), np.asarray(v_axis, float)
    lu, lv = np.linalg.norm(u_axis), np.linalg.norm(v_axis)
    nu, nv = max(1, int(round(lu / spacing))), max(1, int(round(lv / spacing)))
    a = (np.arange(nu) + 0.5) / nu
    b = (np.arange(nv) + 0.5) / nv
    aa, bb = (x.ravel() for x in np.meshgrid(a, b, indexing="ij"))
    aa = np.clip(aa + rng.uniform(-0.15, 0.15, aa.shape) / nu, 0, 1)
    bb = np.clip(bb + rng.uniform(-0.15, 0.15, bb.shape) / nv, 0, 1)
    pts = np.asarray(origin, float) + aa[:, None] * u_axis + bb[:, None] * v_axis
    frame = np.stack([u_axis / lu, v_axis / lv, np.cross(u_axis / lu, v_axis / lv)], axis=1)
    return pts, aa, bb, frame, (lu / nu, lv / nv)


def _material_colours(manifest: Manifest, mat: Material, a, b, lu, lv, step, cache) -> np.ndarray:
    base = np.asarray(mat.colour, float)
    if mat.texture is None:
        return np.tile(base, (len(a), 1))
    if mat.texture not in cache:
        cache[mat.texture] = _load_image(manifest, mat.texture)
    tex = cache[mat.texture]
    texels = tex.shape[1] * step / mat.tile
    samples = _sample(tex, a * lu / mat.tile, b * lv / mat.tile, texels, wrap=True)
    modulation = samples / max(tex.mean(), 1e-6)
    return np.clip(base * modulation, 0.0, 1.0)


def _splats(pts, frame, step, colours, thickness=0.004, opacity=0.98) -> dict:
    q = np.tile(rotmat_to_quat(frame), (len(pts), 1))
    scales = np.tile([0.55 * step[0], 0.55 * step[1], thickness], (len(pts), 1))
    return {"means": pts, "scales": scales, "quats": q, "rgb": colours, "opacity": np.full(len(pts), opacity)}


def _box_faces(box: Box, floor_z: float):
    """(origin, u, v) of the four sides and the top, so that u x v points out of the box."""
    lo, hi = box.bounds(floor_z)
    sx, sy, sz = hi - lo
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    up = (0, 0, sz)
    return [
        ((x1, y0, z0), (0, sy, 0), up),  # +x side
        ((x1, y1, z0), (-sx, 0, 0), up),  # +y side
        ((x0, y1, z0), (0, -sy, 0), up),  # -x side
        ((x0, y0, z0), (sx, 0, 0), up),  # -y side
        ((x0, y0, z1), (sx, 0, 0), (0, sy, 0)),  # top
    ]


def _wall_rect(manifest: Manifest, wall: str):
    """(origin, u, v) of a wall seen from inside the room: u runs along the wall, v up, u x v points inward."""
    (x0, y0, z0), (x1, y1, z1) = manifest.room_min, manifest.room_max
    h = z1 - z0
    return {
        "px": ((x1, y1, z0), (0, -(y1 - y0), 0), (0, 0, h)),  # along -y; normal -x
        "py": ((x0, y1, z0), (x1 - x0, 0, 0), (0, 0, h)),  # along +x; normal -y
        "nx": ((x0, y0, z0), (0, y1 - y0, 0), (0, 0, h)),  # along +y; normal +x
        "ny": ((x1, y0, z0), (-(x1 - x0), 0, 0), (0, 0, h)),  # along -x; normal +y
    }[wall]


def _grid_count(u, v, spacing: float) -> int:
    """Splats `_rectangle` lays on the rectangle spanned by u, v at `spacing`: max(1, round(|u| / h)) max(1, round(|v| / h))."""
    lu, lv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    return max(1, round(lu / spacing)) * max(1, round(lv / spacing))


def splat_count(manifest: Manifest, boxes: tuple[Box, ...] | None = None, spacing: float | None = None) -> int:
    """How many splats `build_splats` lays (exactly, from the surfaces' sizes and spacings, before any is built):
    floor, ceiling, walls and box faces at their material's spacing or h, pictures at min(h, PICTURE_SPACING)."""
    h = spacing if spacing is not None else manifest.splat_spacing
    boxes = manifest.boxes if boxes is None else boxes
    (x0, y0, z0), (x1, y1, _) = manifest.room_min, manifest.room_max
    total = _grid_count((x1 - x0, 0, 0), (0, y1 - y0, 0), manifest.floor.spacing or h)
    total += _grid_count((0, y1 - y0, 0), (x1 - x0, 0, 0), manifest.ceiling.spacing or h)
    for wall, mat in manifest.walls.items():
        total += _grid_count(*_wall_rect(manifest, wall)[1:], mat.spacing or h)
    for pic in manifest.pictures:
        total += _grid_count((pic.size[0], 0, 0), (0, pic.size[1], 0), min(h, PICTURE_SPACING))
    for box in boxes:
        total += sum(_grid_count(u, v, box.material.spacing or h) for _, u, v in _box_faces(box, z0))
    return total


# Peak host bytes a splat takes while `build_splats` runs (float64 means, scales, quaternions, colours, the
# jitter and texture samples, then the concatenation and the float32 scene: measured about 0.6 kB on the test
# field, tests/test_limits.py), a bound `check_build_fits` holds the build to.
BUILD_BYTES_PER_SPLAT = 1024


def check_build_fits(manifest: Manifest, boxes: tuple[Box, ...] | None = None, spacing: float | None = None) -> int:
    """The splat count (`splat_count`), refused (one ValueError naming the manifest, the room size, the spacing and
    the limit) where BUILD_BYTES_PER_SPLAT a splat would not fit in the host's memory (renderer.check_fits)."""
    from beings_warp.render.renderer import check_fits

    h = spacing if spacing is not None else manifest.splat_spacing
    count = splat_count(manifest, boxes, spacing)
    size = " x ".join(f"{b - a:g}" for a, b in zip(manifest.room_min, manifest.room_max))
    check_fits(f"{manifest.path}: building {count:,} splats (room {size} m at splat_spacing {h:g} m)", count * BUILD_BYTES_PER_SPLAT, "cpu",
               "raise splat_spacing or shrink the room")
    return count


def build_splats(manifest: Manifest, boxes: tuple[Box, ...] | None = None, spacing: float | None = None) -> LabelledSplats:
    """Splats of the room and `boxes` (default: the permanent boxes). spacing overrides the manifest's. A build that
    cannot fit in memory is refused first (`check_build_fits`)."""
    h = spacing if spacing is not None else manifest.splat_spacing
    boxes = manifest.boxes if boxes is None else boxes
    check_build_fits(manifest, boxes, spacing)
    rng = np.random.default_rng(manifest.seed)
    cache: dict[str, np.ndarray] = {}
    table = object_table(manifest, boxes)
    index = {name: i for i, (name, _) in enumerate(table)}
    parts = []

    def add(name: str, part: dict) -> None:
        part["label"] = np.full(len(part["means"]), index[name], dtype=np.int32)
        parts.append(part)

    (x0, y0, z0), (x1, y1, z1) = manifest.room_min, manifest.room_max

    def surface(name, mat: Material, origin, u, v):
        step_target = mat.spacing or h
        pts, a, b, frame, step = _rectangle(rng, origin, u, v, step_target)
        lu, lv = np.linalg.norm(u), np.linalg.norm(v)
        add(name, _splats(pts, frame, step, _material_colours(manifest, mat, a, b, lu, lv, step[0], cache)))

    surface("floor", manifest.floor, (x0, y0, z0), (x1 - x0, 0, 0), (0, y1 - y0, 0))
    surface("ceiling", manifest.ceiling, (x0, y0, z1), (0, y1 - y0, 0), (x1 - x0, 0, 0))
    for wall, mat in manifest.walls.items():
        surface(f"wall_{wall}", mat, *_wall_rect(manifest, wall))
    for pic in manifest.pictures:
        origin, u, v = (np.asarray(x, float) for x in _wall_rect(manifest, pic.wall))
        u_hat, v_hat = u / np.linalg.norm(u), v / np.linalg.norm(v)
        normal = np.cross(u_hat, v_hat)
        # centre[0] is the world y (walls px, nx) or x (walls py, ny) of the picture's centre
        coord = 1 if pic.wall in ("px", "nx") else 0
        t = (pic.centre[0] - origin[coord]) / u_hat[coord]
        corner = origin + t * u_hat - 0.5 * pic.size[0] * u_hat + (pic.centre[1] - pic.size[1] / 2 - z0) * v_hat + WALL_OFFSET * normal
        pts, a, b, frame, step = _rectangle(rng, corner, pic.size[0] * u_hat, pic.size[1] * v_hat, min(h, PICTURE_SPACING))
        if pic.image not in cache:
            cache[pic.image] = _load_image(manifest, pic.image)
        img = cache[pic.image]
        colours = _sample(img, a, 1.0 - b, img.shape[1] * step[0] / pic.size[0], wrap=False)
        add(pic.id or f"picture_{pic.image}", _splats(pts, frame, step, np.clip(colours, 0, 1)))
    for box in boxes:
        for origin, u, v in _box_faces(box, z0):
            mat = box.material
            pts, a, b, frame, step = _rectangle(rng, origin, u, v, mat.spacing or h)
            lu, lv = np.linalg.norm(u), np.linalg.norm(v)
            colours = _material_colours(manifest, mat, a, b, lu, lv, step[0], cache)
            shade = 0.85 + 0.15 * b[:, None] if v[2] > 0 else 1.0  # a little vertical shading on the sides
            add(box.id, _splats(pts, frame, step, np.clip(colours * shade, 0, 1)))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    sh = ((cat["rgb"] - 0.5) / C0)[:, None, :]
    scene = GaussianScene.from_arrays(cat["means"], cat["scales"], cat["quats"], cat["opacity"], sh, source=f"<{manifest.name}>")
    return LabelledSplats(scene, cat["label"].astype(np.int32), tuple(n for n, _ in table), tuple(c for _, c in table))


# ------------------------------------------------------------------- caching
def cache_dir() -> Path:
    """Where built splats are cached: $BEINGS_CACHE_DIR, else ~/.cache/beings-warp."""
    root = os.environ.get("BEINGS_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "beings-warp")
    return Path(root) / "scenes"


def _builder_code_hash() -> bytes:
    """Digest of the code a build runs: this module, the scene arrays and PLY writer (gaussians.py), SH (sh.py)."""
    here = Path(__file__).parent
    h = hashlib.sha256()
    for name in ("builder.py", "gaussians.py", "sh.py"):
        h.update(name.encode())
        h.update((here / name).read_bytes())
    return h.digest()


def cache_key(manifest: Manifest, boxes: tuple[Box, ...], spacing: float | None) -> str:
    """Hash of everything the splats depend on: manifest text, assets used, every box as given (id, class, centre,
    size, material), spacing, the builder version and its code."""
    hsh = hashlib.sha256(_builder_code_hash())
    hsh.update(f"v{BUILDER_VERSION}|{spacing}|{[repr(b) for b in boxes]}|".encode())
    hsh.update(manifest.text.encode())
    assets = manifest.path.parent / "assets"
    used = {p.image for p in manifest.pictures}
    used |= {m.texture for m in [manifest.floor, manifest.ceiling, *manifest.walls.values(), *(b.material for b in boxes)] if m.texture}
    for name in sorted(used):
        for ext in (".jpg", ".png"):
            if (assets / f"{name}{ext}").is_file():
                hsh.update(f"{name}{ext}".encode())
                hsh.update((assets / f"{name}{ext}").read_bytes())
    return hsh.hexdigest()[:16]


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build_cached(manifest: Manifest, boxes: tuple[Box, ...] | None = None, spacing: float | None = None, rebuild: bool = False):
    """build_splats through the on-disk cache (a standard 3DGS PLY plus a labels .npz that holds the key and the
    PLY's SHA-256); (splats, path, was_cached). An entry whose stored key or PLY hash does not match (stale,
    damaged or planted) is rebuilt."""
    boxes = manifest.boxes if boxes is None else boxes
    key = cache_key(manifest, boxes, spacing)
    ply = cache_dir() / f"{manifest.name}-{key}.ply"
    lab = ply.with_suffix(".labels.npz")
    if not rebuild and ply.is_file() and lab.is_file():
        try:
            with np.load(lab, allow_pickle=False) as z:
                labels, names, classes = z["labels"], tuple(z["names"].tolist()), tuple(z["classes"].tolist())
                stored = (str(z["key"]), str(z["ply_sha256"]))
            if stored == (key, _file_sha256(ply)):
                scene = GaussianScene.from_ply(ply)
                if len(labels) == scene.num_gaussians:
                    return LabelledSplats(scene, labels, names, classes), ply, True
        except (ValueError, OSError, KeyError, EOFError):
            pass  # a damaged, stale or planted cache entry is rebuilt below
    built = build_splats(manifest, boxes, spacing)
    ply.parent.mkdir(parents=True, exist_ok=True)
    built.scene.to_ply(ply)
    tmp = private_sibling(lab, ".part.npz")
    with open(tmp, "wb") as f:
        np.savez(f, labels=built.labels, names=np.array(built.names), classes=np.array(built.classes), key=np.array(key), ply_sha256=np.array(_file_sha256(ply)))
    replace_from(tmp, lab)
    return built, ply, False
