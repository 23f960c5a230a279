"""The bridge's description of a dense workspace (workspace.json, format "colmap-bridge-workspace",
version 1): which image is which camera in which frame, the cameras' roles and the units.

A COLMAP workspace the bridge did not write has no workspace.json; readers then fall back on the
image names (:mod:`.image_names`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .json_doc import field_error, read_json_object
from .manifest import UNITS

FILE_NAME = "workspace.json"
FORMAT = "colmap-bridge-workspace"
VERSIONS = {1}


@dataclass(frozen=True)
class WorkspaceInfo:
    path: Path
    units: str = "mm"
    frames: dict[str, dict[str, str]] = field(default_factory=dict)  # frame key -> camera -> image name
    roles: dict[str, str] = field(default_factory=dict)  # camera -> "stereo" | "texture"
    pairs: list[tuple[str, str]] = field(default_factory=list)  # vertical stereo pairs (top, bottom)

    @property
    def mm_per_unit(self) -> float:
        return UNITS[self.units]

    def image_names(self) -> dict[str, tuple[str, str]]:
        """Image name (as in the COLMAP model) -> (frame key, camera)."""
        return {image: (frame, camera) for frame, cameras in self.frames.items() for camera, image in cameras.items()}


def read_workspace_info(workspace: str | Path) -> WorkspaceInfo | None:
    """workspace.json of the dense workspace folder ``workspace``; None when there is none.
    Raises ReconstructionError naming the field for a file that is there but wrong."""
    path = Path(workspace) / FILE_NAME
    if not path.is_file():
        return None
    data = read_json_object(path, f"the bridge's {FILE_NAME}")

    def fail(field_name: str, expected: str, got=None):
        raise field_error(path, field_name, expected, got)

    if data.get("format", FORMAT) != FORMAT:
        fail("format", f'"{FORMAT}"', data.get("format"))
    if data.get("version", 1) not in VERSIONS:
        fail("version", " or ".join(map(str, sorted(VERSIONS))), data.get("version"))
    units = data.get("units", "mm")
    if units not in UNITS:
        fail("units", " or ".join(f'"{u}"' for u in UNITS), units)
    frames = data.get("frames", {})
    if not isinstance(frames, dict) or not all(
            isinstance(cameras, dict) and all(isinstance(image, str) for image in cameras.values())
            for cameras in frames.values()):
        fail("frames", 'an object {"FRAME": {"CAMERA": "image name"}}', frames)
    roles = data.get("roles", {})
    if not isinstance(roles, dict) or not all(isinstance(role, str) for role in roles.values()):
        fail("roles", 'an object {"CAMERA": "stereo"|"texture"}', roles)
    pairs = data.get("pairs", [])
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        fail("pairs", 'a list of camera-name pairs [["1A", "1B"], ...]', pairs)
    return WorkspaceInfo(path=path, units=units,
                         frames={str(key): {str(c): image for c, image in cameras.items()} for key, cameras in frames.items()},
                         roles={str(c): role for c, role in roles.items()},
                         pairs=[(str(a), str(b)) for a, b in pairs])
