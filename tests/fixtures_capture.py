"""Synthetic trained captures for tests/test_capture.py: PLYs in trainers' frames, and their camera files.

Each scene is built in a metric z-up world, then moved into a PLY frame by a known similarity
ply = S R world + t (S PLY units per metre), as a trainer's frame differs from the world:

- `object_capture`: a figure (a body, a head, two legs) on an optional ground disc, in a generator's y-up frame
  (ply = 37 (x, z, -y), yawed), with a ring of cameras written as the Inria code's cameras.json.
- `room_capture`: a 6 x 8 x 2.6 m room (floor, four walls, part of a ceiling, a table, a shelf, a sofa) with floaters
  (small faint splats in the air) and oversized splats (sigma 3..6 m), in a COLMAP-like y-down frame
  (ply = S (x, -z, y), yawed and tilted a little, units in the hundreds), with a walk of hand-held cameras written
  as transforms.json and as COLMAP text and binary models.

The writers follow the formats' documentation (see beings_warp/scene/capture.py), independently of the readers.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beings_warp.scene.gaussians import GaussianScene, rotmat_to_quat
from beings_warp.scene.sh import C0

Y_UP_FROM_WORLD = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # ply = (x, z, -y): world z -> ply y
Y_DOWN_FROM_WORLD = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # ply = (x, -z, y): world z -> ply -y


@dataclass
class Capture:
    """A synthetic capture: its PLY, camera files, and the truth they were made from."""

    ply: Path
    cameras: dict[str, Path]  # format -> file or folder
    ply_from_world: np.ndarray  # (4, 4) similarity S R | t
    world_cameras: np.ndarray  # (N, 4, 4) world-from-camera, OpenCV axes, metres
    ply_cameras: np.ndarray  # (N, 4, 4) ply-from-camera, OpenCV axes (rigid, PLY units)
    names: tuple[str, ...]
    width: int
    height: int
    fx: float
    fy: float
    room_lo: np.ndarray  # the true room (or the object's ground) in the world, metres
    room_hi: np.ndarray

    @property
    def units_per_metre(self) -> float:
        return float(np.cbrt(np.linalg.det(self.ply_from_world[:3, :3])))

    @property
    def up_ply(self) -> np.ndarray:
        """World +z in the PLY frame."""
        r = self.ply_from_world[:3, :3] / self.units_per_metre
        return r @ np.array([0.0, 0.0, 1.0])

    def to_ply(self, world_points: np.ndarray) -> np.ndarray:
        return world_points @ self.ply_from_world[:3, :3].T + self.ply_from_world[:3, 3]


def rotation_about(axis, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by angle (radians) about axis."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def look_at(eye, target) -> np.ndarray:
    """World-from-camera (4, 4), OpenCV axes, world z up: z forward, x = z x up (right), y = z x x (down)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    m[:3, 3] = eye
    return m


def hand_held(eye, yaw: float, pitch: float, roll: float) -> np.ndarray:
    """World-from-camera (4, 4), OpenCV axes: heading yaw (0 along +x), pitched down by pitch, rolled by roll."""
    base = look_at(eye, np.asarray(eye, float) + [math.cos(yaw), math.sin(yaw), 0.0])
    m = base.copy()
    m[:3, :3] = base[:3, :3] @ rotation_about([1, 0, 0], -pitch) @ rotation_about([0, 0, 1], roll)
    return m


def _surface(rng, centre, u, v, size_u, size_v, spacing, rgb, opacity=0.92) -> dict:
    """Flat splats tiling the rectangle centre + a u + b v (|a| <= size_u / 2, |b| <= size_v / 2) on a jittered grid."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    nu, nv = max(1, round(size_u / spacing)), max(1, round(size_v / spacing))
    a, b = np.meshgrid(((np.arange(nu) + 0.5) / nu - 0.5) * size_u, ((np.arange(nv) + 0.5) / nv - 0.5) * size_v, indexing="ij")
    means = np.asarray(centre, float) + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v
    n = np.cross(u, v)
    means += rng.normal(0.0, 0.01, means.shape) * [1, 1, 1] + rng.normal(0.0, 0.003, (len(means), 1)) * n
    rot = np.stack([u, v, n / np.linalg.norm(n)], axis=1)
    quats = np.tile(rotmat_to_quat(rot), (len(means), 1))
    scales = np.tile([0.6 * spacing, 0.6 * spacing, 0.005], (len(means), 1))
    colour = np.clip(np.asarray(rgb, float) + rng.normal(0, 0.05, (len(means), 3)), 0.02, 0.98)
    return {"means": means, "scales": scales, "quats": quats, "opacities": np.full(len(means), opacity), "rgb": colour}


def _box(rng, lo, hi, spacing, rgb) -> list[dict]:
    """The five visible faces (four sides and the top) of the box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c, s = (lo + hi) / 2, hi - lo
    ex, ey, ez = np.eye(3)
    return [
        _surface(rng, [c[0], c[1], hi[2]], ex, ey, s[0], s[1], spacing, rgb),
        _surface(rng, [hi[0], c[1], c[2]], ey, ez, s[1], s[2], spacing, rgb),
        _surface(rng, [lo[0], c[1], c[2]], -ey, ez, s[1], s[2], spacing, rgb),
        _surface(rng, [c[0], hi[1], c[2]], -ex, ez, s[0], s[2], spacing, rgb),
        _surface(rng, [c[0], lo[1], c[2]], ex, ez, s[0], s[2], spacing, rgb),
    ]


def _blob(rng, centre, radii, count, rgb) -> dict:
    """Small round splats on the surface of an ellipsoid."""
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    means = np.asarray(centre, float) + d * np.asarray(radii, float)
    q = rng.normal(size=(count, 4))
    return {"means": means, "scales": rng.uniform(0.01, 0.025, (count, 3)), "quats": q / np.linalg.norm(q, axis=1, keepdims=True),
            "opacities": np.full(count, 0.9), "rgb": np.clip(np.asarray(rgb) + rng.normal(0, 0.05, (count, 3)), 0.02, 0.98)}


def _scene(parts: list[dict], rng, sh_degree: int) -> GaussianScene:
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    k = (sh_degree + 1) ** 2
    sh = np.zeros((len(cat["means"]), k, 3))
    sh[:, 0, :] = (cat["rgb"] - 0.5) / C0
    if k > 1:
        sh[:, 1:, :] = rng.normal(0.0, 0.05, (len(sh), k - 1, 3))
    return GaussianScene.from_arrays(cat["means"], cat["scales"], cat["quats"], cat["opacities"], sh, source="<capture fixture>")


def _similarity(s: float, r: np.ndarray, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = s * r, t
    return m


def _to_ply_cameras(ply_from_world: np.ndarray, world_cameras: np.ndarray) -> np.ndarray:
    """Rigid ply-from-camera of world-from-camera poses: rotation R_pw R, centre S R_pw c + t."""
    s = np.cbrt(np.linalg.det(ply_from_world[:3, :3]))
    r = ply_from_world[:3, :3] / s
    out = np.einsum("ij,njk->nik", np.vstack([np.hstack([r, np.zeros((3, 1))]), [0, 0, 0, 1]]), world_cameras)
    out[:, :3, 3] = world_cameras[:, :3, 3] @ ply_from_world[:3, :3].T + ply_from_world[:3, 3]
    return out


# ----------------------------------------------------------------- camera files
def write_inria_cameras(path: Path, cap: Capture) -> Path:
    """cameras.json of the Inria code: per camera id, img_name, width, height, position (the centre), rotation (the
    world-from-camera matrix's rows), fx, fy."""
    cams = [
        {"id": i, "img_name": name, "width": cap.width, "height": cap.height, "position": m[:3, 3].tolist(),
         "rotation": [row.tolist() for row in m[:3, :3]], "fx": cap.fx, "fy": cap.fy}
        for i, (name, m) in enumerate(zip(cap.names, cap.ply_cameras))
    ]  # fmt: skip
    path.write_text(json.dumps(cams))
    return path


def write_transforms_json(path: Path, cap: Capture, per_frame: bool = False) -> Path:
    """nerfstudio's transforms.json: camera-to-world in OpenGL axes (camera y and z flipped), intrinsics at the top
    level (or per frame)."""
    intr = {"fl_x": cap.fx, "fl_y": cap.fy, "cx": cap.width / 2, "cy": cap.height / 2, "w": cap.width, "h": cap.height}
    frames = []
    for name, m in zip(cap.names, cap.ply_cameras):
        gl = m @ np.diag([1.0, -1.0, -1.0, 1.0])
        frames.append({"file_path": f"images/{name}", "transform_matrix": gl.tolist(), **(intr if per_frame else {})})
    data = {"camera_model": "OPENCV", **({} if per_frame else intr), "frames": frames}
    path.write_text(json.dumps(data, indent=1))
    return path


def _colmap_pose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q, t) of world-to-camera for a ply-from-camera m: R = m_R^T, t = -R c; q with qw >= 0."""
    r = m[:3, :3].T
    return rotmat_to_quat(r), -r @ m[:3, 3]


def write_colmap_text(folder: Path, cap: Capture, model: str = "PINHOLE") -> Path:
    """A COLMAP text model: cameras.txt (one camera of `model`) and images.txt (a pose line and a 2-D points line per
    image; every other image's points line is empty)."""
    folder.mkdir(parents=True, exist_ok=True)
    f, cx, cy = cap.fx, cap.width / 2, cap.height / 2
    params = {"PINHOLE": [f, cap.fy, cx, cy], "SIMPLE_PINHOLE": [f, cx, cy], "SIMPLE_RADIAL": [f, cx, cy, 0.01],
              "OPENCV": [f, cap.fy, cx, cy, 0.01, -0.002, 0.0, 0.0]}[model]  # fmt: skip
    (folder / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n"
        f"1 {model} {cap.width} {cap.height} {' '.join(repr(float(p)) for p in params)}\n"
    )
    lines = ["# Image list with two lines of data per image:", "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
             "#   POINTS2D[] as (X, Y, POINT3D_ID)", f"# Number of images: {len(cap.names)}"]
    for i, (name, m) in enumerate(zip(cap.names, cap.ply_cameras)):
        q, t = _colmap_pose(m)
        lines.append(f"{i + 1} {' '.join(repr(float(x)) for x in q)} {' '.join(repr(float(x)) for x in t)} 1 {name}")
        lines.append("" if i % 2 else "10.5 20.25 -1 11.0 7.5 3")
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    return folder


def write_colmap_bin(folder: Path, cap: Capture) -> Path:
    """A COLMAP binary model: cameras.bin (one PINHOLE camera, model id 1) and images.bin (two 2-D points an image)."""
    folder.mkdir(parents=True, exist_ok=True)
    cams = struct.pack("<Q", 1) + struct.pack("<iiQQ", 1, 1, cap.width, cap.height) + struct.pack("<4d", cap.fx, cap.fy, cap.width / 2, cap.height / 2)
    (folder / "cameras.bin").write_bytes(cams)
    out = [struct.pack("<Q", len(cap.names))]
    for i, (name, m) in enumerate(zip(cap.names, cap.ply_cameras)):
        q, t = _colmap_pose(m)
        out.append(struct.pack("<i7di", i + 1, *q, *t, 1) + name.encode() + b"\x00")
        out.append(struct.pack("<Q", 2) + struct.pack("<ddq", 1.0, 2.0, -1) + struct.pack("<ddq", 3.0, 4.0, 7))
    (folder / "images.bin").write_bytes(b"".join(out))
    return folder


# ----------------------------------------------------------------- the scenes
def object_capture(folder: Path, seed: int = 0, ground: bool = True, units_per_metre: float = 37.0, cameras: int = 24) -> Capture:
    """A 1 m figure (body, head, legs) standing at the origin on a ground disc of radius 1.2 m (or on nothing), in a
    y-up PLY frame, ply = 37 (x, z, -y) yawed and shifted; a ring of cameras at 2.5 m radius, 1.0..1.2 m high, all
    looking at the figure's middle, written as cameras.json (640 x 480, fx 500)."""
    rng = np.random.default_rng(seed)
    parts = [_blob(rng, [0, 0, 0.55], [0.22, 0.16, 0.25], 900, [0.8, 0.3, 0.2]), _blob(rng, [0, 0, 0.92], [0.11, 0.11, 0.12], 300, [0.9, 0.8, 0.6])]
    for y in (-0.08, 0.08):
        parts.append(_blob(rng, [0, y, 0.16], [0.05, 0.05, 0.16], 150, [0.2, 0.2, 0.6]))
    if ground:
        r = np.sqrt(rng.uniform(0, 1.2**2, 1800))
        a = rng.uniform(0, 2 * np.pi, 1800)
        disc = _surface(rng, [0, 0, 0], [1, 0, 0], [0, 1, 0], 0.1, 0.1, 0.1, [0.4, 0.6, 0.3])
        disc = {k: np.repeat(v[:1], 1800, axis=0) for k, v in disc.items()}
        disc["means"] = np.stack([r * np.cos(a), r * np.sin(a), rng.normal(0, 0.003, 1800)], 1)
        disc["scales"] = np.tile([0.03, 0.03, 0.004], (1800, 1))
        parts.append(disc)
    scene = _scene(parts, rng, sh_degree=0)
    r = Y_UP_FROM_WORLD @ rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    ply_from_world = _similarity(units_per_metre, r, rng.uniform(-20, 20, 3))
    world_cams = []
    for k in range(cameras):
        a = 2 * np.pi * k / cameras + rng.normal(0, 0.02)
        eye = [2.5 * math.cos(a), 2.5 * math.sin(a), rng.uniform(1.0, 1.2)]
        world_cams.append(look_at(eye, [0, 0, 0.5]))
    world_cams = np.array(world_cams)
    cap = Capture(
        ply=scene.transformed(ply_from_world).to_ply(folder / "object.ply"),
        cameras={},
        ply_from_world=ply_from_world,
        world_cameras=world_cams,
        ply_cameras=_to_ply_cameras(ply_from_world, world_cams),
        names=tuple(f"view_{k:03d}.png" for k in range(cameras)),
        width=640, height=480, fx=500.0, fy=500.0,
        room_lo=np.array([-1.2, -1.2, 0.0]), room_hi=np.array([1.2, 1.2, 1.04]),
    )  # fmt: skip
    cap.cameras["inria"] = write_inria_cameras(folder / "cameras.json", cap)
    return cap


ROOM = (np.array([-3.0, -4.0, 0.0]), np.array([3.0, 4.0, 2.6]))


def room_capture(
    folder: Path, seed: int = 0, units_per_metre: float | None = None, tilt_deg: float = 3.0, cameras: int = 30, sh_degree: int = 3, surface_scale: float = 1.0
) -> Capture:
    """The room of ROOM (floor, walls, a third of a ceiling, a table, a shelf, a sofa; spacing 0.2 m, splats of sigma
    0.12 m (the ceiling's 0.15 m) times `surface_scale`: a capture of large surface splats above 2) with 150
    floaters and 5 oversized splats (sigma 3..6 m whatever `surface_scale`), in a y-down PLY frame ply = S (x, -z, y), yawed at random, tilted by up to
    tilt_deg and shifted (S = units_per_metre, by default 30..60); a walk of `cameras` hand-held cameras 1.45..1.55 m
    high, pitched within 10 degrees and rolled within 3 (960 x 540, fx 700), written as transforms.json, a COLMAP
    text model (sparse_txt/) and a COLMAP binary model (sparse_bin/)."""
    rng = np.random.default_rng(seed)
    (x0, y0, _), (x1, y1, h) = ROOM
    sx, sy = x1 - x0, y1 - y0
    ex, ey, ez = np.eye(3)
    parts = [
        _surface(rng, [0, 0, 0], ex, ey, sx, sy, 0.2, [0.55, 0.45, 0.35]),
        _surface(rng, [x1, 0, h / 2], ey, ez, sy, h, 0.2, [0.8, 0.8, 0.75]),
        _surface(rng, [x0, 0, h / 2], -ey, ez, sy, h, 0.2, [0.75, 0.8, 0.8]),
        _surface(rng, [0, y1, h / 2], -ex, ez, sx, h, 0.2, [0.7, 0.75, 0.8]),
        _surface(rng, [0, y0, h / 2], ex, ez, sx, h, 0.2, [0.8, 0.7, 0.7]),
        _surface(rng, [0, y0 + sy / 6, h], ey, ex, sy / 3, sx, 0.25, [0.9, 0.9, 0.9]),
    ]
    parts += _box(rng, [-1.0, 0.5, 0.0], [0.2, 1.3, 0.75], 0.2, [0.5, 0.3, 0.1])  # table (as a block)
    parts += _box(rng, [x1 - 0.4, -2.5, 0.0], [x1 - 0.01, -0.5, 1.8], 0.2, [0.3, 0.3, 0.3])  # shelf at the +x wall
    parts += _box(rng, [-1.0, -3.9, 0.0], [1.0, -3.0, 0.8], 0.2, [0.2, 0.4, 0.6])  # sofa at the -y wall
    for part in parts:  # after the draws: the same scene but for the surfaces' sizes
        part["scales"] = part["scales"] * surface_scale
    n_float = 150
    floaters = {"means": rng.uniform([x0, y0, 0.3], [x1, y1, h - 0.2], (n_float, 3)), "scales": rng.uniform(0.02, 0.1, (n_float, 3)),
                "quats": np.tile([1.0, 0, 0, 0], (n_float, 1)), "opacities": rng.uniform(0.02, 0.3, n_float),
                "rgb": rng.uniform(0.2, 0.8, (n_float, 3))}  # fmt: skip
    huge = {"means": rng.uniform([x0, y0, 0.5], [x1, y1, h], (5, 3)), "scales": rng.uniform(3.0, 6.0, (5, 3)),
            "quats": np.tile([1.0, 0, 0, 0], (5, 1)), "opacities": np.full(5, 0.6), "rgb": np.full((5, 3), 0.5)}  # fmt: skip
    scene = _scene(parts + [floaters, huge], rng, sh_degree)
    s = rng.uniform(30.0, 60.0) if units_per_metre is None else units_per_metre
    tilt = rotation_about(rng.normal(size=3), math.radians(rng.uniform(0, tilt_deg)))
    r = tilt @ Y_DOWN_FROM_WORLD @ rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    ply_from_world = _similarity(s, r, rng.uniform(-150, 150, 3))
    world_cams = []
    for _ in range(cameras):
        eye = [rng.uniform(x0 + 0.8, x1 - 0.8), rng.uniform(y0 + 1.0, y1 - 1.0), rng.uniform(1.45, 1.55)]
        world_cams.append(hand_held(eye, rng.uniform(-np.pi, np.pi), math.radians(rng.uniform(-10, 10)), math.radians(rng.uniform(-3, 3))))
    world_cams = np.array(world_cams)
    cap = Capture(
        ply=scene.transformed(ply_from_world).to_ply(folder / "room.ply"),
        cameras={},
        ply_from_world=ply_from_world,
        world_cameras=world_cams,
        ply_cameras=_to_ply_cameras(ply_from_world, world_cams),
        names=tuple(f"frame_{k:05d}.jpg" for k in range(cameras)),
        width=960, height=540, fx=700.0, fy=700.0,
        room_lo=ROOM[0], room_hi=ROOM[1],
    )  # fmt: skip
    cap.cameras["transforms"] = write_transforms_json(folder / "transforms.json", cap)
    cap.cameras["colmap_txt"] = write_colmap_text(folder / "sparse_txt" / "0", cap)
    cap.cameras["colmap_bin"] = write_colmap_bin(folder / "sparse_bin" / "0", cap)
    return cap


def big_splat_capture(folder: Path, seed: int = 0, units_per_metre: float = 20.0, cameras: int = 16, median_sigma: float = 0.44) -> Capture:
    """`synthetic.big_splat_room(seed=seed)` (issue 39's shop aisle: 8 x 6 x 3 m, two rows of shelves 1.8 m high
    along a 2 m aisle, 9,080 splats of which a tenth opaque, median sigma_max `median_sigma`) in a y-down PLY frame
    ply = S (x, -z, y) yawed at random and shifted (S = units_per_metre), with a walk of `cameras` hand-held cameras
    down the aisle (x in -2.5..2.5 m, |y| <= 0.4 m, 1.15..1.25 m high, facing along it within 20 degrees, pitched
    and rolled within 3), written as transforms.json (640 x 480, fx 500)."""
    from beings_warp.scene.synthetic import BIG_SPLAT_ROOM_SIZE, big_splat_room

    rng = np.random.default_rng(seed)
    lx, ly, lz = BIG_SPLAT_ROOM_SIZE
    scene = big_splat_room(seed=seed, median_sigma=median_sigma)
    r = Y_DOWN_FROM_WORLD @ rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi))
    ply_from_world = _similarity(units_per_metre, r, rng.uniform(-50, 50, 3))
    world_cams = []
    for k in range(cameras):
        eye = [rng.uniform(-2.5, 2.5), rng.uniform(-0.4, 0.4), rng.uniform(1.15, 1.25)]
        yaw = (0.0 if k % 2 else np.pi) + math.radians(rng.uniform(-20, 20))
        world_cams.append(hand_held(eye, yaw, math.radians(rng.uniform(-3, 3)), math.radians(rng.uniform(-3, 3))))
    world_cams = np.array(world_cams)
    cap = Capture(
        ply=scene.transformed(ply_from_world).to_ply(folder / "aisle.ply"),
        cameras={},
        ply_from_world=ply_from_world,
        world_cameras=world_cams,
        ply_cameras=_to_ply_cameras(ply_from_world, world_cams),
        names=tuple(f"aisle_{k:03d}.jpg" for k in range(cameras)),
        width=640, height=480, fx=500.0, fy=500.0,
        room_lo=np.array([-lx / 2, -ly / 2, 0.0]), room_hi=np.array([lx / 2, ly / 2, lz]),
    )  # fmt: skip
    cap.cameras["transforms"] = write_transforms_json(folder / "transforms.json", cap)
    return cap
