"""Image files in and out (OpenCV), written so an interrupted write leaves no half file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from beings_warp.atomic import private_sibling, replace_from

DEPTH_SUFFIXES = (".png", ".tif", ".tiff")  # formats that keep 16-bit depth (JPEG and most others cut it to 8 bits)


def check_image_path(path: str | os.PathLike, depth: bool = False) -> Path:
    """Refuse, before any work, an image path OpenCV has no writer for (by its suffix); with depth, one whose
    format would not keep 16 bits. One ValueError naming the path."""
    import cv2

    path = Path(path)
    if not path.suffix:
        raise ValueError(f"{path}: give the image file a suffix such as .png or .jpg")
    if depth and path.suffix.lower() not in DEPTH_SUFFIXES:
        raise ValueError(f"{path}: a 16-bit depth image needs one of {', '.join(DEPTH_SUFFIXES)}, not {path.suffix}")
    if not cv2.haveImageWriter(str(path)):
        raise ValueError(f"{path}: OpenCV has no writer for {path.suffix} files (use .png or .jpg)")
    return path


def truncated_image(data: bytes) -> str | None:
    """Why an encoded PNG or JPEG is cut short, None where it is whole or of another format (OpenCV decodes a
    truncated JPEG's first rows without an error): a JPEG needs its end-of-image marker (FF D9) after its last
    start-of-scan (FF DA), a PNG its IEND chunk."""
    if data[:2] == b"\xff\xd8" and data.rfind(b"\xff\xd9") < max(data.rfind(b"\xff\xda"), 2):
        return "truncated JPEG (no end-of-image marker after its last scan)"
    if data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-64:]:
        return "truncated PNG (no IEND chunk)"
    return None


def _write_atomic(path: Path, img: np.ndarray) -> Path:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = private_sibling(path, f".part{path.suffix}")  # OpenCV picks the format by the suffix
    try:
        ok = cv2.imwrite(str(tmp), np.ascontiguousarray(img))
    except cv2.error as exc:
        raise ValueError(f"{path}: OpenCV cannot write this format ({exc.msg.strip()})") from None
    if not ok:
        raise ValueError(f"{path}: OpenCV could not write the image")
    return replace_from(tmp, path)


def save_image(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) float RGB image in [0, 1] (or uint8) to PNG/JPEG/..., by the suffix."""
    path = check_image_path(path)
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{path}: expected an (H, W, 3) RGB image, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return _write_atomic(path, img[..., ::-1])


def save_depth_mm(path: str | os.PathLike, depth: np.ndarray) -> Path:
    """Write an (H, W) depth in metres as a 16-bit image of millimetres (PNG or TIFF), clipped to [0, 65.535] m."""
    path = check_image_path(path, depth=True)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"{path}: expected an (H, W) depth image, got shape {d.shape}")
    return _write_atomic(path, np.clip(np.nan_to_num(d) * 1000.0 + 0.5, 0, 65535).astype(np.uint16))
