"""Image files in and out (OpenCV), written so an interrupted write leaves no half file."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .atomic import private_sibling, replace_from


def save_image(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) float RGB image in [0, 1] (or uint8) to PNG/JPEG/..., by the suffix."""
    import cv2

    path = Path(path)
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{path}: expected an (H, W, 3) RGB image, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if not path.suffix:
        raise ValueError(f"{path}: give the image file a suffix such as .png or .jpg")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = private_sibling(path, f".part{path.suffix}")  # OpenCV picks the format by the suffix
    try:
        ok = cv2.imwrite(str(tmp), np.ascontiguousarray(img[..., ::-1]))
    except cv2.error as exc:
        raise ValueError(f"{path}: OpenCV cannot write this format ({exc.msg.strip()})") from None
    if not ok:
        raise ValueError(f"{path}: OpenCV could not write the image")
    return replace_from(tmp, path)
