"""Image files in and out (OpenCV), written so an interrupted write leaves no half file."""

from __future__ import annotations

import os
import tempfile
import threading
import zlib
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


JPEG_SOI = b"\xff\xd8"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# libjpeg's warnings (printed, not raised: OpenCV then returns the rows it made up): a decode that failed partway
LIBJPEG_WARNINGS = ("Corrupt JPEG data", "Premature end of JPEG file", "Invalid SOS parameters", "Inconsistent progression", "Bogus ")
# One thread at a time points file descriptor 2 at a capture file (`_decode_with_messages`).
_STDERR_LOCK = threading.Lock()


def _jpeg_structure(data: bytes) -> str | None:
    """Why a JPEG's marker structure is broken, None where it holds: after SOI, each marker segment FF xx with its
    2-byte length lies inside the file, a frame header (SOF) comes before the first scan (SOS), each scan's
    entropy-coded data runs to a marker (FF 00 is a stuffed byte, FF D0-D7 a restart), and EOI (FF D9) ends it."""
    i, n, frame = 2, len(data), False
    while i < n:
        if data[i] != 0xFF:
            return f"damaged JPEG (byte {i} is 0x{data[i]:02x}, not a marker)"
        while i + 1 < n and data[i + 1] == 0xFF:  # fill bytes
            i += 1
        if i + 1 >= n:
            break
        marker = data[i + 1]
        if marker == 0xD9:
            return None
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            i += 2
            continue
        if i + 4 > n:
            break
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if length < 2:
            return f"damaged JPEG (segment FF {marker:02X} at byte {i} has length {length})"
        if i + 2 + length > n:
            return f"truncated JPEG (segment FF {marker:02X} at byte {i} runs past the end of the file)"
        frame = frame or (0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC))
        i += 2 + length
        if marker == 0xDA:
            if not frame:
                return f"damaged JPEG (a scan at byte {i} before any frame header)"
            while True:  # entropy-coded data up to the next marker
                i = data.find(b"\xff", i)
                if i < 0 or i + 1 >= n:
                    return "truncated JPEG (its last scan runs to the end of the file)"
                nxt = data[i + 1]
                if nxt == 0x00 or 0xD0 <= nxt <= 0xD7:
                    i += 2
                elif nxt == 0xFF:
                    i += 1
                else:
                    break
    return "truncated JPEG (no end-of-image marker)"


def _png_structure(data: bytes) -> str | None:
    """Why a PNG's chunks are broken, None where they hold: after the signature, chunks of (4-byte length, type,
    data, CRC-32 of type and data) lie inside the file with their CRCs right, IHDR first, an IDAT, IEND last."""
    i, n, types = 8, len(data), []
    while i < n:
        if i + 12 > n:
            return f"truncated PNG (a chunk header at byte {i} runs past the end of the file)"
        length = int.from_bytes(data[i : i + 4], "big")
        kind = data[i + 4 : i + 8]
        if i + 12 + length > n:
            return f"truncated PNG (chunk {kind.decode('latin-1')!r} at byte {i} runs past the end of the file)"
        if zlib.crc32(data[i + 4 : i + 8 + length]) != int.from_bytes(data[i + 8 + length : i + 12 + length], "big"):
            return f"damaged PNG (chunk {kind.decode('latin-1')!r} at byte {i} fails its CRC)"
        types.append(kind)
        i += 12 + length
        if kind == b"IEND":
            break
    if not types or types[0] != b"IHDR" or b"IDAT" not in types:
        return "damaged PNG (no IHDR chunk first, or no IDAT chunk)"
    if types[-1] != b"IEND":
        return "truncated PNG (no IEND chunk)"
    return None


def _decode_with_messages(data: bytes, flags: int) -> tuple[np.ndarray | None, str]:
    """cv2.imdecode(data, flags) and what its decoder printed to file descriptor 2 meanwhile (libjpeg warns there
    of data it could not decode, and OpenCV returns the rows it filled in); lines that are not decoder warnings
    are passed on to stderr."""
    import cv2

    buf = np.frombuffer(data, np.uint8)
    with _STDERR_LOCK, tempfile.TemporaryFile() as capture:
        try:
            saved = os.dup(2)
        except OSError:
            return cv2.imdecode(buf, flags), ""
        try:
            os.dup2(capture.fileno(), 2)
            img = cv2.imdecode(buf, flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        capture.seek(0)
        lines = capture.read().decode("utf-8", "replace").splitlines()
    warnings = [ln for ln in lines if ln.startswith(LIBJPEG_WARNINGS)]
    other = [ln for ln in lines if ln not in warnings]
    if other:
        os.write(2, ("\n".join(other) + "\n").encode())
    return img, "; ".join(warnings)


def truncated_image(data: bytes) -> str | None:
    """Why an encoded PNG or JPEG is cut short or damaged, None where it is whole or of another format (OpenCV
    decodes a truncated JPEG's first rows without an error): a JPEG needs its end-of-image marker (FF D9) after
    its last start-of-scan (FF DA), its marker segments inside the file (`_jpeg_structure`) and a decode without
    libjpeg's warnings; a PNG its IEND chunk and every chunk whole with its CRC right (`_png_structure`)."""
    if data[:2] == JPEG_SOI and data.rfind(b"\xff\xd9") < max(data.rfind(b"\xff\xda"), 2):
        return "truncated JPEG (no end-of-image marker after its last scan)"
    if data[:8] == PNG_SIGNATURE and b"IEND" not in data[-64:]:
        return "truncated PNG (no IEND chunk)"
    if data[:2] == JPEG_SOI:
        problem = _jpeg_structure(data)
        if problem is None:
            import cv2

            _, warnings = _decode_with_messages(data, cv2.IMREAD_UNCHANGED)
            if warnings:
                problem = f"damaged JPEG (libjpeg: {warnings})"
        return problem
    if data[:8] == PNG_SIGNATURE:
        return _png_structure(data)
    return None


def read_image(path: str | os.PathLike, what: str = "image", flags: int | None = None) -> np.ndarray:
    """An image file decoded by OpenCV (BGR order, cv2.IMREAD_UNCHANGED unless `flags`), refused with one ValueError
    naming `what` and the file where it is missing, unreadable, cut short or damaged (`truncated_image`)."""
    import cv2

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{what} {path}: cannot read ({exc.strerror or exc})") from None
    problem = truncated_image(data)
    if problem:
        raise ValueError(f"{what} {path}: {problem}; copy or export the file again")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED if flags is None else flags)
    if img is None:
        raise ValueError(f"{what} {path}: unreadable (not an image OpenCV can decode)")
    return img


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
