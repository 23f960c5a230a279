"""COLMAP depth and normal map files (``stereo/{depth,normal}_maps/<image>.<kind>.bin``).

Layout: ASCII header ``W&H&C&`` then little-endian float32 with each channel stored as its own
plane. Written here rather than with ``pycolmap.NormalMap.from_array``, which copies an HxWx3
array into the planar buffer unchanged and scrambles the channels.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import WorkspaceError


def write_map(path: str | Path, array: np.ndarray) -> Path:
    """(H, W) or (H, W, C) float array -> COLMAP .bin map."""
    a = np.asarray(array, dtype="<f4")
    planes = a[None] if a.ndim == 2 else np.transpose(a, (2, 0, 1))
    c, h, w = planes.shape
    return atomic.write_bytes(path, f"{w}&{h}&{c}&".encode() + np.ascontiguousarray(planes).tobytes())


def read_map(path: str | Path) -> np.ndarray:
    """COLMAP .bin map -> (H, W) or (H, W, C) float32 array."""
    path = Path(path)
    data = path.read_bytes()
    fields, pos = [], 0
    for _ in range(3):
        end = data.find(b"&", pos)
        if end < 0:
            raise WorkspaceError("not a COLMAP map file (expected a 'W&H&C&' header)", file=path)
        fields.append(data[pos:end])
        pos = end + 1
    try:
        w, h, c = (int(f) for f in fields)
    except ValueError:
        raise WorkspaceError(f"not a COLMAP map file (header {data[:pos]!r})", file=path) from None
    if min(w, h, c) < 1:
        raise WorkspaceError(f"header gives size {w}x{h}x{c}, expected positive width, height and channels",
                             file=path)
    if len(data) - pos != 4 * w * h * c:
        raise WorkspaceError(f"header says {w}x{h}x{c} float32 values ({4 * w * h * c} bytes), the file holds "
                             f"{len(data) - pos} bytes after it (truncated or not a map)", file=path)
    body = np.frombuffer(data, dtype="<f4", offset=pos)
    planes = body.reshape(c, h, w)
    return planes[0].copy() if c == 1 else np.transpose(planes, (1, 2, 0)).copy()


def map_path(workspace: str | Path, image_name: str, kind: str = "geometric", what: str = "depth") -> Path:
    """``workspace/stereo/{what}_maps/<image_name>.<kind>.bin``."""
    return Path(workspace) / "stereo" / f"{what}_maps" / f"{image_name}.{kind}.bin"
