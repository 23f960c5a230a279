"""Everything ``reconstruct`` can be told, in one frozen object (written to each frame's params.json)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ..calibration.options import ReaderOptions
from ..colmap_model.sparse import SparseOptions
from ..fusion.cleanup import CleanupOptions
from ..fusion.fuse import FusionOptions
from ..meshing.mesh import MeshingOptions
from ..mvs.patchmatch import PatchMatchOptions
from ..report.build import ReportOptions

STAGES = ("import", "patchmatch", "seedgrow", "fusion", "cleanup", "mesh", "report")


@dataclass(frozen=True, kw_only=True)
class ReconstructOptions:
    frames: tuple[str, ...] | None = None  # frame keys; None = all
    matchers: tuple[str, ...] | None = None  # None = every installed matcher
    # downscale images to this for matching and fusion (the fast preset); -1 = full resolution
    max_image_size: int = -1
    reader: ReaderOptions = field(default_factory=ReaderOptions)
    sparse: SparseOptions = field(default_factory=SparseOptions)
    working_radius_mm: float | None = None
    allow_invalid_rig: bool = False
    patchmatch: PatchMatchOptions = field(default_factory=PatchMatchOptions)
    seedgrow: dict = field(default_factory=dict)  # SeedGrowOptions fields to change
    fusion: FusionOptions = field(default_factory=FusionOptions)
    cleanup: CleanupOptions = field(default_factory=CleanupOptions)
    meshing: MeshingOptions = field(default_factory=MeshingOptions)
    report: ReportOptions = field(default_factory=ReportOptions)
    # a ground-truth mesh for every frame, or a folder holding frame_<key>/mesh.ply; "auto": the
    # capture's own ground_truth/ folder when it has one (samples.generator writes it)
    gt: str | Path | None = "auto"
    force: bool | tuple[str, ...] = False  # True, or names of stages to redo

    def resolved(self) -> "ReconstructOptions":
        """With the image size handed to every stage that takes one."""
        if self.max_image_size <= 0:
            return self
        return replace(self, patchmatch=replace(self.patchmatch, max_image_size=self.max_image_size),
                       fusion=replace(self.fusion, max_image_size=self.max_image_size))

    def to_dict(self) -> dict:
        return asdict(self)
