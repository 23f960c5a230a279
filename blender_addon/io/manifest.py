"""The bridge's output folder description (manifest.json, format "colmap-bridge-output", version 1)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from .json_doc import field_error, read_json_object

FORMAT = "colmap-bridge-output"
VERSIONS = {1}
UNITS = {"mm": 1.0, "m": 1000.0}  # millimetres per unit (the workspace.json units too)


@dataclass(frozen=True)
class ManifestFrame:
    name: str
    workspace: Path
    fused: Path | None
    mesh: Path | None
    report: Path | None


@dataclass(frozen=True)
class Manifest:
    path: Path
    units: str
    up: tuple[float, float, float] | None
    roles: dict[str, str]
    pairs: list[tuple[str, str]]
    frames: list[ManifestFrame] = field(default_factory=list)


def read_manifest(path: str | Path) -> Manifest:
    """Read and check manifest.json; every referenced path must exist. Raises ReconstructionError."""
    path = Path(path)
    data = read_json_object(path, "the bridge's manifest.json")

    def fail(field_name: str, expected: str, got=None):
        raise field_error(path, field_name, expected, got)

    if data.get("format") != FORMAT:
        fail("format", f'"{FORMAT}"', data.get("format"))
    if data.get("version") not in VERSIONS:
        fail("version", " or ".join(map(str, sorted(VERSIONS))), data.get("version"))
    units = data.get("units")
    if units not in UNITS:
        fail("units", " or ".join(f'"{u}"' for u in UNITS), units)
    up = data.get("up")
    if up is not None:
        if (not isinstance(up, list) or len(up) != 3 or not all(isinstance(v, (int, float)) for v in up)
                or not all(math.isfinite(v) for v in up) or math.hypot(*up) < 1e-9):
            fail("up", "a non-zero vector of three numbers (world coordinates)", up)
        up = tuple(float(v) for v in up)
    cameras = data.get("cameras", {})
    if not isinstance(cameras, dict) or not all(isinstance(v, dict) for v in cameras.values()):
        fail("cameras", 'an object {"NAME": {"role": "stereo"|"texture"}}', cameras)
    roles = {name: str(info.get("role", "")) for name, info in cameras.items()}
    pairs = data.get("pairs", [])
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        fail("pairs", 'a list of camera-name pairs [["1A", "1B"], ...]', pairs)
    frames_data = data.get("frames")
    if not isinstance(frames_data, list) or not frames_data:
        fail("frames", "a non-empty list of frames", frames_data)

    root = path.parent
    frames = []
    for i, entry in enumerate(frames_data):
        where = f"frames[{i}]"
        if not isinstance(entry, dict):
            fail(where, "an object with name and workspace", entry)
        name = entry.get("name")
        if not isinstance(name, str) or not name:
            fail(f"{where}.name", "a non-empty string", name)

        def relative(key: str, required: bool, folder: bool) -> Path | None:
            value = entry.get(key)
            if value is None and not required:
                return None
            if not isinstance(value, str) or not value or Path(value).is_absolute():
                fail(f"{where}.{key}", "a path relative to manifest.json" + ("" if required else " or null"), value)
            target = root / value
            if not (target.is_dir() if folder else target.is_file()):
                fail(f"{where}.{key}", f"an existing {'folder' if folder else 'file'} ({target} does not exist)", value)
            return target

        frames.append(ManifestFrame(name=name, workspace=relative("workspace", True, True),
                                    fused=relative("fused", False, False), mesh=relative("mesh", False, False),
                                    report=relative("report", False, False)))
    names = [f.name for f in frames]
    if len(set(names)) != len(names):
        fail("frames", "unique frame names", names)
    return Manifest(path=path, units=units, up=up, roles=roles, pairs=[tuple(p) for p in pairs], frames=frames)
