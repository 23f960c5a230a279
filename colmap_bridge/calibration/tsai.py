"""Tsai camera files as written by Reg Willson's calibration code.

19 numbers ``Ncx Nfx dx dy dpx dpy Cx Cy sx f kappa1 Tx Ty Tz Rx Ry Rz p1 p2``, or the last
15 of them (from dpx on); exterior-calibration outputs may start with words such as
"Extrinsic Parameter Calibration", which are skipped.
"""
from __future__ import annotations

import re
from dataclasses import astuple, dataclass, fields
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import CalibrationError
from .camera import CalibratedCamera
from .distortion import InverseRadial, NoDistortion
from .numbers import camera_name_from_path, parse_float, read_text
from .options import ReaderOptions
from .rotation import tsai_angles, tsai_rotation

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.IGNORECASE)
_POSITIVE = ("dpx", "dpy", "f", "sx")


@dataclass(frozen=True, kw_only=True)
class TsaiParameters:
    Ncx: float | None  # None in the 15-number variant
    Nfx: float | None
    dx: float | None
    dy: float | None
    dpx: float
    dpy: float
    Cx: float
    Cy: float
    sx: float
    f: float
    kappa1: float
    Tx: float
    Ty: float
    Tz: float
    Rx: float
    Ry: float
    Rz: float
    p1: float = 0.0
    p2: float = 0.0

    @property
    def rotation(self) -> np.ndarray:
        return tsai_rotation(self.Rx, self.Ry, self.Rz)

    @property
    def translation(self) -> np.ndarray:
        return np.array([self.Tx, self.Ty, self.Tz])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Exact Tsai projection, (N, 3) world mm -> (N, 2) pixels in the file's convention.

        Undistorted to distorted sensor coordinates solves ``Ru = Rd (1 + kappa1 Rd^2)`` for
        the smaller positive root in closed form (Cardano), saturating at
        ``sqrt(-1 / (3 kappa1))`` where the mapping folds.
        """
        pc = np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation
        xu = self.f * pc[:, 0] / pc[:, 2]
        yu = self.f * pc[:, 1] / pc[:, 2]
        ru = np.hypot(xu, yu)
        rd = _tsai_distorted_radius(ru, self.kappa1)
        ratio = np.divide(rd, ru, out=np.ones_like(ru), where=ru > 0)
        xd, yd = xu * ratio, yu * ratio
        return np.stack([xd * self.sx / self.dpx + self.Cx, yd / self.dpy + self.Cy], axis=-1)

    def to_camera(self, name: str, options: ReaderOptions = ReaderOptions(), source: Path | None = None) -> CalibratedCamera:
        off = options.centre_offset
        k1 = self.kappa1 * self.f**2
        return CalibratedCamera(
            name=name,
            width=int(round(self.Nfx)) if self.Nfx else 0,
            height=0,
            fx=self.f * self.sx / self.dpx,
            fy=self.f / self.dpy,
            cx=self.Cx + off,
            cy=self.Cy + off,
            rotation=self.rotation,
            translation=self.translation,
            distortion=InverseRadial(k1) if k1 else NoDistortion(),
            source=source,
        )

    @classmethod
    def from_camera(cls, camera: CalibratedCamera, *, pixel_size_mm: float, options: ReaderOptions = ReaderOptions()) -> "TsaiParameters":
        """A Tsai file's parameters for a camera with Tsai-style (kappa1-only) distortion."""
        dist = camera.distortion
        if dist.kind not in ("none", "tsai") or (dist.kind == "tsai" and dist.k2 != 0.0):
            raise ValueError(f"camera {camera.name}: a Tsai file stores kappa1 only, not {dist!r}")
        dpy = pixel_size_mm
        f = camera.fy * dpy
        sx = camera.fx / camera.fy  # dpx == dpy
        k1 = dist.k1 if dist.kind == "tsai" else 0.0
        rx, ry, rz = tsai_angles(camera.rotation)
        t = camera.translation
        off = options.centre_offset
        return cls(
            Ncx=float(camera.width), Nfx=float(camera.width), dx=dpy, dy=dpy, dpx=dpy, dpy=dpy,
            Cx=camera.cx - off, Cy=camera.cy - off, sx=sx, f=f, kappa1=k1 / f**2,
            Tx=float(t[0]), Ty=float(t[1]), Tz=float(t[2]), Rx=rx, Ry=ry, Rz=rz,
        )


def _tsai_distorted_radius(ru: np.ndarray, kappa1: float) -> np.ndarray:
    if kappa1 == 0.0:
        return ru.copy()
    # Rd^3 + p Rd + q = 0 with p = 1/kappa1, q = -Ru/kappa1
    p = 1.0 / kappa1
    q = -ru / kappa1
    disc = (p / 3.0) ** 3 + (q / 2.0) ** 2
    rd = np.empty_like(ru)
    one = disc >= 0
    s = np.sqrt(np.where(one, disc, 0.0))
    rd_one = np.cbrt(-q / 2.0 + s) + np.cbrt(-q / 2.0 - s)
    rd_one = np.where(rd_one < 0, np.sqrt(-1.0 / (3.0 * kappa1)) if kappa1 < 0 else 0.0, rd_one)
    s3 = np.sqrt(np.where(one, 0.0, -disc))
    mag = np.cbrt(np.hypot(-q / 2.0, s3))
    theta = np.arctan2(s3, -q / 2.0) / 3.0
    rd_three = -mag * np.cos(theta) + np.sqrt(3.0) * mag * np.sin(theta)
    rd[:] = np.where(one, rd_one, rd_three)
    # saturation where the cubic has no positive root below the fold
    if kappa1 < 0:
        rd = np.minimum(rd, np.sqrt(-1.0 / (3.0 * kappa1)))
    return rd


def parse_tsai(text: str, path: Path) -> TsaiParameters:
    tokens = text.split()
    # exterior-calibration outputs carry a header of words; numbers (and NaN) are data
    first_numeric = next((i for i, t in enumerate(tokens) if _NUMBER.match(t)), len(tokens))
    header, numbers = tokens[:first_numeric], tokens[first_numeric:]
    if any(not w.isalpha() for w in header):
        raise CalibrationError(f"unexpected text {' '.join(header)!r} before the parameters", file=path)
    names = [f.name for f in fields(TsaiParameters)]
    if len(numbers) == 19:
        used = names
    elif len(numbers) == 15:
        used = names[4:]
    else:
        if len(numbers) > 0 and len(numbers) < 19:
            bad = next((t for t in numbers if not _NUMBER.match(t)), None)
            if bad is not None:
                idx = numbers.index(bad)
                field = names[idx] if idx < 19 else f"value {idx + 1}"
                raise CalibrationError(f"expected a number, got {bad!r}", file=path, field=field)
        raise CalibrationError(
            f"expected 19 numbers (Ncx Nfx dx dy dpx dpy Cx Cy sx f kappa1 Tx Ty Tz Rx Ry Rz p1 p2) "
            f"or the last 15 of them, got {len(numbers)} values",
            file=path,
        )
    values = {name: parse_float(tok, file=path, field=name) for name, tok in zip(used, numbers)}
    for name in _POSITIVE:
        if values[name] <= 0:
            raise CalibrationError(f"expected a positive number, got {values[name]:g}", file=path, field=name)
    for name in ("Ncx", "Nfx"):
        if name in values and (values[name] < 1 or values[name] != int(values[name])):
            raise CalibrationError(f"expected a positive whole number, got {values[name]:g}", file=path, field=name)
    if "Nfx" not in values:
        values.update(Ncx=None, Nfx=None, dx=None, dy=None)
    return TsaiParameters(**values)


def read_tsai(path: str | Path, options: ReaderOptions = ReaderOptions()) -> list[CalibratedCamera]:
    path = Path(path)
    params = parse_tsai(read_text(path), path)
    return [params.to_camera(camera_name_from_path(path), options, source=path)]


def format_tsai(params: TsaiParameters) -> str:
    return "".join(f"{v: .10e}\n" for v in astuple(params))


def write_tsai(path: str | Path, params: TsaiParameters) -> Path:
    if params.Nfx is None:
        raise ValueError("writing the 15-number variant is not supported; give Ncx, Nfx, dx, dy")
    return atomic.write_text(path, format_tsai(params))


def looks_like_tsai(text: str) -> bool:
    tokens = text.split()
    numbers = [t for t in tokens if _NUMBER.match(t)]
    return len(numbers) in (15, 19) and all(t.isalpha() or _NUMBER.match(t) for t in tokens)
