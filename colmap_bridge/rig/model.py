"""A rig: calibrated cameras, what each is for, and which form stereo pairs."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from ..calibration.camera import CalibratedCamera
from ..errors import RigError


class Role(StrEnum):
    STEREO = "stereo"  # grey cameras seeing the projected speckle; used for matching
    TEXTURE = "texture"  # colour cameras; used for texturing only

    @classmethod
    def parse(cls, text: str, *, file=None, field: str = "role") -> "Role":
        try:
            return cls(text.lower())
        except ValueError:
            raise RigError(f"unknown role {text!r}, expected one of {', '.join(r.value for r in cls)}", file=file, field=field) from None


@dataclass(frozen=True)
class StereoPair:
    """Two cameras matched as a pair, in any orientation. The reference is the camera whose partner lies
    towards its image's +x or +y (left of a horizontal pair, top of a vertical one); seed-and-grow
    matches the reference against the source."""

    reference: str
    source: str


@dataclass(kw_only=True)
class Rig:
    cameras: list[CalibratedCamera]
    roles: dict[str, Role]
    pairs: list[StereoPair] = field(default_factory=list)

    def __post_init__(self):
        names = [c.name for c in self.cameras]
        for cam in self.cameras:
            if cam.name not in self.roles:
                raise RigError("camera has no role", field=f"{cam.name}.role")
        for pair in self.pairs:
            for name in (pair.reference, pair.source):
                if name not in names:
                    raise RigError(f"pair names camera {name!r}, which the rig does not have", field="pairs")

    def camera(self, name: str) -> CalibratedCamera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def with_role(self, role: Role) -> list[CalibratedCamera]:
        return [c for c in self.cameras if self.roles[c.name] is role]

    @property
    def stereo_cameras(self) -> list[CalibratedCamera]:
        return self.with_role(Role.STEREO)

    @property
    def texture_cameras(self) -> list[CalibratedCamera]:
        return self.with_role(Role.TEXTURE)
