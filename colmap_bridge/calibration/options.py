"""Choices the calibration formats leave open, settled explicitly (defaults: the Tsai reading)."""
from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from ..validation import check_fields


class PixelCentre(StrEnum):
    # Files give pixel coordinates with integer pixel centres (OpenCV's convention, and that of
    # the calibration tools built on it); COLMAP's are half a pixel further: cx_colmap = Cx + 0.5.
    INTEGER = "integer"
    # Files already use COLMAP's convention (top-left pixel centre at 0.5, 0.5).
    HALF = "half"


class TkaDistortion(StrEnum):
    # K [1/mm^2] and K2 [1/mm^4] act on distorted sensor coordinates: Xu = Xd (1 + K rd^2 + K2 rd^4).
    TSAI = "tsai"
    # K and K2 are OpenCV's k1, k2 on undistorted normalized coordinates.
    OPENCV = "opencv"


class TkaScale(StrEnum):
    SX = "sx"  # %S is Tsai's horizontal scale factor sx
    IGNORE = "ignore"  # %S is some other scale; sx = 1


class LengthUnit(StrEnum):
    MM = "mm"
    M = "m"

    @property
    def to_mm(self) -> float:
        return 1000.0 if self is LengthUnit.M else 1.0


@dataclass(frozen=True, kw_only=True)
class ReaderOptions:
    pixel_centre: PixelCentre = PixelCentre.INTEGER
    tka_distortion: TkaDistortion = TkaDistortion.TSAI
    tka_scale: TkaScale = TkaScale.SX
    # Middlebury's *_par.txt files are in metres; the bridge works in millimetres.
    krt_unit: LengthUnit = LengthUnit.M

    def validate(self) -> "ReaderOptions":
        check_fields(self)
        return self

    @property
    def centre_offset(self) -> float:
        return 0.5 if self.pixel_centre is PixelCentre.INTEGER else 0.0
