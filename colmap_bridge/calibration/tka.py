"""3dMD-style ``.tka`` files: one camera each, ``%``-tagged lines.

``%M`` is followed by three rows of the world-to-camera rotation; ``%X %Y %Z`` is the camera
centre in world mm (so t = -R C); ``%f`` focal length [mm]; ``%K %K2`` radial distortion;
``%S`` scale factor; ``%x %y`` pixel size [mm]; ``%a %b`` principal point [px];
``%is W H`` image size; ``%c`` decentering (read, must be zero). How K, K2 and S are read
is set by :class:`~.options.ReaderOptions` (default: Tsai's reading).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import CalibrationError
from .camera import CalibratedCamera
from .distortion import InverseRadial, NoDistortion, OpenCVDistortion
from .numbers import camera_name_from_path, parse_float, parse_positive, parse_size, read_text
from .options import ReaderOptions, TkaDistortion, TkaScale
from .rotation import check_rotation, nearest_rotation

_REQUIRED = ("M", "X", "Y", "Z", "f", "x", "y", "a", "b", "is")
_KNOWN = set(_REQUIRED) | {"K", "K2", "S", "c"}


def _tags(text: str, path: Path) -> dict[str, list[str]]:
    tags: dict[str, list[str]] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line or not line.startswith("%"):
            if line and not tags:
                raise CalibrationError(f"expected a %-tagged line, got {line[:40]!r}", file=path)
            continue
        if not line[1:].split():
            raise CalibrationError("a '%' with no tag after it", file=path)
        tag, *values = line[1:].split()
        if tag not in _KNOWN:
            raise CalibrationError(f"unknown tag %{tag}", file=path, field=tag)
        if tag in tags:
            raise CalibrationError("tag appears twice", file=path, field=tag)
        if tag == "M" and not values:
            rows = lines[i:i + 3]
            i += 3
            values = " ".join(rows).split()
        tags[tag] = values
    return tags


def _one(tags: dict[str, list[str]], tag: str, path: Path, default: str | None = None) -> str:
    values = tags.get(tag)
    if values is None:
        if default is None:
            raise CalibrationError(f"missing tag %{tag}", file=path, field=tag)
        return default
    if len(values) != 1:
        raise CalibrationError(f"expected one value, got {len(values)}", file=path, field=tag)
    return values[0]


def read_tka(path: str | Path, options: ReaderOptions = ReaderOptions()) -> list[CalibratedCamera]:
    path = Path(path)
    tags = _tags(read_text(path), path)
    for tag in _REQUIRED:
        if tag not in tags:
            raise CalibrationError(f"missing tag %{tag}", file=path, field=tag)
    m = tags["M"]
    if len(m) != 9:
        raise CalibrationError(f"expected 9 numbers (3 rows of 3), got {len(m)}", file=path, field="M")
    rotation = np.array([parse_float(v, file=path, field="M") for v in m]).reshape(3, 3)
    if (reason := check_rotation(rotation)) is not None:
        raise CalibrationError(f"rotation is {reason}", file=path, field="M")
    rotation = nearest_rotation(rotation)
    centre = np.array([parse_float(_one(tags, t, path), file=path, field=t) for t in "XYZ"])
    f = parse_positive(_one(tags, "f", path), file=path, field="f")
    px = parse_positive(_one(tags, "x", path), file=path, field="x")
    py = parse_positive(_one(tags, "y", path), file=path, field="y")
    a = parse_float(_one(tags, "a", path), file=path, field="a")
    b = parse_float(_one(tags, "b", path), file=path, field="b")
    k = parse_float(_one(tags, "K", path, "0"), file=path, field="K")
    k2 = parse_float(_one(tags, "K2", path, "0"), file=path, field="K2")
    s = parse_positive(_one(tags, "S", path, "1"), file=path, field="S")
    size = tags["is"]
    if len(size) != 2:
        raise CalibrationError(f"expected width and height, got {len(size)} values", file=path, field="is")
    width, height = (parse_size(v, file=path, field="is") for v in size)
    for v in tags.get("c", []):
        if parse_float(v, file=path, field="c") != 0.0:
            raise CalibrationError("decentering distortion is not supported (expected zeros)", file=path, field="c")

    sx = s if options.tka_scale is TkaScale.SX else 1.0
    if options.tka_distortion is TkaDistortion.TSAI:
        dist = InverseRadial(k * f**2, k2 * f**4) if (k or k2) else NoDistortion()
    else:
        dist = OpenCVDistortion(k1=k, k2=k2) if (k or k2) else NoDistortion()
    off = options.centre_offset
    camera = CalibratedCamera(
        name=camera_name_from_path(path), width=width, height=height,
        fx=f * sx / px, fy=f / py, cx=a + off, cy=b + off,
        rotation=rotation, translation=-rotation @ centre, distortion=dist, source=path,
    )
    return [camera]


def format_tka(camera: CalibratedCamera, *, pixel_size_mm: float, options: ReaderOptions = ReaderOptions()) -> str:
    """The .tka text for a camera, readable back by :func:`read_tka` with the same options."""
    dist = camera.distortion
    y = pixel_size_mm
    f = camera.fy * y
    s = camera.fx / camera.fy  # x == y, so S carries any fx/fy aspect
    if options.tka_scale is not TkaScale.SX and abs(s - 1.0) > 1e-15:
        raise ValueError(f"camera {camera.name}: fx != fy needs %S read as sx")
    if dist.kind == "none":
        k = k2 = 0.0
    elif dist.kind == "tsai" and options.tka_distortion is TkaDistortion.TSAI:
        k, k2 = dist.k1 / f**2, dist.k2 / f**4
    elif dist.kind == "opencv" and options.tka_distortion is TkaDistortion.OPENCV and not any(dist.coefficients()[2:]):
        k, k2 = dist.k1, dist.k2
    else:
        raise ValueError(f"camera {camera.name}: distortion {dist!r} cannot be written as {options.tka_distortion}")
    off = options.centre_offset
    r = camera.rotation
    c = camera.center
    lines = ["%M"] + [" ".join(f"{v:.17g}" for v in row) for row in r]
    lines += [f"%X {c[0]:.17g}", f"%Y {c[1]:.17g}", f"%Z {c[2]:.17g}", f"%f {f:.17g}",
              f"%K {k:.17g}", f"%K2 {k2:.17g}", f"%S {s:.17g}", f"%x {y:.17g}", f"%y {y:.17g}",
              f"%a {camera.cx - off:.17g}", f"%b {camera.cy - off:.17g}",
              f"%is {camera.width} {camera.height}", "%c 0 0"]
    return "\n".join(lines) + "\n"


def write_tka(path: str | Path, camera: CalibratedCamera, *, pixel_size_mm: float, options: ReaderOptions = ReaderOptions()) -> Path:
    return atomic.write_text(path, format_tka(camera, pixel_size_mm=pixel_size_mm, options=options))
