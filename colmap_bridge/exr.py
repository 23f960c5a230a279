"""Single-channel float32 EXR images (depth maps in mm) through OpenEXR."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from . import atomic
from .errors import BridgeError


def write_exr(path: str | Path, array: np.ndarray, channel: str = "Z") -> Path:
    """(H, W) float array -> float32 EXR with one channel, ZIP-compressed, written atomically."""
    import OpenEXR

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    fd, tmp = tempfile.mkstemp(prefix=f".tmp-{path.stem}-", suffix=".exr", dir=path.parent)
    os.close(fd)
    try:
        with OpenEXR.File(header, {channel: np.ascontiguousarray(array, dtype=np.float32)}) as f:
            f.write(tmp)
        os.chmod(tmp, 0o666 & ~atomic._umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_exr(path: str | Path, channel: str | None = None) -> np.ndarray:
    import OpenEXR

    path = Path(path)
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            name = channel or next(iter(channels))
            if name not in channels:
                raise BridgeError(f"no channel {name!r} (has {', '.join(channels)})", file=path, field="channel")
            return np.array(channels[name].pixels, dtype=np.float32)
    except (OSError, RuntimeError) as e:
        raise BridgeError(f"not a readable EXR file ({e})", file=path) from None
