"""Frame keys: how a capture names its instants, and so its output folders (``frame_<key>``).

A key is the frame number where the capture gives one: ``STEREO_1A_000.bmp`` and a folder
``frame_000/`` (or ``Frame-000``, ``frame000``) both give ``000``, so ``--frames 000`` means the
same instant whichever naming the capture uses and the output folder reads ``frame_000``, not
``frame_frame_000``. Other folder names are kept as they are; images lying in the capture
folder itself, with no frame number, are one frame, ``000``.
"""
from __future__ import annotations

import re

ROOT_KEY = "000"
# "frame" as a word of its own before the rest: a separator, or digits right after it
_FRAME_PREFIX = re.compile(r"^frames?(?:[ _.\-]+(?P<rest>.+)|(?P<digits>\d+))$", re.IGNORECASE)


def folder_key(folder_name: str) -> str:
    """The frame key of a frame folder's name."""
    m = _FRAME_PREFIX.match(folder_name)
    return (m["rest"] or m["digits"]) if m else folder_name
