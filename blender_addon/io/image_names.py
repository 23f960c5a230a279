"""Image names: which camera, frame and role an image of a COLMAP model belongs to, by its name.

The bridge names the images of a workspace by their path relative to the capture root
(``frame_000/STEREO_1A_000.png``, but also ``left.png``, ``dinoSR0001.png``, ``frame_000/cam01.png``)
and records frame -> camera -> image name and the cameras' roles in workspace.json
(:mod:`.workspace`), so readers take camera, frame and role from there. The name is parsed only
for models without that record (a bare COLMAP model), by the grammar the bridge reads captures
with (``colmap_bridge/contract/image_names.py``; the add-on cannot import it):

    [<folder>/]<ROLE>_<CAMERA>_<FRAME>.<ext>   ROLE stereo or texture (any case); CAMERA letters and
                                               digits, with - or _ inside (1A, cam-01, left_07);
                                               FRAME digits, the last part: all three from the name
    <folder>/<camera>.<ext>                    camera = the file's stem, frame = the folder's name
    <camera>.<ext>                             camera = the file's stem, frame unknown ("")

A name with another prefix (``MARKERS_1A_000``) is a plain name here; the bridge refuses such
images in a capture, so no workspace it writes holds one.

An unknown frame is "" rather than the bridge's "0" for a single-frame capture: a reader can then
group by COLMAP's own frames (multi-camera rigs) instead.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import PurePosixPath

ROLES = ("stereo", "texture")
_ROLE_NAME = re.compile(r"^(?P<role>STEREO|TEXTURE)_(?P<camera>[A-Za-z0-9](?:[A-Za-z0-9_-]*[A-Za-z0-9])?)"
                        r"_(?P<frame>\d+)$", re.IGNORECASE)


@dataclass(frozen=True)
class ImageName:
    camera: str
    frame: str  # "" when the name does not say
    role: str | None  # "stereo" or "texture" when the name has the prefix, else None


def parse_image_name(name: str) -> ImageName:
    """``"frame_000/TEXTURE_1C_000.png"`` -> ``ImageName("1C", "000", "texture")``;
    ``"frame_000/cam01.png"`` -> ``ImageName("cam01", "frame_000", None)``; ``"left.png"`` ->
    ``ImageName("left", "", None)``. Any name gives an answer (the stem is the camera)."""
    path = PurePosixPath(name.replace("\\", "/"))
    match = _ROLE_NAME.match(path.stem)
    if match:
        return ImageName(camera=match["camera"], frame=match["frame"], role=match["role"].lower())
    folder = path.parent.name  # "" at the top of the image folder
    return ImageName(camera=path.stem, frame=folder, role=None)
