"""``OUT/manifest.json``: what ``reconstruct`` made, for the Blender add-on (format version 1).

Fields (the add-on reads them; a change here is a new version):

    format          "colmap-bridge-output"
    version         1
    units           "mm"  lengths in every file listed
    up              [x, y, z]  world "up" of the rig (unit vector; the cameras' mean image-up)
    cameras         {camera: {"role": "stereo" | "texture"}}
    pairs           [[top, bottom], ...]  vertical stereo pairs
    frames          [{"name", "workspace", "fused", "mesh", "report", "quality"}, ...]  sorted by frame key;
                    paths relative to OUT (null where the file is not there), quality = report.json's
    matchers        the dense matchers whose maps were fused
    bridge_version  colmap-bridge version that wrote it
    capture         the capture folder (absolute)
    written         UTC time, ISO 8601
    failed          (only when a frame failed; ``batch`` writes it) [{"name", "stage", "error", "log",
                    "attempts", ...}, ...] sorted by frame key; a failed frame is not under "frames".
                    Readers of version 1 that do not know it ignore it.

Frame entries may carry more fields (``batch`` adds timings, the worker, usage); readers ignore them.
"""
from __future__ import annotations

import datetime
import json
from pathlib import Path

from .. import atomic

FILE = "manifest.json"
FORMAT = "colmap-bridge-output"
VERSION = 1


def frame_entry(out: Path, name: str, *, workspace: Path, fused: Path, mesh: Path, report: Path, quality: dict) -> dict:
    """One frame's entry; each path relative to ``out``, or None where nothing is there."""
    def rel(p: Path) -> str | None:
        return p.relative_to(out).as_posix() if p.is_file() or p.is_dir() else None

    return {"name": name, "workspace": rel(workspace), "fused": rel(fused), "mesh": rel(mesh), "report": rel(report),
            "quality": quality}


def earlier_frames(out: Path, still_there) -> dict[str, dict]:
    """Entries of an existing manifest whose frames ``still_there(name)``; none if it is unreadable."""
    path = out / FILE
    if not path.is_file():
        return {}
    try:
        return {e["name"]: e for e in json.loads(path.read_text()).get("frames", []) if still_there(e["name"])}
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError):
        return {}


def earlier_failures(out: Path) -> dict[str, dict]:
    """The "failed" records of an existing manifest; none if it is unreadable."""
    path = out / FILE
    if not path.is_file():
        return {}
    try:
        return {f["name"]: f for f in json.loads(path.read_text()).get("failed", []) if isinstance(f, dict)}
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError):
        return {}


def write_manifest(out: Path, *, up, roles: dict[str, str], pairs: list[tuple[str, str]], frames: dict[str, dict],
                   matchers: tuple[str, ...], capture: Path, bridge_version: str,
                   failed: dict[str, dict] | None = None) -> Path:
    """Write ``out/manifest.json`` atomically; ``frames``: name -> :func:`frame_entry`; ``failed``: name ->
    failure record."""
    doc = {
        "format": FORMAT, "version": VERSION, "units": "mm",
        "up": [float(u) for u in up],
        "cameras": {c: {"role": r} for c, r in roles.items()},
        "pairs": [list(p) for p in pairs],
        "frames": [frames[k] for k in sorted(frames, key=lambda k: (len(k), k))],
        "matchers": list(matchers),
        "bridge_version": bridge_version,
        "capture": str(Path(capture).resolve()),
        "written": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    if failed:
        doc["failed"] = [failed[k] for k in sorted(failed, key=lambda k: (len(k), k))]
    return atomic.write_text(out / FILE, json.dumps(doc, indent=2) + "\n")
