"""Options of the steps that work on Blender objects (smooth, bake, export, process), free of bpy.

The CLI's arguments and the operators' properties both take their defaults and choices from
these dataclasses, so the two cannot drift apart. The numpy stages keep their options beside
their code: ``io.plan.ImportOptions``, ``geometry.CleanupOptions`` / ``HoleOptions``,
``texturing.TextureOptions``. A value out of range raises :class:`~.errors.UsageError` naming the
field.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .errors import UsageError
from .export.transform import ExportTransform
from .geometry import PRESETS, CleanupOptions, HoleOptions
from .geometry.smoothing import Method
from .texturing import AtlasOptions, BakeOptions, TextureOptions

ATLAS_METHODS = ("smart", "xatlas")  # Blender's Smart UV Project (seconds) | xatlas (tighter charts, minutes)
TEXTURE_FORMATS = ("png", "exr")  # how a bake is packed into the .blend: 8-bit sRGB | linear float
RESOLUTIONS = (16, 16384)  # texture sizes a bake accepts (texels per side)
FORMATS = ("obj", "ply", "glb", "gltf")  # deliverable model formats
FILE_UNITS_MM = {"m": 1000.0, "cm": 10.0, "mm": 1.0}  # millimetres per file unit
UP_AXES = ("Y", "Z", "-Y", "-Z", "X", "-X")  # the file axis the rig's up can become
TEXTURE_FILES = ("png", "exr")  # texture files of a deliverable


def _check(ok: bool, field_name: str, message: str) -> None:
    if not ok:
        raise UsageError(message, field=field_name)


@dataclass(frozen=True, kw_only=True)
class SmoothSettings:
    preset: int = 0  # legacy ftype: 0 light (Taubin), 2 aggressive (bilateral + Taubin)
    method: str | None = None  # overrides the preset's method (None: the preset's)
    iterations: int | None = None  # overrides the preset's iteration count (None: the preset's)

    def __post_init__(self):
        _check(self.preset in PRESETS, "preset", f"{self.preset!r}: expected one of {sorted(PRESETS)}")
        _check(self.method is None or self.method in [m.value for m in Method], "method",
               f"{self.method!r}: expected one of {', '.join(m.value for m in Method)}")
        _check(self.iterations is None or self.iterations >= 1, "iterations", f"{self.iterations}: expected >= 1")


@dataclass(frozen=True, kw_only=True)
class BakeSettings:
    resolution: int = 4096  # texels per side of the square texture
    padding: int = 4  # texels of gutter between charts
    atlas: str = "smart"  # one of ATLAS_METHODS
    texture_format: str = "png"  # one of TEXTURE_FORMATS
    quality: bool = True  # re-render into each camera for the PSNR figures

    def __post_init__(self):
        _check(self.atlas in ATLAS_METHODS, "atlas", f"{self.atlas!r}: expected one of {', '.join(ATLAS_METHODS)}")
        _check(self.texture_format in TEXTURE_FORMATS, "texture_format", f"{self.texture_format!r}: expected png or exr")
        _check(RESOLUTIONS[0] <= self.resolution <= RESOLUTIONS[1], "resolution",
               f"{self.resolution}: expected {RESOLUTIONS[0]}..{RESOLUTIONS[1]} texels")
        _check(self.padding >= 0, "padding", f"{self.padding}: expected >= 0 texels")

    def texture_options(self, capture) -> TextureOptions:
        """The texturing options for a capture (``blender.texture_steps.Capture``)."""
        return TextureOptions(atlas=AtlasOptions(resolution=self.resolution, padding=self.padding),
                              bake=BakeOptions(padding=self.padding), frame=capture.camera_frame, quality=self.quality)


@dataclass(frozen=True, kw_only=True)
class ExportSettings:
    formats: tuple[str, ...] = FORMATS
    units: str = "m"  # file units, one of FILE_UNITS_MM
    up_axis: str = "Y"  # the file axis the world's up becomes, in every file (glTF's convention is Y)
    textures: tuple[str, ...] = TEXTURE_FILES

    def __post_init__(self):
        unknown = set(self.formats) - set(FORMATS)
        _check(not unknown and bool(self.formats), "formats",
               f"{sorted(unknown) or '(none)'}: expected some of {', '.join(FORMATS)}")
        _check(self.units in FILE_UNITS_MM, "units", f"{self.units!r}: expected one of {', '.join(FILE_UNITS_MM)}")
        _check(self.up_axis in UP_AXES, "up_axis", f"{self.up_axis!r}: expected one of {', '.join(UP_AXES)}")

    def transform(self, capture, front: tuple[float, float, float] | None = None) -> ExportTransform:
        """Model (capture units, ``capture.up``) -> file coordinates; ``front``: the direction the
        subject faces in model coordinates (``export.transform.facing_direction``)."""
        return ExportTransform(scale=capture.mm_per_unit / FILE_UNITS_MM[self.units], up=capture.up,
                               up_axis=self.up_axis, front=front)


@dataclass(frozen=True, kw_only=True)
class ProcessOptions:
    """``process``: every frame of a bridge output folder through clean, fill holes, bake, export."""

    frames: tuple[str, ...] | None = None  # frame names; None: every frame (each needs a mesh)
    holes: bool = True  # clean the mesh and fill its holes before baking
    cleanup: CleanupOptions = field(default_factory=CleanupOptions)
    fill: HoleOptions = field(default_factory=HoleOptions)
    bake: BakeSettings = field(default_factory=BakeSettings)
    export: ExportSettings = field(default_factory=ExportSettings)
