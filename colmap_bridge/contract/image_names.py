"""How capture images are named, one grammar for the bridge and the add-on (version 1).

    [<folder>/]<ROLE>_<CAMERA>_<FRAME>.<ext>       e.g. frame_000/STEREO_1A_000.bmp

ROLE     ``STEREO`` or ``TEXTURE`` (any case): what the camera is for
CAMERA   the calibration's camera name: letters and digits, and ``-`` or ``_`` inside
         (``1A``, ``cam-01``, ``left_07``)
FRAME    digits: the capture instant; the last ``_``-separated part of the name
ext      any image extension

The frame is the last part and the role the first, so a camera name may hold ``_`` itself.
Images may also be ``<frame folder>/<CAMERA>.<ext>`` (the folder is the frame) or any name a
K/R/t calibration file lists; workspace.json's ``frames`` then says which camera and frame
each image is, and readers take it from there before this grammar. In a workspace an image is
named by its path relative to the capture folder (posix), folder included.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import PurePosixPath

VERSION = 1
ROLES = ("stereo", "texture")
_STEM = re.compile(r"^(?P<role>[A-Za-z]+)_(?P<camera>[A-Za-z0-9](?:[A-Za-z0-9_-]*[A-Za-z0-9])?)_(?P<frame>\d+)$")


@dataclass(frozen=True)
class ImageName:
    role: str  # as written (a known role only when role.lower() is in ROLES)
    camera: str
    frame: str


def parse_stem(stem: str) -> ImageName | None:
    """``"STEREO_1A_000"`` -> ImageName("STEREO", "1A", "000"); None if the stem does not follow the grammar.
    The role is not checked (the caller says what an unknown role means)."""
    m = _STEM.match(stem)
    return ImageName(m["role"], m["camera"], m["frame"]) if m else None


def parse_image_name(name: str) -> ImageName | None:
    """An image name or path (any folders, any extension) -> its parts, or None."""
    return parse_stem(PurePosixPath(str(name).replace("\\", "/")).stem)


def image_name(role: str, camera: str, frame: str, ext: str, folder: str | None = None) -> str:
    """The name the grammar gives: ``[folder/]ROLE_CAMERA_FRAME.ext``."""
    stem = f"{role.upper()}_{camera}_{frame}"
    if parse_stem(stem) is None:
        raise ValueError(f"{stem!r} does not follow ROLE_CAMERA_FRAME (camera {camera!r}, frame {frame!r})")
    return f"{folder}/{stem}.{ext.lstrip('.')}" if folder else f"{stem}.{ext.lstrip('.')}"
