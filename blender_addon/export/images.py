"""Texture images on disk: PNG (8/16-bit, written with zlib) and EXR (float, through OpenEXR)."""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from ..errors import TexturingError
from ..texturing.image import srgb_to_uint8
from . import atomic

_PNG_COLOUR = {1: 0, 2: 4, 3: 2, 4: 6}  # channels -> PNG colour type (grey, grey+alpha, RGB, RGBA)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(pixels: np.ndarray, *, level: int = 6) -> bytes:
    """(H,W) or (H,W,C) uint8/uint16 array (row 0 = top) -> PNG bytes.

    Every row uses the "Up" filter (difference to the row above), computed for the whole image
    at once; it compresses smooth textures well and needs no per-pixel loop.
    """
    a = np.asarray(pixels)
    if a.dtype not in (np.uint8, np.uint16):
        raise TexturingError(f"{a.dtype=} but expected uint8 or uint16", field="pixels")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in _PNG_COLOUR or 0 in a.shape[:2]:
        raise TexturingError(f"{a.shape=} but expected (H,W) or (H,W,1..4)", field="pixels")
    h, w, c = a.shape
    raw = a.astype(">u2").view(np.uint8) if a.dtype == np.uint16 else a
    rows = np.ascontiguousarray(raw).reshape(h, -1)
    up = rows.copy()
    up[1:] -= rows[:-1]  # uint8 arithmetic wraps modulo 256, as the filter requires
    body = np.concatenate([np.full((h, 1), 2, np.uint8), up], axis=1)
    ihdr = struct.pack(">IIBBBBB", w, h, 16 if a.dtype == np.uint16 else 8, _PNG_COLOUR[c], 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr)
            + _chunk(b"sRGB", b"\x00") * (c >= 3) + _chunk(b"IDAT", zlib.compress(body.tobytes(), level))
            + _chunk(b"IEND", b""))


def write_png(path: str | Path, pixels: np.ndarray) -> Path:
    """Write an 8/16-bit PNG atomically."""
    return atomic.write_bytes(path, encode_png(pixels))


def write_exr(path: str | Path, image: np.ndarray, *, half: bool = False) -> Path:
    """(H,W,3|4) float image (linear light) -> EXR with R,G,B[,A] channels, ZIP-compressed, atomically."""
    import OpenEXR

    a = np.asarray(image, dtype=np.float16 if half else np.float32)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise TexturingError(f"{a.shape=} but expected (H,W,3) or (H,W,4)", field="image")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    channels = {"RGB" if a.shape[2] == 3 else "RGBA": np.ascontiguousarray(a)}
    with atomic.temp_file(path, suffix=".exr") as tmp, OpenEXR.File(header, channels) as f:
        f.write(str(tmp))
    return Path(path)


def write_texture(path: str | Path, linear: np.ndarray, *, half: bool = True) -> Path:
    """A baked texture (H,W,3) in linear light: ``.png`` -> 8-bit sRGB, ``.exr`` -> linear float
    (half precision: 11 significant bits, far finer than 8-bit sRGB steps; ``half=False`` full)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return write_png(path, srgb_to_uint8(linear))
    if suffix == ".exr":
        return write_exr(path, linear, half=half)
    raise TexturingError(f"unsupported texture format {suffix!r}, expected .png or .exr", file=path, field="suffix")
