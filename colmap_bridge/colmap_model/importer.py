"""Capture folder -> COLMAP dense workspace with the calibrated poses, in one call."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__, atomic
from ..calibration.to_colmap import DEFAULT_TOLERANCE_PX
from ..cancel import CancelToken
from ..contract.workspace_meta import WorkingVolume, WorkspaceMeta, write_workspace_meta
from ..errors import RigError
from ..progress import Progress, Steps
from ..rig.capture import Capture, CaptureOptions, load_capture
from ..rig.capture_check import check_capture, report_findings
from ..rig.rig_file import write_rig
from ..rig.validate import Level, RigReport, validate_rig
from ..rig.volume import box_volume
from .depth_ranges import check_range_and_box, image_depth_ranges
from .reconstruction import build_reconstruction
from .sparse import SparseOptions, quiet_colmap, reprojection_errors, triangulate_sparse
from .workspace import texture_image_names, undistort_to_workspace
from ..validation import check_fields, positive

STAGES = ("read capture", "validate rig", "build model", "sparse points", "undistort", "write")


@dataclass(frozen=True, kw_only=True)
class ImportOptions:
    capture: CaptureOptions = CaptureOptions()
    sparse: SparseOptions = SparseOptions()
    tolerance_px: float = DEFAULT_TOLERANCE_PX  # largest residual of the COLMAP camera fit against the calibration
    working_radius_mm: float | None = None  # None: from the rig
    allow_invalid_rig: bool = False
    # every image's depth range, mm along its optical axis; None: from its sparse points, or the working volume
    depth_range: tuple[float, ...] | None = None
    # the working volume as a world box (xmin, ymin, zmin, xmax, ymax, zmax) mm; None: from the cameras' frusta
    bbox: tuple[float, ...] | None = None

    def validate(self) -> "ImportOptions":
        check_fields(self)
        positive(self, "tolerance_px", "working_radius_mm")
        check_range_and_box(self)
        return self


@dataclass
class ImportResult:
    workspace: Path
    capture: Capture
    report: RigReport
    num_points3D: int
    median_reprojection_px: float
    summary: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what the capture check converted or left out


def import_rig(capture_dir: str | Path, workspace: str | Path, options: ImportOptions = ImportOptions(), *,
               progress: Progress | None = None, cancel: CancelToken | None = None) -> ImportResult:
    """Read, validate, model, triangulate and undistort a capture into ``workspace``.

    The workspace appears whole or not at all: it is built beside its final place and
    renamed over it at the end. Bad input raises a :class:`~colmap_bridge.errors.BridgeError`
    before anything is written.
    """
    options.validate()
    cancel = cancel or CancelToken()
    steps = Steps(progress, "import-rig", len(STAGES), "stage")

    def stage(name: str) -> None:
        steps.at(STAGES.index(name), name)

    workspace = Path(workspace)
    stage("read capture")
    capture = load_capture(capture_dir, options.capture)
    stage("validate rig")
    # the images before the geometry: a damaged file is the cause of whatever the rest would report
    # (a run has checked every frame already; this frame's images again are cheap beside its import,
    # and put the check in the workspace's own rig report)
    check = check_capture(capture)
    given_volume = box_volume(options.bbox[:3], options.bbox[3:]) if options.bbox is not None else None
    report = validate_rig(capture.rig, working_radius_mm=options.working_radius_mm, tolerance_px=options.tolerance_px,
                          volume=given_volume)
    report.findings[:0] = report_findings(check, capture)
    errors = [f for f in report.findings if f.level is Level.ERROR]
    if errors and not options.allow_invalid_rig:
        raise RigError(f"rig validation failed: {errors[0].subject}: {errors[0].message}"
                       + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""), file=capture.root)
    cancel.check()
    quiet_colmap()
    with atomic.atomic_dir(workspace) as tmp:
        stage("build model")
        rec, ids = build_reconstruction(capture, tolerance_px=options.tolerance_px)
        distorted = tmp / "distorted"
        cancel.check()
        stage("sparse points")
        rec = triangulate_sparse(rec, capture, distorted, options.sparse, cancel=cancel.colmap())
        cancel.check()
        stage("undistort")
        undistort_to_workspace(distorted / "sparse", capture, tmp, cancel=cancel.colmap())
        cancel.check()
        stage("write")
        errs = reprojection_errors(rec)
        median = float(np.median(errs)) if len(errs) else float("nan")
        volume = report.volume
        ranges = image_depth_ranges(capture, rec, volume, options.depth_range)
        if ranges.missing:
            raise RigError(f"image {ranges.missing[0]} has too few sparse points and sees none of the working volume; "
                           "give --depth-range MIN MAX or --bbox", file=capture.root, field="depth range")
        write_rig(tmp / "rig.toml", capture.rig)
        atomic.write_text(tmp / "rig_report.txt", report.format_text() + "\n")
        meta = WorkspaceMeta(
            bridge_version=__version__, units="mm", capture=str(Path(capture_dir).resolve()),
            frames={f.key: {c: capture.image_name(p) for c, p in f.images.items()} for f in capture.frames},
            roles={c: r.value for c, r in capture.rig.roles.items()},
            pairs=[(p.reference, p.source) for p in capture.rig.pairs],
            texture_images=texture_image_names(capture),
            cameras={c: {"camera_id": ids.camera_id[c], "model": f.model, "max_residual_px": f.max_residual_px}
                     for c, f in ids.fits.items()},
            sparse={"num_points3D": rec.num_points3D(), "median_reprojection_px": median},
            rig_report=report.to_dict(), depth_ranges=ranges.ranges,
            working_volume=(WorkingVolume(tuple(float(v) for v in volume.centre), volume.radius_mm)
                            if volume is not None else None))
        write_workspace_meta(tmp, meta)
        summary = meta.to_dict()
        steps.finish()
    return ImportResult(workspace=workspace, capture=capture, report=report, num_points3D=summary["sparse"]["num_points3D"],
                        median_reprojection_px=median, summary=summary, notes=check.notes)
