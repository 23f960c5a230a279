"""Everything ``reconstruct`` can be told, in one frozen object (written to each frame's params.json)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ..calibration.options import ReaderOptions
from ..colmap_model.depth_ranges import check_range_and_box
from ..colmap_model.sparse import SparseOptions
from ..errors import OptionsError
from ..fusion.cleanup import CleanupOptions
from ..fusion.fuse import FusionOptions
from ..meshing.mesh import MeshingOptions
from ..mvs.patchmatch import PatchMatchOptions
from ..mvs.registry import MATCHER_NAMES, parse_matchers
from ..mvs.registry import matcher as registered
from ..mvs.seedgrow import SeedGrowOptions
from ..report.build import ReportOptions
from ..rig.capture_check import MissingPolicy
from ..validation import check_fields, image_size, positive, require

STAGES = ("import",) + MATCHER_NAMES + ("fusion", "cleanup", "mesh", "report")


@dataclass(frozen=True, kw_only=True)
class ReconstructOptions:
    frames: tuple[str, ...] | None = None  # frame keys; None = all
    # None = auto: PatchMatch on every stereo image, seed-and-grow on the pairs (pipeline/matchers.py)
    matchers: tuple[str, ...] | None = None
    # downscale images to this for matching and fusion (the fast preset); None = full resolution
    max_image_size: int | None = None
    reader: ReaderOptions = field(default_factory=ReaderOptions)
    missing: MissingPolicy = MissingPolicy.FAIL  # frames lacking an image of some camera (rig/capture_check.py)
    sparse: SparseOptions = field(default_factory=SparseOptions)
    working_radius_mm: float | None = None
    # every image's depth range (near, far) mm; None: its sparse points, or the working volume where they are few
    depth_range: tuple[float, ...] | None = None
    # the working volume as a world box (xmin, ymin, zmin, xmax, ymax, zmax) mm; None: the cameras' frusta
    bbox: tuple[float, ...] | None = None
    allow_invalid_rig: bool = False
    # one field per matcher, named as the registry names it
    patchmatch: PatchMatchOptions = field(default_factory=PatchMatchOptions)
    seedgrow: SeedGrowOptions = field(default_factory=SeedGrowOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)
    cleanup: CleanupOptions = field(default_factory=CleanupOptions)
    meshing: MeshingOptions = field(default_factory=MeshingOptions)
    report: ReportOptions = field(default_factory=ReportOptions)
    # a ground-truth mesh for every frame, or a folder holding frame_<key>/mesh.ply; "auto": the
    # capture's own ground_truth/ folder when it has one (samples.generator writes it)
    gt: str | Path | None = "auto"
    force: bool | tuple[str, ...] = False  # True, or names of stages to redo

    def validate(self) -> "ReconstructOptions":
        check_fields(self)
        for name in parse_matchers(self.matchers):
            require(isinstance(self.matcher_options(name), registered(name).options_type), name,
                    registered(name).options_type.__name__, self.matcher_options(name))
        image_size(self)
        positive(self, "working_radius_mm")
        check_range_and_box(self)
        require(self.frames is None or len(self.frames) > 0, "frames", "some frame keys, or None for all", self.frames)
        if not isinstance(self.force, bool):
            unknown = [s for s in self.force if s not in STAGES]
            if unknown:
                raise OptionsError(f"unknown stage {unknown[0]!r}, expected 'all' or some of {', '.join(STAGES)}",
                                   field="force")
        return self

    def matcher_options(self, name: str):
        """The options of matcher ``name``: the field named as the matcher (a new matcher in
        mvs/registry.py gets a field here of its ``options_type``)."""
        return getattr(self, registered(name).name)

    def resolved(self) -> "ReconstructOptions":
        """With the image size handed to every stage that takes one (so all maps share a size)."""
        if self.max_image_size is None:
            return self
        size = self.max_image_size
        return replace(self, patchmatch=replace(self.patchmatch, max_image_size=size),
                       seedgrow=replace(self.seedgrow, max_image_size=size),
                       fusion=replace(self.fusion, max_image_size=size))

    def to_dict(self) -> dict:
        return asdict(self)
