"""Calibration readers: each format is a small module; one table picks by file name or content."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..errors import CalibrationError
from .camera import CalibratedCamera
from .distortion import InverseRadial, NoDistortion, OpenCVDistortion
from .krt import read_krt, write_krt
from .numbers import read_text
from .options import LengthUnit, PixelCentre, ReaderOptions, TkaDistortion, TkaScale
from .tka import read_tka, write_tka
from .tsai import TsaiParameters, looks_like_tsai, read_tsai, write_tsai

Reader = Callable[[Path, ReaderOptions], list[CalibratedCamera]]

READERS: dict[str, Reader] = {"tka": read_tka, "krt": read_krt, "tsai": read_tsai}

# extensions a calibration file may have when it sits beside images in a capture folder
CALIBRATION_SUFFIXES = {".tka", ".cal", ".tsai", ".dat", ".txt", ".cam"}


def sniff_format(path: Path) -> str | None:
    """'tka', 'krt', 'tsai', or None when the file is not a calibration we know."""
    path = Path(path)
    if path.suffix.lower() == ".tka":
        return "tka"
    if path.name.lower().endswith("_par.txt"):
        return "krt"
    if path.suffix.lower() not in CALIBRATION_SUFFIXES:
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None
    if text.lstrip().startswith("%"):
        return "tka"
    if looks_like_tsai(text):
        return "tsai"
    return None


def read_calibration(path: str | Path, options: ReaderOptions = ReaderOptions(), fmt: str | None = None) -> list[CalibratedCamera]:
    """Read one calibration file; returns every camera it describes."""
    path = Path(path)
    fmt = fmt or sniff_format(path)
    if fmt is None:
        read_text(path)  # an empty or unreadable file gets its own message
        raise CalibrationError(
            "not a calibration file this tool reads (expected a .tka file, a *_par.txt K/R/t file, "
            "or a Tsai file of 15 or 19 numbers)", file=path)
    return READERS[fmt](path, options)


__all__ = [
    "CalibratedCamera", "CalibrationError", "InverseRadial", "LengthUnit", "NoDistortion", "OpenCVDistortion",
    "PixelCentre", "READERS", "ReaderOptions", "TkaDistortion", "TkaScale", "TsaiParameters", "read_calibration",
    "read_krt", "read_tka", "read_tsai", "sniff_format", "write_krt", "write_tka", "write_tsai",
]
