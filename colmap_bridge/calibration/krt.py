"""Plain K/R/t files in Middlebury's ``*_par.txt`` layout.

First line: the number of images; then one line per image:
``name k11 k12 k13 k21 k22 k23 k31 k32 k33 r11 ... r33 t1 t2 t3`` with P = K [R | t]
(world to camera), pixel origin at the top-left corner with integer pixel centres, no
distortion. Lengths are converted to millimetres by ``ReaderOptions.krt_unit``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import CalibrationError
from .camera import CalibratedCamera
from .numbers import parse_float, read_text
from .options import ReaderOptions
from .rotation import check_rotation, nearest_rotation


def read_krt(path: str | Path, options: ReaderOptions = ReaderOptions()) -> list[CalibratedCamera]:
    path = Path(path)
    lines = [ln for ln in read_text(path).splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    try:
        count = int(lines[0].split()[0])
    except (ValueError, IndexError):
        raise CalibrationError(f"expected the image count on the first line, got {lines[0][:40]!r}", file=path, field="count") from None
    rows = lines[1:]
    if len(rows) != count:
        raise CalibrationError(f"the first line announces {count} images but {len(rows)} follow", file=path, field="count")
    cameras = []
    scale = options.krt_unit.to_mm
    off = options.centre_offset
    for lineno, row in enumerate(rows, start=2):
        tokens = row.split()
        if len(tokens) != 22:
            raise CalibrationError(f"line {lineno}: expected an image name and 21 numbers, got {len(tokens) - 1} numbers", file=path, field="line")
        name = tokens[0]
        values = [parse_float(v, file=path, field=f"{name} value {i + 1}") for i, v in enumerate(tokens[1:])]
        K = np.array(values[:9]).reshape(3, 3)
        R = np.array(values[9:18]).reshape(3, 3)
        t = np.array(values[18:21]) * scale
        if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]) or np.any(K[2] != [0, 0, 1]) or K[1, 0] != 0:
            raise CalibrationError("expected K = [[fx 0 cx] [0 fy cy] [0 0 1]] (no skew)", file=path, field=f"{name} K")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CalibrationError("expected positive focal lengths", file=path, field=f"{name} K")
        if (reason := check_rotation(R)) is not None:
            raise CalibrationError(f"rotation is {reason}", file=path, field=f"{name} R")
        R = nearest_rotation(R)
        cameras.append(CalibratedCamera(
            name=Path(name).stem, width=0, height=0, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2] + off, cy=K[1, 2] + off,
            rotation=R, translation=t, source=path, image_name=name,
        ))
    return cameras


def write_krt(path: str | Path, cameras: list[CalibratedCamera], options: ReaderOptions = ReaderOptions()) -> Path:
    scale = options.krt_unit.to_mm
    off = options.centre_offset
    out = [str(len(cameras))]
    for cam in cameras:
        if not cam.distortion.is_identity:
            raise ValueError(f"camera {cam.name}: K/R/t files cannot store distortion")
        K = cam.K.copy()
        K[0, 2] -= off
        K[1, 2] -= off
        nums = list(K.ravel()) + list(cam.rotation.ravel()) + list(cam.translation / scale)
        out.append(" ".join([cam.image_name or f"{cam.name}.png"] + [f"{v:.17g}" for v in nums]))
    return atomic.write_text(path, "\n".join(out) + "\n")
