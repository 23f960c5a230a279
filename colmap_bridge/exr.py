"""Single-channel float32 EXR images (depth maps in mm) through OpenEXR."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import atomic
from .errors import BridgeError


def write_exr(path: str | Path, array: np.ndarray, channel: str = "Z") -> Path:
    """(H, W) float array -> float32 EXR with one channel, ZIP-compressed, written atomically."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic.temp_file(path, suffix=".exr") as tmp, \
            OpenEXR.File(header, {channel: np.ascontiguousarray(array, dtype=np.float32)}) as f:
        f.write(str(tmp))
    return Path(path)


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
