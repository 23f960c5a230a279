"""The neutral rig description, ``rig.toml``: every camera inline, roles and pairs editable by hand.

A capture folder holding a ``rig.toml`` uses it instead of its calibration files, so a user
can fix a role or a pair without touching the vendor's files. ``[[pairs]]`` tables name pairs
explicitly (``reference = "..."``, ``source = "..."``; any orientation); without a ``pairs`` key the
pairs come from the rig's geometry (rig/pairs.py), and ``pairs = []`` means none.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from .. import atomic
from ..calibration.camera import CalibratedCamera
from ..calibration.distortion import distortion_from_dict
from ..calibration.rotation import check_rotation, nearest_rotation
from ..errors import RigError
from .model import Rig, Role, StereoPair
from .pairs import detect_pairs

FORMAT = "colmap-bridge-rig"
VERSION = 1

_HEADER = """\
# Rig description written by colmap-bridge. Edit roles and pairs freely.
# Units: millimetres. Pixels: COLMAP's convention, the centre of the top-left pixel is (0.5, 0.5).
# rotation/translation are cam_from_world: x_cam = rotation @ x_world + translation.
# distortion "tsai": x_u = x_d (1 + k1 r_d^2 + k2 r_d^4) on normalized coordinates (distorted -> undistorted);
# "opencv": k1 k2 p1 p2 k3 of OpenCV's model (undistorted -> distorted); "none".
"""


def _num(v: float) -> str:
    if not math.isfinite(v):
        raise ValueError(f"cannot write non-finite value {v}")
    return repr(float(v))


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def format_rig(rig: Rig, relative_to: Path | None = None) -> str:
    out = [_HEADER, f'format = "{FORMAT}"', f"version = {VERSION}", 'units = "mm"']
    if not rig.pairs:  # none, said so (no key would mean "from geometry"); top-level keys precede the tables
        out.append("pairs = []")
    out.append("")
    for cam in rig.cameras:
        out += ["[[cameras]]", f"name = {_str(cam.name)}", f'role = "{rig.roles[cam.name].value}"',
                f"width = {cam.width}", f"height = {cam.height}"]
        out += [f"{k} = {_num(getattr(cam, k))}" for k in ("fx", "fy", "cx", "cy")]
        out += [f'distortion = "{cam.distortion.kind}"',
                "coefficients = [" + ", ".join(_num(v) for v in cam.distortion.coefficients()) + "]",
                "rotation = [" + ", ".join("[" + ", ".join(_num(v) for v in row) + "]" for row in cam.rotation) + "]",
                "translation = [" + ", ".join(_num(v) for v in cam.translation) + "]"]
        if cam.image_name:
            out.append(f"image_name = {_str(cam.image_name)}")
        if cam.source is not None:
            src = Path(cam.source)
            if relative_to is not None:
                try:
                    src = src.resolve().relative_to(Path(relative_to).resolve())
                except ValueError:
                    pass
            out.append(f"source = {_str(src.as_posix())}")
        out.append("")
    for pair in rig.pairs:
        out += ["[[pairs]]", f"reference = {_str(pair.reference)}", f"source = {_str(pair.source)}", ""]
    return "\n".join(out)


def write_rig(path: str | Path, rig: Rig) -> Path:
    path = Path(path)
    return atomic.write_text(path, format_rig(rig, relative_to=path.parent))


def _get(table: dict, key: str, kind, path: Path, where: str):
    if key not in table:
        raise RigError("missing", file=path, field=f"{where}.{key}")
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise RigError(f"expected {getattr(kind, '__name__', kind)}, got {value!r}", file=path, field=f"{where}.{key}")
    if kind is float and not math.isfinite(value):
        raise RigError(f"expected a finite number, got {value}", file=path, field=f"{where}.{key}")
    return value


def _array(table: dict, key: str, shape: tuple[int, ...], path: Path, where: str) -> np.ndarray:
    try:
        a = np.array(table[key], dtype=np.float64)
    except KeyError:
        raise RigError("missing", file=path, field=f"{where}.{key}") from None
    except (TypeError, ValueError):
        raise RigError("expected numbers", file=path, field=f"{where}.{key}") from None
    if shape and a.shape != shape:
        raise RigError(f"expected shape {shape}, got {a.shape}", file=path, field=f"{where}.{key}")
    if not np.all(np.isfinite(a)):
        raise RigError("expected finite numbers", file=path, field=f"{where}.{key}")
    return a


def read_rig(path: str | Path) -> Rig:
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise RigError(f"not valid TOML ({e})", file=path) from None
    except OSError as e:
        raise RigError(f"cannot be read ({e.strerror})", file=path) from None
    if doc.get("format") != FORMAT:
        raise RigError(f"expected format = \"{FORMAT}\"", file=path, field="format")
    if doc.get("version") != VERSION:
        raise RigError(f"expected version = {VERSION}, got {doc.get('version')!r}", file=path, field="version")
    tables = doc.get("cameras")
    if not isinstance(tables, list) or not tables:
        raise RigError("expected at least one [[cameras]] table", file=path, field="cameras")
    cameras, roles = [], {}
    for i, t in enumerate(tables):
        where = f"cameras[{i}]"
        name = _get(t, "name", str, path, where)
        where = f"cameras[{name}]"
        if name in roles:
            raise RigError("duplicate camera", file=path, field=f"{where}.name")
        roles[name] = Role.parse(_get(t, "role", str, path, where), file=path, field=f"{where}.role")
        rotation = _array(t, "rotation", (3, 3), path, where)
        if (reason := check_rotation(rotation)) is not None:
            raise RigError(f"rotation is {reason}", file=path, field=f"{where}.rotation")
        rotation = nearest_rotation(rotation)
        try:
            dist = distortion_from_dict(_get(t, "distortion", str, path, where),
                                        list(_array(t, "coefficients", (), path, where).ravel()))
        except (ValueError, TypeError) as e:
            raise RigError(str(e), file=path, field=f"{where}.distortion") from None
        src = t.get("source")
        cameras.append(CalibratedCamera(
            name=name, width=_get(t, "width", int, path, where), height=_get(t, "height", int, path, where),
            **{k: _get(t, k, float, path, where) for k in ("fx", "fy", "cx", "cy")},
            rotation=rotation, translation=_array(t, "translation", (3,), path, where), distortion=dist,
            source=(path.parent / src) if isinstance(src, str) else path, image_name=t.get("image_name"),
        ))
    if "pairs" not in doc:  # absent: find them from geometry; `pairs = []` means none
        stereo = [c for c in cameras if roles[c.name] is Role.STEREO]
        return Rig(cameras=cameras, roles=roles, pairs=detect_pairs(stereo))
    pairs = []
    for i, p in enumerate(doc["pairs"]):
        # "top"/"bottom": the names of rig.toml files written when pairs could only be vertical
        keys = ("reference", "source") if "reference" in p or "top" not in p else ("top", "bottom")
        ref, src = (_get(p, k, str, path, f"pairs[{i}]") for k in keys)
        if ref == src:
            raise RigError(f"pairs a camera with itself ({ref!r})", file=path, field=f"pairs[{i}]")
        for name in (ref, src):
            if name not in roles:
                raise RigError(f"names camera {name!r}, which the rig does not have", file=path, field=f"pairs[{i}]")
        pairs.append(StereoPair(ref, src))
    return Rig(cameras=cameras, roles=roles, pairs=pairs)
