"""Image files of a capture: names, sizes."""
from __future__ import annotations

import struct
from pathlib import Path

from ..errors import CaptureError

IMAGE_SUFFIXES = {".bmp", ".png", ".tif", ".tiff", ".jpg", ".jpeg"}


def is_image(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the file header (PNG, BMP), else by decoding."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(32)
    except OSError as e:
        raise CaptureError(f"cannot be read ({e.strerror})", file=path) from None
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    if head[:2] == b"BM" and len(head) >= 26:
        w, h = struct.unpack("<ii", head[18:26])
        return w, abs(h)
    import cv2

    from .capture_check import quiet_fd2

    with quiet_fd2():  # libjpeg's "Premature end of JPEG file" names no file; the capture check names it
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CaptureError("not a readable image", file=path)
    return img.shape[1], img.shape[0]

