"""Bringing in a user's trained 3DGS capture: a manifest for its PLY (`beings scene import`).

A trained capture lives in its trainer's frame: COLMAP's (the first camera's axes, so y is roughly down, in
arbitrary units), nerfstudio's, gsplat's normalised one, or a generator's (y up). The import finds the similarity

    world = s R ply + t,   R up = e_z,   s = metres per PLY unit,
    t = (-c_x, -c_y, -s h_floor): the floor at z = 0, the room's box centred on x = y = 0,

where up is the PLY frame's unit up vector and h_floor the floor's height along it, and writes it as the manifest's
`[ply] world_from_ply`, with the room box, the search box and the camera measured in that (metric) world frame.

The up axis and the floor, in order of trust:

1. With camera poses (`read_cameras`): the prior up is the cameras' mean up, u_c = normalise(mean_i(-y_i)), -y_i the
   up of camera i's OpenCV axes (people hold cameras level on average, and a ring's tilts cancel). The floor is then
   the densest slab of opaque splats below every camera, searched over directions within 12 degrees of u_c; where
   it is a plane (enough splats, spread over the room) its least-squares normal replaces u_c. With no such plane
   (an object on nothing) u_c stays and the floor is the opaque splats' 1st percentile along it.
2. With `--up` (a PLY axis), the same with that axis as the prior and no cameras to stay below.
3. From the splats alone: over directions d of a hemisphere (1500, then finer around the best), the heights p.d of
   the opaque splats are binned (bin = 1/150 of the splats' robust extent) and each end of their range (the lowest
   and the highest 30 %) scored by its densest three-bin slab's share of the splats: a room's floor, ceiling and
   walls are such end planes. The direction whose end plane is densest is the floor's normal; the floor is the
   end whose slab holds at least 1.5 times the other end's, else the end toward which the rest of the splats lean
   (furniture stands on the floor). The normal is refined by a plane fit to the slab.
   This fails where the floor is not the capture's largest flat end: a corridor whose shelves or walls hold more
   splats than its floor, a floor hidden by clutter, an object with no ground (a generated figure), a ceiling as
   dense as the floor over furniture that hangs as high as it stands, or a reflective floor whose mirrored splats
   lie below it. Pass `--cameras` or `--up` there; room.png shows what was found.

The scale is `--scale`, or `--camera-height H` (the cameras' median height above the floor becomes H metres), or 1
with a warning: a PLY frame's units are arbitrary (COLMAP's are set by its first pair of images).

The planner's size limit on obstacle splats, [occupancy] max_sigma, is relative to the capture's own splats
(`occupancy.relative_max_sigma`, `ImportConfig.max_sigma_rule`): max(0.25 m, 3 x the median sigma_max of the splats
of opacity >= 0.5, in the world frame), so surfaces made of large splats stay obstacles and splats far larger than
the typical one (background, sky, blur) do not; the manifest's comment and the summary say how it was found.
Those kept mark r + sigmas x sigma_max around them ([occupancy] sigmas, 2), which for large splats can fill the
room: the import builds the planner's map it is about to write (`measure_free_space`: the layer of
`Occupancy.from_splats`' voxels at camera height over the search box, on the CPU) and, where less than
`FreeSpaceRule.min_free` (20 %) of them is free, lowers sigmas through 2, 1.5, 1, 0.75, 0.5 until it is met
(`occupancy.lower_sigmas`), writing the value chosen with the share at each value tried; where no value frees a
voxel it warns (a run on the manifest would stop at once with BlockedError). Without --scale or --camera-height
(the PLY's units taken for metres, so the robot's radius and the search heights are not physical) it measures
and reports the share at 2 but does not lower it.

Camera files (all give OpenCV camera axes in the PLY frame, `CapturePoses`):
- the Inria code's cameras.json: a list of {id, img_name, width, height, position (the centre), rotation (3x3 rows of
  world-from-camera), fx, fy};
- nerfstudio's transforms.json: frames[].transform_matrix, camera-to-world in OpenGL axes (x right, y up, z back),
  so ply_from_camera = T diag(1, -1, -1, 1); fl_x, fl_y, cx, cy, w, h at the top level or per frame (or
  camera_angle_x). Beware: a splatfacto PLY lies in nerfstudio's dataparser frame (dataparser_transforms.json maps
  transforms.json's frame into it), so the two disagree unless that transform is applied first;
- a COLMAP model folder (sparse/0) with images.txt + cameras.txt (or images.bin + cameras.bin): QW QX QY QZ TX TY TZ
  world-to-camera, x_cam = R(q) x + t, so the centre is -R^T t; PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL,
  OPENCV and FULL_OPENCV intrinsics (other models: poses only).
A file that cannot be read raises CaptureError naming the file, the field and the value.
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from beings_warp.atomic import private_sibling, replace_from
from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat, split_similarity
from beings_warp.scene.occupancy import (
    FreeSpaceRule,
    OccupancyConfig,
    OccupancyLayer,
    RelativeSigma,
    lower_sigmas,
    opaque_sigma_percentile,
    relative_max_sigma,
)

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])  # flips camera y and z: OpenGL (y up, z back) <-> OpenCV (y down, z forward)
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}
# COLMAP's camera models: id -> (name, number of parameters); the pinhole-like ones start f, cx, cy or fx, fy, cx, cy.
COLMAP_MODELS = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5), 4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12),
}  # fmt: skip
SINGLE_FOCAL = ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")
TWO_FOCAL = ("PINHOLE", "OPENCV", "FULL_OPENCV")
ROTATION_TOLERANCE = 1e-3  # max |R^T R - I| of a rotation read from a file


class CaptureError(ValueError):
    """A capture (camera file or import setting) that cannot be used; the message names the file, field and value."""


# ------------------------------------------------------------------ camera poses
@dataclass(frozen=True, eq=False)
class CapturePoses:
    """The cameras of a capture in the PLY frame: ply_from_camera (N, 4, 4) rigid, OpenCV axes (x right, y down,
    z forward); pinhole intrinsics per camera in pixels (NaN where the file gives none)."""

    source: str
    names: tuple[str, ...]
    ply_from_camera: np.ndarray
    width: np.ndarray
    height: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.names)

    @property
    def centres(self) -> np.ndarray:
        """(N, 3) camera centres."""
        return self.ply_from_camera[:, :3, 3]

    @property
    def ups(self) -> np.ndarray:
        """(N, 3) each camera's up, -y of its OpenCV axes."""
        return -self.ply_from_camera[:, :3, 1]

    @property
    def forwards(self) -> np.ndarray:
        """(N, 3) each camera's viewing direction, +z of its OpenCV axes."""
        return self.ply_from_camera[:, :3, 2]


def _fail(src: str, where: str, msg: str) -> CaptureError:
    return CaptureError(f"{src}: {where}: {msg}" if where else f"{src}: {msg}")


def _short(value, limit: int = 120) -> str:
    """A value for an error message: rounded, and cut at `limit` characters."""
    try:
        arr = np.asarray(value, dtype=np.float64)
        text = repr(np.round(arr, 4).tolist()) if arr.ndim else repr(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _number(src: str, where: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(src, where, f"expected a finite number, got {_short(value)}")
    if positive and value <= 0:
        raise _fail(src, where, f"must be > 0, got {value!r}")
    return float(value)


def _matrix(src: str, where: str, value, shape: tuple[int, int]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(src, where, f"expected a {shape[0]}x{shape[1]} array of numbers, got {_short(value)}") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise _fail(src, where, f"expected a {shape[0]}x{shape[1]} array of finite numbers, got {_short(value)}")
    return arr


def checked_rotation(src: str, where: str, r: np.ndarray) -> np.ndarray:
    """A rotation read from a file: refused unless max |R^T R - I| <= 1e-3 and det R > 0; returned as the nearest
    rotation, U V^T of R's SVD (so round-off in the file does not shear the pose)."""
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > ROTATION_TOLERANCE:
        raise _fail(src, where, f"not a rotation: not orthonormal (max |R^T R - I| = {err:.3g}), got {_short(r)}")
    if np.linalg.det(r) < 0:
        raise _fail(src, where, f"not a rotation: a reflection (det = {np.linalg.det(r):.3g}), got {_short(r)}")
    u, _, vt = np.linalg.svd(r)
    return u @ vt


def rigid(rotation: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The 4x4 [R | c; 0 0 0 1]."""
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rotation, centre
    return m


def opengl_to_opencv(camera_to_world: np.ndarray) -> np.ndarray:
    """An OpenGL-axes camera-to-world matrix as OpenCV axes: T diag(1, -1, -1, 1) (camera y and z flipped)."""
    return camera_to_world @ OPENGL_TO_OPENCV


def colmap_camera_pose(q_wxyz: np.ndarray, t: np.ndarray) -> np.ndarray:
    """COLMAP's world-to-camera (q, t), x_cam = R(q) x + t, as ply_from_camera = [R^T | -R^T t]."""
    r = quat_to_rotmat(np.asarray(q_wxyz, dtype=np.float64) / np.linalg.norm(q_wxyz))
    return rigid(r.T, -r.T @ np.asarray(t, dtype=np.float64))


def _read_json(path: Path):
    src = str(path)
    if not path.is_file():
        raise CaptureError(f"{src}: no such file")
    try:
        return json.loads(path.read_text())
    except UnicodeDecodeError:
        raise CaptureError(f"{src}: not a text file") from None
    except json.JSONDecodeError as exc:
        raise CaptureError(f"{src}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None


def read_inria_cameras(path: str | os.PathLike, data=None) -> CapturePoses:
    """The Inria code's cameras.json: a list of {id, img_name, width, height, position, rotation, fx, fy}; rotation's
    rows are those of the world-from-camera matrix (OpenCV axes), position the centre; cx, cy = width / 2, height / 2."""
    path = Path(path)
    src = str(path)
    data = _read_json(path) if data is None else data
    if not isinstance(data, list) or not data:
        raise CaptureError(f"{src}: expected a non-empty list of cameras ({{id, img_name, position, rotation, ...}}), got {_short(data)}")
    names, mats, w, h, fx, fy = [], [], [], [], [], []
    for i, cam in enumerate(data):
        where = f"[{i}]"
        if not isinstance(cam, dict):
            raise _fail(src, where, f"expected a camera object, got {_short(cam)}")
        for key in ("position", "rotation", "width", "height", "fx", "fy"):
            if key not in cam:
                raise _fail(src, f"{where}.{key}", "missing")
        centre = _vector(src, f"{where}.position", cam["position"], 3)
        rot = checked_rotation(src, f"{where}.rotation", _matrix(src, f"{where}.rotation", cam["rotation"], (3, 3)))
        mats.append(rigid(rot, centre))
        w.append(_number(src, f"{where}.width", cam["width"], positive=True))
        h.append(_number(src, f"{where}.height", cam["height"], positive=True))
        fx.append(_number(src, f"{where}.fx", cam["fx"], positive=True))
        fy.append(_number(src, f"{where}.fy", cam["fy"], positive=True))
        names.append(str(cam.get("img_name", cam.get("id", i))))
    w_, h_ = np.array(w), np.array(h)
    return CapturePoses(src, tuple(names), np.array(mats), w_, h_, np.array(fx), np.array(fy), w_ / 2, h_ / 2)


def _vector(src: str, where: str, value, n: int) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise _fail(src, where, f"expected {n} numbers, got {_short(value)}")
    return np.array([_number(src, f"{where}[{k}]", v) for k, v in enumerate(value)])


def frame_image_size(folder: Path, file_path: str) -> tuple[float, float] | None:
    """(w, h) of a transforms.json frame's image (file_path relative to the file's folder, with or without its
    extension, as Blender-style files write it); None where no such image can be read."""
    import cv2

    base = folder / file_path
    for candidate in (base, base.with_name(base.name + ".png"), base.with_name(base.name + ".jpg")):
        if candidate.is_file():
            image = cv2.imread(str(candidate), cv2.IMREAD_UNCHANGED)
            if image is not None:
                return float(image.shape[1]), float(image.shape[0])
    return None


def read_transforms_json(path: str | os.PathLike, data=None) -> CapturePoses:
    """nerfstudio's transforms.json: frames[].transform_matrix (camera-to-world, OpenGL axes), intrinsics fl_x, fl_y,
    cx, cy, w, h per frame or at the top level (fl_x from camera_angle_x as w / (2 tan(angle / 2)) where that is given)."""
    path = Path(path)
    src = str(path)
    data = _read_json(path) if data is None else data
    if not isinstance(data, dict) or "frames" not in data:
        raise CaptureError(f"{src}: expected an object with 'frames' (a transforms.json), got {_short(data)}")
    frames = data["frames"]
    if not isinstance(frames, list) or not frames:
        raise _fail(src, "frames", f"expected a non-empty list of frames, got {_short(frames)}")
    names, mats = [], []
    intr = {k: [] for k in ("w", "h", "fl_x", "fl_y", "cx", "cy")}
    image_size = None  # (w, h) of the first frame's image, where the file gives no size
    for i, fr in enumerate(frames):
        where = f"frames[{i}]"
        if not isinstance(fr, dict):
            raise _fail(src, where, f"expected a frame object, got {_short(fr)}")
        if "transform_matrix" not in fr:
            raise _fail(src, f"{where}.transform_matrix", "missing")
        raw = fr["transform_matrix"]
        rows = len(raw) if isinstance(raw, list) else 0
        m = _matrix(src, f"{where}.transform_matrix", raw, (rows if rows in (3, 4) else 4, 4))
        if rows == 4 and not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
            raise _fail(src, f"{where}.transform_matrix", f"bottom row must be (0, 0, 0, 1), got {_short(m[3])}")
        rot = checked_rotation(src, f"{where}.transform_matrix", m[:3, :3])
        mats.append(opengl_to_opencv(rigid(rot, m[:3, 3])))
        names.append(str(fr.get("file_path", i)))

        def get(key: str, positive: bool = True, fr=fr, where=where) -> float:
            """The frame's value of key, else the top level's, else NaN."""
            if key in fr:
                return _number(src, f"{where}.{key}", fr[key], positive)
            if key in data:
                return _number(src, key, data[key], positive)
            return math.nan

        w, h = get("w"), get("h")
        if math.isnan(w) and math.isnan(h) and "file_path" in fr:  # a Blender-style file: the images give the size
            if image_size is None:
                image_size = frame_image_size(path.parent, str(fr["file_path"])) or (math.nan, math.nan)
            w, h = image_size
        fl_x = get("fl_x")
        if math.isnan(fl_x) and not math.isnan(w):
            angle = get("camera_angle_x")
            fl_x = w / (2 * math.tan(angle / 2)) if 0 < angle < math.pi else math.nan
        fl_y = get("fl_y")
        intr["w"].append(w)
        intr["h"].append(h)
        intr["fl_x"].append(fl_x)
        intr["fl_y"].append(fl_x if math.isnan(fl_y) else fl_y)
        intr["cx"].append(w / 2 if math.isnan(get("cx", False)) else get("cx", False))
        intr["cy"].append(h / 2 if math.isnan(get("cy", False)) else get("cy", False))
    a = {k: np.array(v) for k, v in intr.items()}
    notes = () if np.all(np.isfinite(a["fl_x"])) else (f"{src}: no intrinsics (fl_x or camera_angle_x, w, h) for some frames; the manifest's camera is the default",)
    return CapturePoses(src, tuple(names), np.array(mats), a["w"], a["h"], a["fl_x"], a["fl_y"], a["cx"], a["cy"], notes)


def colmap_intrinsics(model: str, params: np.ndarray) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of a pinhole-like COLMAP model (its leading parameters), NaN for the others."""
    if model in SINGLE_FOCAL:
        return float(params[0]), float(params[0]), float(params[1]), float(params[2])
    if model in TWO_FOCAL:
        return float(params[0]), float(params[1]), float(params[2]), float(params[3])
    return (math.nan,) * 4


def _colmap_cameras_txt(path: Path) -> dict[int, tuple[str, float, float, np.ndarray]]:
    """cameras.txt: CAMERA_ID MODEL WIDTH HEIGHT PARAMS[] a line, '#' comments."""
    src = str(path)
    counts = {name: n for name, n in COLMAP_MODELS.values()}
    cams = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        where = f"line {lineno}"
        if len(f) < 4:
            raise _fail(src, where, f"expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[] (at least 4 fields), got {len(f)}: {line.strip()!r}")
        model = f[1]
        try:
            cam_id, width, height = int(f[0]), float(f[2]), float(f[3])
            params = np.array([float(x) for x in f[4:]])
        except ValueError:
            raise _fail(src, where, f"expected integers and numbers, got {line.strip()!r}") from None
        if model in counts and len(params) != counts[model]:
            raise _fail(src, where, f"{model} takes {counts[model]} parameters, got {len(params)}: {line.strip()!r}")
        cams[cam_id] = (model, width, height, params)
    return cams


def _colmap_images_txt(path: Path) -> list[tuple[str, np.ndarray, np.ndarray, int]]:
    """images.txt: two lines per image, IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, then its POINTS2D[] as
    (X, Y, POINT3D_ID) triples (possibly empty); '#' comments."""
    src = str(path)
    images = []
    expect_points = False
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("#"):
            continue
        f = line.split()
        where = f"line {lineno}"
        if expect_points:
            expect_points = False
            if len(f) % 3:
                raise _fail(src, where, f"expected the image's POINTS2D as (X, Y, POINT3D_ID) triples, got {len(f)} fields")
            continue
        if not f:
            continue  # blank lines between records or at the end
        if len(f) < 10:
            raise _fail(src, where, f"expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (10 fields), got {len(f)}: {line.strip()!r}")
        try:
            q = np.array([float(x) for x in f[1:5]])
            t = np.array([float(x) for x in f[5:8]])
            cam_id = int(f[8])
        except ValueError:
            raise _fail(src, where, f"expected numbers for QW..TZ and an integer CAMERA_ID, got {line.strip()!r}") from None
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
            raise _fail(src, where, f"non-finite pose {line.strip()!r}")
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > ROTATION_TOLERANCE:
            raise _fail(src, where, f"QW QX QY QZ is not a unit quaternion (norm {norm:.6g}): {_short(q)}")
        images.append((" ".join(f[9:]), q, t, cam_id))
        expect_points = True
    return images


def _unpack(src: str, buf: bytes, offset: int, fmt: str) -> tuple[tuple, int]:
    size = struct.calcsize(fmt)
    if offset + size > len(buf):
        raise CaptureError(f"{src}: truncated at byte {offset} (wanted {size} more bytes)")
    return struct.unpack_from(fmt, buf, offset), offset + size


def _colmap_cameras_bin(path: Path) -> dict[int, tuple[str, float, float, np.ndarray]]:
    """cameras.bin: uint64 count; per camera int32 id, int32 model id, uint64 width, uint64 height, float64 params[]."""
    src, buf = str(path), path.read_bytes()
    (n,), off = _unpack(src, buf, 0, "<Q")
    cams = {}
    for k in range(n):
        (cam_id, model_id, width, height), off = _unpack(src, buf, off, "<iiQQ")
        if model_id not in COLMAP_MODELS:
            raise _fail(src, f"camera {k}", f"unknown COLMAP model id {model_id} (known: 0..{max(COLMAP_MODELS)})")
        model, count = COLMAP_MODELS[model_id]
        params, off = _unpack(src, buf, off, f"<{count}d")
        cams[cam_id] = (model, float(width), float(height), np.array(params))
    return cams


def _colmap_images_bin(path: Path) -> list[tuple[str, np.ndarray, np.ndarray, int]]:
    """images.bin: uint64 count; per image int32 id, float64 qw qx qy qz tx ty tz, int32 camera id, a NUL-ended name,
    uint64 number of 2-D points, then (float64 x, float64 y, int64 point id) each."""
    src, buf = str(path), path.read_bytes()
    (n,), off = _unpack(src, buf, 0, "<Q")
    images = []
    for k in range(n):
        vals, off = _unpack(src, buf, off, "<i7di")
        end = buf.find(b"\x00", off)
        if end < 0:
            raise _fail(src, f"image {k}", "truncated name")
        name = buf[off:end].decode("utf-8", "replace")
        (npts,), off = _unpack(src, buf, end + 1, "<Q")
        off += 24 * npts
        if off > len(buf):
            raise _fail(src, f"image {k} ({name})", f"truncated 2-D points ({npts} declared)")
        q, t = np.array(vals[1:5]), np.array(vals[5:8])
        norm = float(np.linalg.norm(q))
        if not np.isfinite(norm) or abs(norm - 1.0) > ROTATION_TOLERANCE:
            raise _fail(src, f"image {k} ({name})", f"qvec is not a unit quaternion (norm {norm:.6g}): {_short(q)}")
        images.append((name, q, t, int(vals[8])))
    return images


def read_colmap_model(path: str | os.PathLike) -> CapturePoses:
    """A COLMAP model: a folder (sparse/0) holding images.txt + cameras.txt or images.bin + cameras.bin, or one of
    those files (its sibling is read with it)."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    if not path.exists():
        raise CaptureError(f"{path}: no such file or folder")
    kind = ".bin" if (path.suffix == ".bin" or (path.is_dir() and not (folder / "images.txt").is_file() and (folder / "images.bin").is_file())) else ".txt"
    images_path, cameras_path = folder / f"images{kind}", folder / f"cameras{kind}"
    for p in (images_path, cameras_path):
        if not p.is_file():
            raise CaptureError(f"{p}: no such file (a COLMAP model needs images{kind} and cameras{kind})")
    try:
        cams = _colmap_cameras_bin(cameras_path) if kind == ".bin" else _colmap_cameras_txt(cameras_path)
        images = _colmap_images_bin(images_path) if kind == ".bin" else _colmap_images_txt(images_path)
    except UnicodeDecodeError:
        raise CaptureError(f"{images_path}: not a text file (a binary model is images.bin)") from None
    if not images:
        raise CaptureError(f"{images_path}: no images")
    names, mats, intr, notes = [], [], [], []
    for name, q, t, cam_id in sorted(images, key=lambda im: im[0]):
        if cam_id not in cams:
            raise CaptureError(f"{images_path}: image {name!r}: CAMERA_ID {cam_id} is not in {cameras_path.name} (has {sorted(cams)})")
        model, w, h, params = cams[cam_id]
        names.append(name)
        mats.append(colmap_camera_pose(q, t))
        intr.append((w, h, *colmap_intrinsics(model, params)))
        if model not in SINGLE_FOCAL + TWO_FOCAL and not notes:
            notes.append(f"{cameras_path}: camera model {model} is no pinhole; its poses are used, not its intrinsics")
    a = np.array(intr)
    return CapturePoses(str(images_path), tuple(names), np.array(mats), a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], tuple(notes))


def read_cameras(path: str | os.PathLike) -> CapturePoses:
    """Camera poses from a cameras.json (a list), a transforms.json (an object with frames) or a COLMAP model."""
    path = Path(path)
    if path.is_dir() or path.suffix in (".txt", ".bin"):
        return read_colmap_model(path)
    data = _read_json(path)
    if isinstance(data, list):
        return read_inria_cameras(path, data)
    if isinstance(data, dict) and "frames" in data:
        return read_transforms_json(path, data)
    raise CaptureError(
        f"{path}: neither a cameras.json (a list of cameras) nor a transforms.json (an object with 'frames'), got {_short(data)}"
    )


# ------------------------------------------------------------------ geometry
@dataclass(frozen=True)
class ImportConfig:
    """Settings of `import_capture`."""

    scale: float | None = None  # metres per PLY unit
    camera_height: float | None = None  # the cameras' median height above the floor, metres (sets the scale)
    up: str | None = None  # a PLY axis ("+x", "-y", ...) to take as the prior up instead of finding it
    name: str | None = None  # the manifest's name (default: the manifest file's stem)
    opaque: float = 0.5  # splats of this opacity or more shape the statistics (the planner's occupancy threshold)
    percentiles: tuple[float, float] = (1.0, 99.0)  # the room box's robust bounds of the opaque splats
    search_band: tuple[float, float] = (0.8, 1.6)  # the search box's heights above the floor without cameras, metres
    camera_margin: float = 0.1  # metres around the cameras' heights for the search box
    robot_radius: float = 0.25
    search_cell: float = 0.5
    view_width: int = 320  # the manifest camera's width; its height keeps the capture's aspect
    max_points: int = 200_000  # opaque splats used for the statistics (a fixed random subset beyond)
    search_points: int = 20_000  # of those, the ones the direction searches bin
    seed: int = 0
    max_sigma_rule: RelativeSigma = field(default_factory=RelativeSigma)  # the manifest's [occupancy] max_sigma, relative to the capture's splats
    free_space: FreeSpaceRule = field(default_factory=FreeSpaceRule)  # the free share the manifest's [occupancy] sigmas must leave
    device: str = "cpu"  # the Warp device the free-space check marks its voxels on

    def __post_init__(self) -> None:
        for name in ("scale", "camera_height"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise CaptureError(f"--{name.replace('_', '-')} must be a positive number, got {v}")
        if self.scale is not None and self.camera_height is not None:
            raise CaptureError(f"give --scale or --camera-height, not both (got {self.scale} and {self.camera_height})")
        if self.up is not None and self.up not in AXES and f"+{self.up}" not in AXES:
            raise CaptureError(f"--up must be one of {', '.join(AXES)}, got {self.up!r}")


def axis_vector(text: str) -> np.ndarray:
    """The unit PLY axis named "+x", "-y", "z" (= "+z"), ..."""
    return np.array(AXES[text if text in AXES else f"+{text}"], dtype=np.float64)


def opaque_points(scene: GaussianScene, cfg: ImportConfig) -> tuple[np.ndarray, np.ndarray]:
    """Means (M, 3) and largest sigmas (M,) of the splats that shape the statistics: opacity >= cfg.opaque and sigma
    <= 5 % of the opaque splats' robust extent (oversized splats have centres anywhere), at most cfg.max_points of them."""
    keep = scene.opacities >= cfg.opaque
    if keep.sum() < 10:
        keep = scene.opacities >= np.quantile(scene.opacities, 0.5)  # a capture of faint splats: its denser half
    means = scene.means[keep].astype(np.float64)
    sigma = scene.scales[keep].max(axis=1).astype(np.float64)
    compact = sigma <= 0.05 * robust_extent(means)
    means, sigma = means[compact], sigma[compact]
    if len(means) > cfg.max_points:
        pick = np.sort(np.random.default_rng(cfg.seed).choice(len(means), cfg.max_points, replace=False))
        means, sigma = means[pick], sigma[pick]
    return means, sigma


def robust_box(points: np.ndarray, percentiles: tuple[float, float] = (1.0, 99.0)) -> tuple[np.ndarray, np.ndarray]:
    """The per-axis percentiles (lo, hi) of points (M, 3): a box that ignores the few points outside it."""
    return np.percentile(points, percentiles[0], axis=0), np.percentile(points, percentiles[1], axis=0)


def robust_extent(points: np.ndarray) -> float:
    """The diagonal of the points' 1st..99th percentile box (the length scale of the searches' bins)."""
    lo, hi = robust_box(points)
    return float(max(np.linalg.norm(hi - lo), 1e-9))


def fibonacci_cap(axis: np.ndarray, max_angle: float, n: int) -> np.ndarray:
    """n unit directions (n, 3) spread evenly over the cap within max_angle (radians) of axis: a Fibonacci spiral,
    cos(theta_i) = 1 - (1 - cos(max_angle)) (i + 1/2) / n, phi_i = i pi (3 - sqrt 5), rotated from e_z onto axis."""
    i = np.arange(n) + 0.5
    cos_t = 1.0 - (1.0 - math.cos(max_angle)) * i / n
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
    phi = np.arange(n) * math.pi * (3.0 - math.sqrt(5.0))
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    return local @ rotation_to_up(axis)  # rows of R map world to local, so local @ R maps e_z to axis


def end_planes(points: np.ndarray, dirs: np.ndarray, bin_width: float, end: float = 0.3, below: np.ndarray | None = None) -> np.ndarray:
    """For each unit direction d of dirs (D, 3): the heights h = p.d of points (M, 3), binned from their 0.5th
    percentile in bins of bin_width; a slab is three adjacent bins. Returns (D, 4): the share of the points in the
    densest slab whose centre lies in the lowest `end` of [h_0.5, h_99.5] (and below[d] - bin_width where `below`
    (D,) is given), that slab's centre height, and the share and height of the densest slab in the highest `end`
    (a share of 0 and height NaN where no slab qualifies)."""
    out = np.zeros((len(dirs), 4))
    pts = points.astype(np.float32)
    for start in range(0, len(dirs), 128):
        d = dirs[start : start + 128].astype(np.float32)
        h = pts @ d.T  # (M, c)
        lo, hi = np.percentile(h, 0.5, axis=0), np.percentile(h, 99.5, axis=0)
        nb = int(np.ceil(float((hi - lo).max()) / bin_width)) + 2
        idx = np.floor((h - lo) / bin_width).astype(np.int64)
        ok = (idx >= 0) & (idx < nb)
        flat = (idx + nb * np.arange(len(d)))[ok]
        counts = np.bincount(flat, minlength=nb * len(d)).reshape(len(d), nb).astype(np.float64)
        slab = counts.copy()
        slab[:, 1:] += counts[:, :-1]
        slab[:, :-1] += counts[:, 1:]
        centre = lo[:, None] + (np.arange(nb) + 0.5) * bin_width
        frac = (centre - lo[:, None]) / np.maximum(hi - lo, 1e-12)[:, None]
        low_ok, high_ok = (frac <= end) & (frac >= 0), (frac >= 1 - end) & (frac <= 1)
        if below is not None:
            low_ok &= centre < (below[start : start + 128][:, None] - bin_width)
        rows = np.arange(len(d))
        for col, mask in ((0, low_ok), (2, high_ok)):
            score = np.where(mask, slab, -1.0)
            k = np.argmax(score, axis=1)
            best = score[rows, k]
            out[start + rows, col] = np.where(best > 0, best / len(points), 0.0)
            out[start + rows, col + 1] = np.where(best > 0, centre[rows, k], np.nan)
    return out


REFINE_CONES = (math.radians(3.0), math.radians(0.75))  # the narrowing cones of a direction search, radians


def refine_direction(points: np.ndarray, start_dirs: np.ndarray, bin_width: float, score, cones=REFINE_CONES) -> tuple[np.ndarray, np.ndarray]:
    """The direction of start_dirs that maximises score(end_planes rows), searched again over 150 directions in each
    of ever narrower cones around the best so far; returns it and its end_planes row."""
    rows = end_planes(points, start_dirs, bin_width)
    k = int(np.argmax(score(rows, start_dirs)))
    best, best_row = start_dirs[k], rows[k]
    for cone in cones:
        dirs = np.vstack([best[None], fibonacci_cap(best, cone, 150)])
        rows = end_planes(points, dirs, bin_width)
        k = int(np.argmax(score(rows, dirs)))
        best, best_row = dirs[k], rows[k]
    return best / np.linalg.norm(best), best_row


def fit_plane(points: np.ndarray, normal: np.ndarray, height: float, half_width: float, iterations: int = 3) -> tuple[np.ndarray, float, float]:
    """Least-squares plane through the points within half_width of n.p = h, refitted `iterations` times: n the
    smallest-eigenvalue eigenvector of their covariance (signed like the given normal), h the median of n.p.
    Returns (n, h, the share of the points in the slab)."""
    n, h, share = np.asarray(normal, float), float(height), 0.0
    for _ in range(iterations):
        sel = np.abs(points @ n - h) <= half_width
        if sel.sum() < 10:
            break
        q = points[sel]
        _, vecs = np.linalg.eigh(np.cov((q - q.mean(axis=0)).T))
        m = vecs[:, 0] * (1.0 if vecs[:, 0] @ n >= 0 else -1.0)
        n, h, share = m / np.linalg.norm(m), float(np.median(q @ m)), float(sel.mean())
    return n, h, share


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two vectors, degrees."""
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def snap_to_axis(up: np.ndarray, tolerance_deg: float = 0.25) -> np.ndarray:
    """up, or the signed PLY axis within tolerance_deg of it (a generator's exact y-up stays exact)."""
    k = int(np.argmax(np.abs(up)))
    axis = np.zeros(3)
    axis[k] = math.copysign(1.0, up[k])
    return axis if angle_between(up, axis) <= tolerance_deg else up


def splats_in_view(poses: CapturePoses, points: np.ndarray, max_points: int = 2000) -> np.ndarray:
    """Per camera, the share of the points (up to max_points of them) in front of it within its horizontal field of
    view 2 atan(w / (2 fx)) (90 degrees where unknown), as a cone about its viewing direction: near 0 for every
    camera where the poses are in another frame than the splats."""
    pts = points[:: max(1, len(points) // max_points)]
    half = np.where(np.isfinite(poses.fx) & np.isfinite(poses.width), np.arctan(poses.width / (2 * poses.fx)), math.pi / 4)
    rel = pts[None, :, :] - poses.centres[:, None, :]  # (N, P, 3)
    along = np.einsum("npk,nk->np", rel, poses.forwards)
    cos = along / np.maximum(np.linalg.norm(rel, axis=2), 1e-12)
    return np.mean(cos >= np.cos(half)[:, None], axis=1)


def camera_up(poses: CapturePoses) -> tuple[np.ndarray, float]:
    """The cameras' mean up u_c = m / |m|, m = mean_i(-y_i), and |m| in [0, 1] (1: every camera level alike)."""
    m = poses.ups.mean(axis=0)
    norm = float(np.linalg.norm(m))
    if norm < 1e-9:
        raise CaptureError(f"{poses.source}: the cameras' up directions cancel out; pass --up")
    return m / norm, norm


@dataclass(frozen=True)
class Floor:
    """The floor found in the PLY frame: its unit normal (up), its height along it, and how it was found."""

    up: np.ndarray
    height: float
    how: str
    share: float = 0.0  # the opaque splats' share in the floor's slab
    plane: bool = True  # whether the floor is a plane (is_plane) rather than the splats' lowest percentile or a guess


def is_plane(slab: np.ndarray, points: np.ndarray, normal: np.ndarray, grid: int = 12) -> bool:
    """Whether a slab's points (S, 3) are a floor: at least 3 % of the points (M, 3), reaching along both in-plane
    axes at least half as far as all of them (5th..95th percentiles), and filling at least 40 % of the cells of a
    grid x grid raster over their own box (a table top, an object's feet or the rings of its vertical sides are not)."""
    if len(slab) < max(10, 0.03 * len(points)):
        return False
    axes = rotation_to_up(normal)[:2]
    own, every = slab @ axes.T, points @ axes.T
    lo, hi = np.percentile(own, 5, axis=0), np.percentile(own, 95, axis=0)
    reach = (hi - lo) / np.maximum(np.percentile(every, 95, axis=0) - np.percentile(every, 5, axis=0), 1e-12)
    if np.any(reach < 0.5):
        return False
    cells = np.floor((own - lo) / np.maximum(hi - lo, 1e-12) * grid).astype(np.int64)
    inside = np.all((cells >= 0) & (cells < grid), axis=1)
    filled = len(np.unique(cells[inside, 0] * grid + cells[inside, 1]))
    return filled >= 0.4 * grid * grid


def floor_near_prior(points: np.ndarray, sample: np.ndarray, prior: np.ndarray, how: str, cameras: np.ndarray | None = None) -> Floor:
    """The floor given a prior up (the cameras' mean up or --up): the densest slab at the low end of the heights
    along directions within 12 degrees of the prior, below every camera where there are cameras; a plane's
    normal replaces the prior, else the prior stays and the floor is the points' 1st percentile along it."""
    w = robust_extent(points) / 150.0
    dirs = np.vstack([prior[None], fibonacci_cap(prior, math.radians(12.0), 400)])

    def below(dirs_: np.ndarray) -> np.ndarray | None:
        return None if cameras is None else (cameras @ dirs_.T).min(axis=0)

    best = prior
    for cone in (None, *REFINE_CONES):
        if cone is not None:
            dirs = np.vstack([best[None], fibonacci_cap(best, cone, 150)])
        rows = end_planes(sample, dirs, w, below=below(dirs))
        k = int(np.argmax(rows[:, 0]))
        best, best_share, best_h = dirs[k], rows[k, 0], rows[k, 1]
    if best_share > 0:
        n, h, share = fit_plane(points, best, float(best_h), 1.5 * w)
        ok_below = cameras is None or h < float((cameras @ n).min())
        if ok_below and angle_between(n, prior) <= 12.0 and is_plane(points[np.abs(points @ n - h) <= 1.5 * w], points, n):
            n = snap_to_axis(n)
            h = float(np.median(points[np.abs(points @ n - h) <= 1.5 * w] @ n))
            return Floor(n, h, f"{how}, refined by the floor plane ({angle_between(n, prior):.1f} deg from it, {share:.0%} of the opaque splats)", share)
    h = float(np.percentile(points @ prior, 1.0))
    return Floor(prior, h, f"{how}; no floor plane{' below the cameras' if cameras is not None else ''}: the floor is the opaque splats' 1st percentile",
                 plane=False)


def floor_from_splats(points: np.ndarray, sample: np.ndarray) -> Floor:
    """The floor from the splats alone (the module's docstring, 3.): the densest end plane over the hemisphere,
    its side by the slabs' shares or the splats' lean, its normal refitted to the slab."""
    w = robust_extent(points) / 150.0
    start = np.vstack([np.eye(3), fibonacci_cap(np.array([0.0, 0.0, 1.0]), math.radians(90.0), 1500)])
    d, row = refine_direction(sample, start, w, lambda rows, dirs: np.maximum(rows[:, 0], rows[:, 2]))
    lo_share, lo_h, hi_share, hi_h = row
    if lo_share >= 1.5 * hi_share:
        up, h0, why = d, lo_h, "the denser end"
    elif hi_share >= 1.5 * lo_share:
        up, h0, why = -d, -hi_h, "the denser end"
    else:
        h = sample @ d
        inner = (h > lo_h + 2 * w) & (h < hi_h - 2 * w)
        lean = float(np.mean((h[inner] - lo_h) / (hi_h - lo_h))) if inner.any() else 0.5
        up, h0 = (d, lo_h) if lean <= 0.5 else (-d, -hi_h)
        why = f"both ends alike ({lo_share:.0%}, {hi_share:.0%}): the side the splats lean to ({lean:.2f} of the height)"
    n, h, share = fit_plane(points, up, float(h0), 1.5 * w)
    if angle_between(n, up) > 12.0 or share < 0.01:
        n, h = up, float(h0)
    n = snap_to_axis(n)
    slab = points[np.abs(points @ n - h) <= 1.5 * w]
    h = float(np.median(slab @ n)) if len(slab) else h
    return Floor(n, h, f"the splats' densest flat end ({share:.0%} of the opaque splats; floor side: {why})", share, is_plane(slab, points, n))


def rotation_to_up(up: np.ndarray) -> np.ndarray:
    """The rotation R (rows x, y, up) with R up = e_z: x is the PLY axis most orthogonal to up, made horizontal
    (x = normalise(a - (a.up) up)), y = up x x; so a y-up frame maps to (x, -z, y) and a y-down one to (x, z, -y)."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    a = np.eye(3)[int(np.argmin(np.abs(up)))]
    x = a - (a @ up) * up
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(up, x), up])


def yaw_rotation(theta: float) -> np.ndarray:
    """The rotation by theta (radians) about e_z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def histogram_sharpness(xy: np.ndarray, thetas: np.ndarray, bin_width: float) -> np.ndarray:
    """For each yaw theta (T,): sum over bins of n^2 for the histograms of x' and of y' of the points xy (M, 2)
    rotated by theta; largest where walls (lines in the top view) run along x' and y'."""
    c, s = np.cos(thetas), np.sin(thetas)
    out = np.zeros(len(thetas))
    for coords in (np.outer(xy[:, 0], c) - np.outer(xy[:, 1], s), np.outer(xy[:, 0], s) + np.outer(xy[:, 1], c)):
        idx = np.floor((coords - coords.min(axis=0)) / bin_width).astype(np.int64)
        nb = int(idx.max()) + 1
        counts = np.bincount((idx + nb * np.arange(len(thetas))).ravel(), minlength=nb * len(thetas)).reshape(len(thetas), nb)
        out += (counts.astype(np.float64) ** 2).sum(axis=1)
    return out


def wall_yaw(xy: np.ndarray, bin_width: float) -> float:
    """The yaw in [-45, 45) degrees that lines the walls up with x and y (argmax of histogram_sharpness, in 0.5 then
    0.05 degree steps); 0 (the PLY's own horizontal axes) unless that is at least 5 % sharper."""
    coarse = np.radians(np.arange(-45.0, 45.0, 0.5))
    sharp = histogram_sharpness(xy, coarse, bin_width)
    best = coarse[int(np.argmax(sharp))]
    fine = best + np.radians(np.arange(-0.5, 0.5001, 0.05))
    fine_sharp = histogram_sharpness(xy, fine, bin_width)
    best, best_sharp = fine[int(np.argmax(fine_sharp))], float(fine_sharp.max())
    zero = float(histogram_sharpness(xy, np.zeros(1), bin_width)[0])
    return float(best) if best_sharp >= 1.05 * zero else 0.0


def similarity(scale: float, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The 4x4 [s R | t; 0 0 0 1]."""
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = scale * rotation, translation
    return m


def apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """m (4, 4) applied to points (N, 3)."""
    return points @ m[:3, :3].T + m[:3, 3]


def median_height(centres: np.ndarray, floor: Floor) -> float:
    """The cameras' median height above the floor along up, PLY units: median_i(c_i.up - h_floor)."""
    return float(np.median(centres @ floor.up - floor.height))


def room_box(points_w: np.ndarray, cfg: ImportConfig, cameras_w: np.ndarray | None = None, floor_z: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The room: cfg.percentiles of the opaque splats per axis in the world frame (z from floor_z where the floor is
    known), grown to hold every camera with the robot's radius and 5 cm around it."""
    lo, hi = robust_box(points_w, cfg.percentiles)
    if floor_z is not None:
        lo[2] = floor_z
    if cameras_w is not None and len(cameras_w):
        pad = cfg.robot_radius + 0.05
        lo, hi = np.minimum(lo, cameras_w.min(axis=0) - pad), np.maximum(hi, cameras_w.max(axis=0) + pad)
        if floor_z is not None:
            lo[2] = min(floor_z, lo[2])
    return lo, hi


def search_box(room_lo: np.ndarray, room_hi: np.ndarray, cfg: ImportConfig, camera_z: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The search box: the room less the robot radius in x and y, at the cameras' heights +- cfg.camera_margin
    (cfg.search_band above the floor without cameras), inside the room less the radius. The room's top is raised
    where the band needs it. Returns (lo, hi, the room's top, notes)."""
    r, notes = cfg.robot_radius, []
    lo, hi = room_lo.copy(), room_hi.copy()
    top = float(room_hi[2])
    for k in (0, 1):
        width = room_hi[k] - room_lo[k]
        inset = r if width > 2 * r + 0.1 else 0.25 * width
        if inset < r:
            notes.append(f"the room is {width:.3g} m along {'xy'[k]}, narrower than the robot ({2 * r} m): is the scale right?")
        lo[k], hi[k] = room_lo[k] + inset, room_hi[k] - inset
    floor = float(room_lo[2])
    if camera_z is not None and len(camera_z):
        z0, z1 = float(camera_z.min()) - cfg.camera_margin, float(camera_z.max()) + cfg.camera_margin
        how = "the cameras' heights"
    else:
        z0, z1 = floor + cfg.search_band[0], floor + cfg.search_band[1]
        how = f"{cfg.search_band[0]:g}..{cfg.search_band[1]:g} m above the floor"
    z0 = max(z0, floor + r)
    if z1 - z0 < 0.2:
        z1 = z0 + 0.2
    if z1 + r > top:
        if camera_z is None and top - floor > 2 * r + 0.2:
            z1 = top - r  # a low room: the band below its ceiling
            z0 = min(z0, z1 - 0.2)
        else:
            top = z1 + r
    lo[2], hi[2] = z0, z1
    return lo, hi, np.float64(top), notes + [f"search heights: {how}"]


@dataclass(frozen=True)
class ManifestCamera:
    width: int
    height: int
    fov: float
    how: str


def capture_camera(poses: CapturePoses | None, view_width: int) -> ManifestCamera:
    """The manifest's camera: the capture's median image size and horizontal field of view 2 atan(w / (2 fx)),
    resized to view_width pixels wide; 320 x 240 at 90 degrees where the capture gives none."""
    if poses is None or not np.all(np.isfinite(poses.fx)) or not np.all(np.isfinite(poses.width)):
        return ManifestCamera(view_width, round(view_width * 3 / 4), 90.0, "the default camera (no intrinsics in the capture)")
    w, h, fx = float(np.median(poses.width)), float(np.median(poses.height)), float(np.median(poses.fx))
    fov = math.degrees(2.0 * math.atan(w / (2.0 * fx)))
    width = int(min(view_width, w))
    height = max(8, round(width * h / w))
    return ManifestCamera(width, height, round(fov, 3), f"the capture's camera: {w:.0f}x{h:.0f} px, {fov:.1f} deg horizontal")


# ------------------------------------------------------------------ the import
@dataclass(frozen=True, eq=False)
class CaptureImport:
    """What `import_capture` found and wrote."""

    manifest: Path
    picture: Path
    world_from_ply: np.ndarray
    floor: Floor
    scale: float
    scale_how: str
    room_min: tuple[float, float, float]
    room_max: tuple[float, float, float]
    search_min: tuple[float, float, float]
    search_max: tuple[float, float, float]
    camera: ManifestCamera
    cameras: int
    splats: int
    opaque: int
    warnings: tuple[str, ...] = ()
    max_sigma: float = OccupancyConfig.max_sigma  # the manifest's [occupancy] max_sigma (world units)
    max_sigma_how: str = ""  # how it was derived (`max_sigma_text`)
    oversized: int = 0  # opaque splats of sigma over it: no obstacles
    free_space: FreeSpace | None = None  # the manifest's [occupancy] sigmas and the free shares it was chosen by

    @property
    def sigmas(self) -> float:
        """The manifest's [occupancy] sigmas."""
        return OccupancyConfig.sigmas if self.free_space is None else self.free_space.sigmas

    def summary(self) -> list[str]:
        f = lambda v: "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
        size = np.array(self.room_max) - np.array(self.room_min)
        return [
            f"splats     {self.splats} ({self.opaque} opaque ones measured), {self.cameras} cameras",
            f"up         {f(self.floor.up)} in the PLY frame: {self.floor.how}",
            f"scale      {self.scale:.6g} m per PLY unit ({self.scale_how})",
            f"room       {size[0]:.2f} x {size[1]:.2f} x {size[2]:.2f} m: {f(self.room_min)}..{f(self.room_max)}",
            f"search     {f(self.search_min)}..{f(self.search_max)}",
            f"camera     {self.camera.width}x{self.camera.height}, {self.camera.fov:g} deg ({self.camera.how})",
            f"occupancy  max_sigma {self.max_sigma:g} m: {self.max_sigma_how}; the planner ignores the {self.oversized} opaque splats above it",
            *([f"free space {self.free_space.summary()}"] if self.free_space is not None else []),
            f"wrote      {self.manifest} and {self.picture}",
        ]


def _toml_string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)


def _vec(v) -> str:
    return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"


def manifest_text(
    name: str,
    ply_rel: str,
    ply_name: str,
    world_from_ply: np.ndarray,
    floor: Floor,
    scale: float,
    scale_how: str,
    room: tuple[np.ndarray, np.ndarray],
    search: tuple[np.ndarray, np.ndarray],
    search_how: str,
    camera: ManifestCamera,
    cfg: ImportConfig,
    task: tuple[np.ndarray, np.ndarray, str, str] | None,
    splats: int,
    sh_degree: int,
    cameras_rel: str | None = None,
    max_sigma: float | None = None,
    max_sigma_how: str = "",
    sigmas: float | None = None,
    sigmas_how: str = "",
) -> str:
    """The manifest, commented: what each value is and how the import found it; [occupancy] max_sigma is `max_sigma`
    (derived as `max_sigma_how` says) and sigmas `sigmas` (chosen as `sigmas_how` says) where given, else
    OccupancyConfig's defaults."""
    matrix = ",\n".join("  [" + ", ".join(f"{x:.10g}" for x in row) + "]" for row in world_from_ply)
    up = ", ".join(f"{x:.6f}" for x in floor.up)
    lines = [
        f"# Written by `beings scene import` from {ply_name}; every value is a guess from the capture: edit it.",
        "# `beings scene info <this file>` checks it; the picture beside it (same name, .png) shows the room from above.",
        f"name = {_toml_string(name)}",
        f"description = {_toml_string(f'imported capture {ply_name} ({splats} splats, SH degree {sh_degree})')}",
        "",
        "[ply]",
        f"path = {_toml_string(ply_rel)}  # relative to this file",
        *([f"cameras = {_toml_string(cameras_rel)}  # the capture's camera poses, in the PLY frame"] if cameras_rel else []),
        "# world = s R ply + t: metres, z up, the floor at z = 0, the room centred on x = y = 0.",
        f"# up in the PLY frame: [{up}], from {floor.how}",
        f"# s = {scale:.8g} m per PLY unit ({scale_how})",
        "world_from_ply = [",
        matrix,
        "]",
        "",
        "[room]",
        f"# percentiles {cfg.percentiles[0]:g}..{cfg.percentiles[1]:g} of the opaque splats (opacity >= {cfg.opaque:g}) per axis,",
        "# the floor at z = 0, grown to hold the cameras; the ground truth's walls, floor and ceiling (no furniture:",
        "# add [[boxes]] for it, see README \"Your own scene\")",
        f"min = {_vec(room[0])}",
        f"max = {_vec(room[1])}",
        "",
        "[search]",
        f"# where the goal photo may have been taken (the belief's box): the room less the robot radius, {search_how}",
        f"min = {_vec(search[0])}",
        f"max = {_vec(search[1])}",
        f"cell = {cfg.search_cell:g}",
        "",
        "[robot]",
        f"radius = {cfg.robot_radius:g}",
        "",
        "[camera]",
        f"# {camera.how}",
        f"width = {camera.width}",
        f"height = {camera.height}",
        f"fov = {camera.fov:g}  # horizontal, degrees",
        "# the clipping planes, metres in the world frame (metric after world_from_ply, whatever the PLY's units)",
        "near = 0.2",
        "far = 1000.0",
        "",
        "[occupancy]",
        "# which splats the planner treats as obstacles (each marks the voxels within the robot radius + sigmas x its",
        "# largest sigma); the defaults, for a capture: see docs/design.md, Occupancy",
        *([f"# max_sigma: {max_sigma_how} (the absolute default {OccupancyConfig.max_sigma:g}; inf keeps all)"] if max_sigma_how else []),
        *([f"# sigmas: {sigmas_how}"] if sigmas_how else []),
        *(f"{key} = {value}" for key, value in occupancy_defaults(max_sigma, sigmas).items()),
    ]
    if task is not None:
        start, goal, start_name, goal_name = task
        lines += [
            "",
            "# A task between two of the capture's cameras (uncomment to use; the ground truth knows only the room box,",
            "# so its shortest path ignores the furniture the splats show: add [[boxes]] or [[obstacles]] for that):",
            "# [tasks.capture]",
            f"# start = {_vec(start)}  # x y z yaw: {start_name}",
            f"# goal = {_vec(goal)}  # {goal_name}",
        ]
    return "\n".join(lines) + "\n"


def occupancy_defaults(max_sigma: float | None = None, sigmas: float | None = None) -> dict[str, str]:
    """The capture defaults of the manifest's [occupancy] keys (OccupancyConfig's, max_sigma `max_sigma` and sigmas
    `sigmas` where given), as TOML values."""
    given = {k: v for k, v in (("max_sigma", max_sigma), ("sigmas", sigmas)) if v is not None}
    c = OccupancyConfig(**given)
    return {"min_opacity": f"{c.min_opacity:g}", "sigmas": f"{c.sigmas:g}", "max_sigma": f"{c.max_sigma:g}",
            "min_neighbours": str(c.min_neighbours), "margin": f"{c.margin:g}", "bound": f'"{c.bound}"'}


def max_sigma_text(rule: RelativeSigma, statistic: float, opaque: int, value: float) -> str:
    """How `relative_max_sigma` found `value`: max(floor, factor x the statistic), the statistic named."""
    what = rule.statistic()
    if opaque == 0:
        return f"the floor {rule.floor:g} m (no splat of opacity >= {rule.min_opacity:g} to measure)"
    return (f"max({rule.floor:g} m, {rule.factor:g} x {statistic:.4g} m) = {value:g} m{'' if value > rule.floor else ' (the floor)'}, "
            f"{statistic:.4g} m the {what} sigma_max of the {opaque} splats of opacity >= {rule.min_opacity:g}")


def _percent(share: float) -> str:
    """A share as a percentage: "0 %" only where nothing is free, else 3 significant digits ("16.4 %", "0.05 %")."""
    return "0 %" if share <= 0 else f"{100 * share:.3g} %"


@dataclass(frozen=True)
class FreeSpace:
    """What `measure_free_space` found: the [occupancy] sigmas to write, the free share of the search box's voxels at
    height z at each value tried (in order), whether the rule's min_free was met."""

    sigmas: float
    tried: tuple[tuple[float, float], ...]  # (sigmas, free share)
    met: bool
    z: float
    z_how: str  # "the cameras' median height" or "the search box's middle"
    rule: FreeSpaceRule = field(default_factory=FreeSpaceRule)
    max_sigma: float = OccupancyConfig.max_sigma
    assumed_units: bool = False  # no --scale or --camera-height: the PLY's units taken for metres, sigmas not lowered

    @property
    def share(self) -> float:
        """The free share at the chosen sigmas."""
        return dict(self.tried)[self.sigmas]

    def _where(self) -> str:
        return f"the search box's voxels ({self.rule.voxel:g} m) at z = {self.z:.2f} m ({self.z_how})"

    def _shares(self) -> str:
        return ", ".join(f"{k:g}: {_percent(v)}" for k, v in self.tried)

    def _wanted(self) -> str:
        unscaled = "; not lowered: the PLY's units are taken for metres (pass --scale or --camera-height)" if self.assumed_units and not self.met else ""
        return f"wanted >= {_percent(self.rule.min_free)}{'' if self.met else ', not met'}{unscaled}"

    def text(self) -> str:
        """Why the manifest's [occupancy] sigmas is what it is, for its comment."""
        first = self.tried[0][0]
        if self.met and self.sigmas == first:
            return f"{self.sigmas:g} leaves {_percent(self.share)} of {self._where()} free ({self._wanted()})"
        if self.share <= 0:
            return f"kept at {first:g}: no value tried frees any of {self._where()} (sigmas {self._shares()}; {self._wanted()})"
        if self.sigmas == first:
            return f"kept at {first:g}, the most free of the values tried: the free share of {self._where()} at sigmas {self._shares()} ({self._wanted()})"
        return (f"lowered from {first:g} to {self.sigmas:g} (large splats fill the room within {first:g} sigma_max): the free share of "
                f"{self._where()} at sigmas {self._shares()} ({self._wanted()})")

    def summary(self) -> str:
        """The import summary's line."""
        first = self.tried[0][0]
        head = f"{_percent(self.share)} of {self._where()} free at [occupancy] sigmas {self.sigmas:g}"
        if self.met and self.sigmas == first:
            return head
        if self.share <= 0:
            return f"{head}: kept, no value tried frees any (sigmas {self._shares()}; {self._wanted()})"
        return f"{head}: {'kept' if self.sigmas == first else f'lowered from {first:g}'} (sigmas {self._shares()}; {self._wanted()})"

    def warning(self) -> str | None:
        """None where min_free was met (or missed in assumed units with some voxel free); else one sentence naming the
        values."""
        if self.met or (self.assumed_units and self.share > 0):
            return None
        values = f"[occupancy] sigmas {self._shares()}; max_sigma {self.max_sigma:g} m; wanted >= {_percent(self.rule.min_free)}"
        if self.share <= 0:
            return (f"the planner's map has no free voxel among {self._where()} at any [occupancy] sigmas tried ({values}): `beings run` on "
                    "this manifest is likely to stop at once with BlockedError; check the scale and the search box in the picture, or lower "
                    "[occupancy] max_sigma so the largest splats are no obstacles")
        return (f"the planner's map leaves only {_percent(self.share)} of {self._where()} free at [occupancy] sigmas {self.sigmas:g}, the "
                f"most free of the values tried ({values}): the robot may find little room; check the search box in the picture")


def occupancy_splats(scene: GaussianScene, world_from_ply: np.ndarray) -> GaussianScene:
    """The splats the planner's occupancy reads, means and scales, in the world frame x' = s R x + t as
    `GaussianScene.transformed` (so `from_ply(path, world_from_ply)`) moves them: means s R mu + t, log-scales + log s;
    the rotations and SH bands, which the occupancy does not read, left as they are (DC only)."""
    s, r, t = split_similarity(np.asarray(world_from_ply, dtype=np.float64), f"{scene.source}: world_from_ply")
    means = scene.means.astype(np.float64) @ (s * r).T + t
    return GaussianScene.from_raw(means, scene.log_scales + np.float32(np.log(s)), scene.quats, scene.opacity_logits, scene.sh[:, :1], scene.source)


def measure_free_space(scene: GaussianScene, manifest, rule: FreeSpaceRule | None = None, device: str = "cpu") -> FreeSpace:
    """The free share of the planner's map of a [ply] manifest (`FieldScene.occupancy`'s grid: its [occupancy] table,
    bound by its room box, grown for its [ply] cameras) in the search box's layer of voxels at camera height z (the
    cameras' median height, clipped into the search box; its middle without cameras), for the sigmas of
    `rule.steps` (default `FreeSpaceRule()`) until one leaves rule.min_free free (`lower_sigmas`). `scene` is the
    manifest's PLY, in the PLY frame."""
    m, rule = manifest, rule or FreeSpaceRule()
    world = occupancy_splats(scene, np.eye(4) if m.world_from_ply is None else m.world_from_ply)
    cameras = world_cameras(m)
    lo, hi = np.asarray(m.search_min, dtype=np.float64), np.asarray(m.search_max, dtype=np.float64)
    if cameras is not None and len(cameras):
        z, z_how = float(np.clip(np.median(cameras[:, 2, 3]), lo[2], hi[2])), "the cameras' median height"
    else:
        z, z_how = float((lo[2] + hi[2]) / 2), "the search box's middle"
    use_room = m.occupancy.bound in ("room", "auto")  # FieldScene.occupancy's rule for a PLY with a room box
    config = replace(m.occupancy, bound="room" if use_room else "splats")
    layer = OccupancyLayer.from_splats(world, m.robot_radius, lo, hi, z, rule.voxel, device, config,
                                       (m.room_min, m.room_max) if use_room else None, cameras, max(rule.steps))  # fmt: skip
    sigmas, tried, met = lower_sigmas(layer.free_share, rule)
    return FreeSpace(sigmas, tried, met, z, z_how, rule, m.occupancy.max_sigma)


def draw_top_down(
    path: Path,
    points_w: np.ndarray,
    room: tuple[np.ndarray, np.ndarray],
    search: tuple[np.ndarray, np.ndarray],
    cameras_w: np.ndarray | None,
    forwards_w: np.ndarray | None,
    title: str,
    robot_radius: float = 0.25,
    floor_band: float = 0.1,
) -> Path:
    """A top-down picture (PNG) of the world frame in cells of 1/150 of the view, each layer dilated by the splats'
    spacing: the opaque splats above the robot's heights (light grey), the floor (within floor_band of z = 0, tan),
    the splats between the floor and the robot's heights (grey), those at its heights (the search box's z range
    grown by the robot radius: dark, darker where more), each over the last; the room box (black), the search box
    (blue), the cameras (red, with their headings), a scale bar and the axes."""
    import cv2

    lo, hi = room
    view_lo, view_hi = lo[:2].copy(), hi[:2].copy()
    if cameras_w is not None and len(cameras_w):
        view_lo, view_hi = np.minimum(view_lo, cameras_w[:, :2].min(axis=0)), np.maximum(view_hi, cameras_w[:, :2].max(axis=0))
    span = np.maximum(view_hi - view_lo, 1e-6)
    view_lo, view_hi = view_lo - 0.06 * span, view_hi + 0.06 * span
    span = view_hi - view_lo
    ppm = min(760.0 / span[0], 560.0 / span[1])  # pixels per world unit
    margin, legend = 20, 60
    vw, vh = math.ceil(span[0] * ppm), math.ceil(span[1] * ppm)
    width, height = vw + 2 * margin, vh + 2 * margin + legend
    img = np.full((height, width, 3), 255, np.uint8)

    cell = float(span.max()) / 150.0
    nx, ny = math.ceil(span[0] / cell), math.ceil(span[1] / cell)
    ij = np.floor((points_w[:, :2] - view_lo) / cell).astype(np.int64)
    inside = np.all((ij >= 0) & (ij < [nx, ny]), axis=1)
    ij, z = ij[inside], points_w[inside, 2]
    band_lo, band_hi = float(search[0][2]) - robot_radius, float(search[1][2]) + robot_radius
    layers = {}
    for name, sel in (("floor", np.abs(z) <= floor_band), ("band", (z >= band_lo) & (z <= band_hi)),
                      ("lower", (z > floor_band) & (z < band_lo)), ("higher", (z > band_hi) | (z < -floor_band))):
        grid = np.zeros((ny, nx))
        np.add.at(grid, (ny - 1 - ij[sel, 1], ij[sel, 0]), 1.0)  # row 0 at the top: y up
        layers[name] = grid
    size = splat_spacing_cells(points_w[inside], cell)
    kernel = np.ones((size, size), np.uint8)
    layers = {k: cv2.dilate(v.astype(np.float32), kernel) for k, v in layers.items()}  # surfaces, not dots
    cells = np.full((ny, nx, 3), 255, np.uint8)
    cells[layers["higher"] > 0] = (225, 225, 225)  # a ceiling hides no floor: drawn first
    cells[layers["floor"] > 0] = (170, 205, 225)  # BGR tan
    cells[layers["lower"] > 0] = (175, 175, 175)
    band = layers["band"]
    if band.max() > 0:
        shade = np.log1p(band) / np.log1p(band.max())
        dark = band > 0
        cells[dark] = (200 - 170 * shade[dark, None]).astype(np.uint8)
    region = cv2.resize(cells, (vw, vh), interpolation=cv2.INTER_NEAREST)
    img[margin : margin + vh, margin : margin + vw] = region

    def pix(xy: np.ndarray) -> tuple[int, int]:
        """World (x, y) -> pixel (u, v): x to the right, y up."""
        return round(margin + (xy[0] - view_lo[0]) * ppm), round(margin + (view_hi[1] - xy[1]) * ppm)

    def rect(box: tuple[np.ndarray, np.ndarray], colour: tuple[int, int, int], thickness: int) -> None:
        (u0, v1), (u1, v0) = pix(box[0][:2]), pix(box[1][:2])
        cv2.rectangle(img, (u0, v0), (u1, v1), colour, thickness, cv2.LINE_AA)

    rect(room, (0, 0, 0), 2)
    rect(search, (200, 90, 0), 1)
    if cameras_w is not None:
        for c, f in zip(cameras_w, forwards_w):
            u, v = pix(c[:2])
            heading = f[:2] / max(float(np.linalg.norm(f[:2])), 1e-9)
            cv2.line(img, (u, v), (round(u + 12 * heading[0]), round(v - 12 * heading[1])), (0, 0, 200), 1, cv2.LINE_AA)
            cv2.circle(img, (u, v), 3, (0, 0, 220), -1, cv2.LINE_AA)
    font, y0 = cv2.FONT_HERSHEY_SIMPLEX, height - legend + 16

    def text(s: str, x: int, y: int, colour=(30, 30, 30)) -> None:
        cv2.putText(img, s.encode("ascii", "replace").decode(), (x, y), font, 0.42, colour, 1, cv2.LINE_AA)

    text(title[: int(width / 7.5)], 8, y0)
    x = 8
    for label, colour in (("floor", (170, 205, 225)), (f"splats at {band_lo:.2g}..{band_hi:.2g} m", (60, 60, 60)), ("lower", (175, 175, 175)), ("higher", (225, 225, 225)),
                          ("room", (0, 0, 0)), ("search box", (200, 90, 0)), ("cameras", (0, 0, 220))):
        cv2.rectangle(img, (x, y0 + 10), (x + 12, y0 + 22), colour, -1)
        text(label, x + 16, y0 + 21)
        x += 26 + int(7.3 * len(label))
    bar, unit = ppm, 1.0  # a 1, 10, 0.1 ... unit bar between 30 px and 40 % of the width
    while bar > 0.4 * width:
        bar, unit = bar / 10.0, unit / 10.0
    while bar < 30:
        bar, unit = bar * 10.0, unit * 10.0
    bx, by = width - margin - int(bar), margin + 14  # the top right corner
    cv2.line(img, (bx, by), (bx + int(bar), by), (0, 0, 0), 2)
    text(f"{unit:g} m", bx, by - 5)
    ox, oy = margin + 6, margin + 36
    cv2.arrowedLine(img, (ox, oy), (ox + 28, oy), (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.25)
    cv2.arrowedLine(img, (ox, oy), (ox, oy - 28), (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.25)
    text("x", ox + 31, oy + 4)
    text("y", ox - 3, oy - 32)
    ok, data = cv2.imencode(".png", img)
    if not ok:
        raise CaptureError(f"{path}: OpenCV could not encode the picture")
    tmp = private_sibling(path, ".part.png")
    tmp.write_bytes(data.tobytes())
    return replace_from(tmp, path)


def splat_spacing_cells(points: np.ndarray, cell: float, max_points: int = 4000) -> int:
    """The splats' typical spacing on their surfaces in cells (1..7): the median distance from a point (M, 3) to its
    nearest neighbour among up to max_points of them, times sqrt(their share) (surfaces are 2-D), over the cell."""
    from scipy.spatial import cKDTree

    xy = points
    pts = xy[:: max(1, len(xy) // max_points)]
    if len(pts) < 2:
        return 1
    d, _ = cKDTree(pts).query(pts, k=2)
    return int(np.clip(math.ceil(float(np.median(d[:, 1])) / math.sqrt(max(len(xy) / len(pts), 1.0)) / cell), 1, 7))  # a subset of 1/f the density is sqrt(f) sparser


def relative_path(target: Path, folder: Path) -> str:
    """target relative to folder, with forward slashes (absolute where no relative path exists: another drive)."""
    try:
        return Path(os.path.relpath(target.resolve(), folder.resolve())).as_posix()
    except ValueError:
        return target.resolve().as_posix()


def camera_pose(world_from_camera_w: np.ndarray) -> np.ndarray:
    """A camera's (x, y, z, yaw) in the world frame: its centre and the heading of its view direction, atan2(f_y, f_x)."""
    f = world_from_camera_w[:3, 2]
    return np.array([*world_from_camera_w[:3, 3], math.atan2(f[1], f[0])])


def example_task(poses_w: np.ndarray, names: tuple[str, ...], room: tuple[np.ndarray, np.ndarray], search: tuple[np.ndarray, np.ndarray], radius: float):
    """Start and goal for a commented example task: the first camera, and the camera at the median distance from it,
    their heights clipped into the search box and positions into the room less the radius."""
    centres = poses_w[:, :3, 3]
    d = np.linalg.norm(centres - centres[0], axis=1)
    j = int(np.argsort(d)[len(d) // 2]) if len(d) > 1 else 0
    out = []
    for k in (0, j):
        p = camera_pose(poses_w[k])
        p[:2] = np.clip(p[:2], room[0][:2] + radius, room[1][:2] - radius)
        p[2] = np.clip(p[2], search[0][2], search[1][2])
        out.append(p)
    return out[0], out[1], f"camera {names[0]}", f"camera {names[j]}"


def import_capture(ply: str | os.PathLike, out: str | os.PathLike, cameras: str | os.PathLike | None = None, config: ImportConfig = ImportConfig()) -> CaptureImport:
    """Read a capture's PLY (and its camera poses), find its up axis, floor, scale, room and search boxes, and write
    the manifest `out` (a commented TOML file that load_manifest reads) and the top-down picture beside it
    (out with .png). The manifest is loaded back before this returns."""
    from beings_warp.scene.manifest import load_manifest

    cfg = config
    ply, out = Path(ply), Path(out)
    scene = GaussianScene.from_ply(ply)
    poses = read_cameras(cameras) if cameras is not None else None
    warnings: list[str] = list(poses.notes) if poses is not None else []
    points, _ = opaque_points(scene, cfg)
    if len(points) < 10:
        raise CaptureError(f"{ply}: only {len(points)} opaque splats (opacity >= {cfg.opaque}); too few to measure")
    rng = np.random.default_rng(cfg.seed)
    sample = points if len(points) <= cfg.search_points else points[rng.choice(len(points), cfg.search_points, replace=False)]

    # the up axis and the floor (PLY frame)
    if poses is not None:
        prior, agreement = (axis_vector(cfg.up), 1.0) if cfg.up else camera_up(poses)
        how = f"--up {cfg.up}" if cfg.up else f"the {len(poses)} cameras' mean up (agreement {agreement:.2f})"
        if agreement < 0.5:
            warnings.append(f"the cameras' up directions disagree (mean length {agreement:.2f} of 1): the up axis may be off; check the picture or pass --up")
        floor = floor_near_prior(points, sample, prior, how, poses.centres)
    elif cfg.up:
        floor = floor_near_prior(points, sample, axis_vector(cfg.up), f"--up {cfg.up}")
    else:
        floor = floor_from_splats(points, sample)
        if not floor.plane:
            warnings.append("no floor plane found in the splats (an object with no ground?): the up axis is a guess; pass --cameras or --up")

    # the scale
    if cfg.scale is not None:
        scale, scale_how = cfg.scale, "--scale"
    elif cfg.camera_height is not None:
        if poses is None:
            raise CaptureError("--camera-height needs --cameras (the cameras' heights above the floor set the scale)")
        med = median_height(poses.centres, floor)
        if not med > 0:
            raise CaptureError(f"{poses.source}: the cameras' median height above the floor is {med:.4g} PLY units; --camera-height cannot scale it (is the floor right? pass --scale)")
        scale, scale_how = cfg.camera_height / med, f"--camera-height {cfg.camera_height:g}: the cameras' median height, {med:.4g} PLY units, is {cfg.camera_height:g} m"
    else:
        scale, scale_how = 1.0, "assumed: the PLY in metres"
    rot = rotation_to_up(floor.up)
    heights = points @ floor.up - floor.height
    z_lo, z_hi = np.percentile(heights, [1.0, 99.0])
    band = (heights > z_lo + 0.05 * (z_hi - z_lo)) & (heights < z_lo + 0.95 * (z_hi - z_lo))
    if band.sum() >= 100:
        xy = (points[band] @ rot.T)[:, :2]
        if len(xy) > cfg.search_points:
            xy = xy[rng.choice(len(xy), cfg.search_points, replace=False)]
        rot = yaw_rotation(wall_yaw(xy, robust_extent(points) / 200.0)) @ rot
    m = similarity(scale, rot, np.array([0.0, 0.0, -scale * floor.height]))
    lo, hi = robust_box(apply(m, points), cfg.percentiles)
    m[:2, 3] -= (lo[:2] + hi[:2]) / 2  # the room centred on x = y = 0
    points_w = apply(m, points)
    cams_w = poses_w = None
    if poses is not None:
        poses_w = np.einsum("ij,njk->nik", np.vstack([np.hstack([rot, np.zeros((3, 1))]), [0, 0, 0, 1]]), poses.ply_from_camera)
        cams_w = apply(m, poses.centres)
        poses_w[:, :3, 3] = cams_w
    room_lo, room_hi = room_box(points_w, cfg, cams_w, floor_z=0.0)
    s_lo, s_hi, top, search_notes = search_box(room_lo, room_hi, cfg, None if cams_w is None else cams_w[:, 2])
    room_hi[2] = top
    warnings += search_notes[:-1]
    search_how = search_notes[-1].removeprefix("search heights: ")

    if cfg.scale is None and cfg.camera_height is None:
        size = room_hi - room_lo
        warnings.insert(0, f"no --scale or --camera-height: assuming the PLY is in metres (scale 1); the room comes out "
                           f"{size[0]:.3g} x {size[1]:.3g} x {size[2]:.3g} m")
    sigma_w = scene.scales.max(axis=1).astype(np.float64) * scale
    max_sigma = float(f"{relative_max_sigma(sigma_w, scene.opacities, cfg.max_sigma_rule):.4g}")  # as the manifest writes it
    statistic, measured = opaque_sigma_percentile(sigma_w, scene.opacities, cfg.max_sigma_rule)
    max_sigma_how = max_sigma_text(cfg.max_sigma_rule, statistic, measured, max_sigma)
    ignored = int(np.sum((sigma_w > max_sigma) & (scene.opacities >= OccupancyConfig.min_opacity)))
    metric = cfg.scale is not None or cfg.camera_height is not None
    limit = 1.0 if metric else 0.1 * float(np.linalg.norm(room_hi - room_lo))
    big = int(np.sum((sigma_w > limit) & (scene.opacities >= cfg.opaque)))
    if big:
        warnings.append(f"{big} opaque splats have a sigma over {limit:.3g} {'m' if metric else 'units (a tenth of the room)'}; the planner "
                        f"ignores the {ignored} opaque splats of sigma over [occupancy] max_sigma = {max_sigma:g} m ({cfg.max_sigma_rule.text()}; "
                        "lower it or [occupancy] sigmas where large splats fill the free space, raise it where surfaces are made of larger splats; "
                        "check the picture)")
    if poses is not None:
        seen = splats_in_view(poses, sample)
        if np.median(seen) < 0.02:
            warnings.append(f"the cameras see few of the splats (a median camera {np.median(seen):.1%}): are they in the PLY's frame? "
                            "(a splatfacto PLY is in nerfstudio's dataparser frame, a gsplat one in its normalised frame)")

    camera = capture_camera(poses, cfg.view_width)
    task = example_task(poses_w, poses.names, (room_lo, room_hi), (s_lo, s_hi), cfg.robot_radius) if poses is not None else None
    out.parent.mkdir(parents=True, exist_ok=True)
    name = cfg.name or out.stem

    def text(sigmas: float | None = None, sigmas_how: str = "") -> str:
        return manifest_text(name, relative_path(ply, out.parent), ply.name, m, floor, scale, scale_how, (room_lo, room_hi), (s_lo, s_hi),
                             search_how, camera, cfg, task, scene.num_gaussians, scene.sh_degree,
                             None if cameras is None else relative_path(Path(cameras), out.parent), max_sigma, max_sigma_how, sigmas, sigmas_how)

    # the manifest checked as it will load (its paths relative to out's folder) before it replaces anything at out,
    # its occupancy's free space measured (and [occupancy] sigmas lowered where it has too little), the picture
    # drawn, then the manifest moved into place: a failed or interrupted import leaves no manifest
    draft = private_sibling(out, ".toml")
    try:
        draft.write_text(text())
        loaded = load_manifest(draft)
        split_similarity(np.asarray(loaded.world_from_ply), f"{out}: world_from_ply")
        rule = cfg.free_space if metric else replace(cfg.free_space, steps=cfg.free_space.steps[:1])  # metres assumed: no lowering
        free = replace(measure_free_space(scene, loaded, rule, cfg.device), assumed_units=not metric)
        draft.write_text(text(free.sigmas, free.text()))
        loaded = load_manifest(draft)
        if free.warning():
            warnings.append(free.warning())
        title = f"{ply.name}: {scene.num_gaussians} splats, {0 if poses is None else len(poses)} cameras; scale {scale:.4g} m/unit ({scale_how.split(':')[0]})"
        picture = draw_top_down(out.with_suffix(".png"), points_w, (room_lo, room_hi), (s_lo, s_hi), cams_w,
                                None if poses_w is None else poses_w[:, :3, 2], title, cfg.robot_radius)
        replace_from(draft, out)
    finally:
        draft.unlink(missing_ok=True)
    return CaptureImport(out, picture, m, floor, scale, scale_how, tuple(room_lo), tuple(room_hi), tuple(s_lo), tuple(s_hi), camera,
                         0 if poses is None else len(poses), scene.num_gaussians, len(points), tuple(warnings), max_sigma, max_sigma_how, ignored, free)


def default_boxes(scene: GaussianScene, world_from_ply: np.ndarray, robot_radius: float, room: tuple | None = None, search: tuple | None = None):
    """The room and search boxes a [ply] manifest leaves out, by the import's rules in its world frame: the room the
    opaque splats' 1st..99th percentiles (grown to hold a given search box), the search box the room less the robot
    radius at 0.8..1.6 m above the room's floor (below its ceiling less the radius). `scene` is in the PLY frame
    (only its opaque means are moved, by world_from_ply). Returns (room_min, room_max, search_min, search_max)."""
    cfg = ImportConfig(robot_radius=robot_radius)
    split_similarity(world_from_ply, f"{scene.source}: world_from_ply")
    if room is None:
        points, _ = opaque_points(scene, cfg)
        lo, hi = room_box(apply(np.asarray(world_from_ply, float), points), cfg)
        if search is not None:
            lo, hi = np.minimum(lo, search[0]), np.maximum(hi, search[1])
    else:
        lo, hi = np.array(room[0], float), np.array(room[1], float)
    if search is None:
        s_lo, s_hi, top, _ = search_box(lo, hi, cfg)
        if room is None:
            hi[2] = max(hi[2], top)
        s_hi[2] = min(s_hi[2], hi[2] - min(robot_radius, 0.25 * (hi[2] - lo[2])))
        s_lo[2] = min(s_lo[2], s_hi[2] - 1e-3)
    else:
        s_lo, s_hi = np.array(search[0], float), np.array(search[1], float)
    as_tuple = lambda v: tuple(float(x) for x in v)
    return as_tuple(lo), as_tuple(hi), as_tuple(s_lo), as_tuple(s_hi)


def world_cameras(manifest) -> np.ndarray | None:
    """The capture's cameras of a manifest's `[ply] cameras` as world-from-camera (N, 4, 4), OpenCV axes, metres:
    [R_w R_c | s R_w c + t] for world_from_ply = [s R_w | t]; None where the manifest names no camera file."""
    if manifest.ply_cameras is None:
        return None
    poses = read_cameras(manifest.ply_cameras)
    m = np.eye(4) if manifest.world_from_ply is None else np.asarray(manifest.world_from_ply, dtype=np.float64)
    s, r, t = split_similarity(m, f"{manifest.path}: world_from_ply")
    out = np.einsum("ij,njk->nik", rigid(r, np.zeros(3)), poses.ply_from_camera)
    out[:, :3, 3] = poses.centres @ (s * r).T + t
    return out
