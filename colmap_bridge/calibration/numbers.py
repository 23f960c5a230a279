"""Number parsing shared by the readers: every failure names the file and the field."""
from __future__ import annotations

import math
from pathlib import Path

from ..errors import CalibrationError


def parse_float(token: str, *, file: Path, field: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise CalibrationError(f"expected a number, got {token!r}", file=file, field=field) from None
    if not math.isfinite(value):
        raise CalibrationError(f"expected a finite number, got {token!r}", file=file, field=field)
    return value


def parse_positive(token: str, *, file: Path, field: str) -> float:
    value = parse_float(token, file=file, field=field)
    if value <= 0:
        raise CalibrationError(f"expected a positive number, got {token}", file=file, field=field)
    return value


def parse_size(token: str, *, file: Path, field: str) -> int:
    value = parse_float(token, file=file, field=field)
    if value != int(value) or value < 1:
        raise CalibrationError(f"expected a positive whole number of pixels, got {token}", file=file, field=field)
    return int(value)


def read_text(path: Path) -> str:
    try:
        text = Path(path).read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        raise CalibrationError("not a text file", file=path) from None
    except OSError as e:
        raise CalibrationError(f"cannot be read ({e.strerror})", file=path) from None
    if not text.strip():
        raise CalibrationError("file is empty", file=path)
    return text


def camera_name_from_path(path: Path) -> str:
    """``calib_1A.tka`` -> ``1A``; other stems are used as they are."""
    stem = Path(path).stem
    return stem[len("calib_"):] if stem.lower().startswith("calib_") and len(stem) > 6 else stem
