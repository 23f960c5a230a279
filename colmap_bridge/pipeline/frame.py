"""One frame's stages: capture images -> workspace -> depth maps -> fused cloud -> mesh -> report.

Each frame has its own COLMAP workspace, so frames are independent units of work (a cluster
can schedule them separately); nothing here reads another frame's files.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import atomic
from ..cancel import CancelToken
from ..colmap_model.importer import ImportOptions, import_rig
from ..colmap_model.maps import map_path
from ..colmap_model.workspace import read_stereo_config
from ..fusion import SEEDGROW, clean_cloud, fuse, read_fused, write_fused
from ..fusion.sources import MAP_KIND
from ..fusion.views import workspace_views
from ..meshing.mesh import mesh_cloud
from ..mvs.patchmatch import patch_match
from ..report.build import build_report
from ..rig.capture import Capture, CaptureFrame, CaptureOptions
from . import matchers as matcher_stage
from .options import ReconstructOptions
from .stages import StageRunner


@dataclass
class FrameResult:
    key: str
    folder: Path
    workspace: Path
    fused: Path
    mesh: Path
    report: Path
    quality: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def frame_folder(key: str) -> str:
    return f"frame_{key}"


def _stereo_names(workspace: Path) -> list[str]:
    return [ln.strip() for ln in (workspace / "stereo" / "fusion.cfg").read_text().splitlines() if ln.strip()]


def _maps(workspace: Path, names: list[str], matcher: str, *, confidence: bool = False) -> list[Path]:
    kind = MAP_KIND[matcher]
    what = ("depth", "normal") + (("confidence",) if confidence else ())
    return [map_path(workspace, n, kind, w) for n in names for w in what]


def run_frame(capture: Capture, frame: CaptureFrame, out: Path, options: ReconstructOptions, matchers: tuple[str, ...],
              *, gt_mesh: Path | None, up: np.ndarray, cancel: CancelToken, progress: bool, log) -> FrameResult:
    from tqdm import tqdm

    folder = out / frame_folder(frame.key)
    ws = folder / "workspace"
    runner = StageRunner(folder, force=options.force if isinstance(options.force, bool) else set(options.force),
                         cancel=cancel, log=lambda msg: log(f"frame {frame.key}: {msg}"))
    stages = ["import"] + [m for m in matchers] + ["fusion", "cleanup", "mesh", "report"]
    bar = tqdm(total=len(stages), desc=f"frame {frame.key}", unit="stage", disable=not progress, leave=True)

    def step(name):
        bar.set_postfix_str(name)

    def done():
        bar.update(1)

    try:
        # --- import: calibrated rig + this frame's images -> COLMAP workspace with sparse points
        step("import")
        import_options = ImportOptions(capture=CaptureOptions(reader=options.reader, frames=(frame.key,)),
                                       sparse=options.sparse, working_radius_mm=options.working_radius_mm,
                                       allow_invalid_rig=options.allow_invalid_rig)
        runner.run("import", lambda resume: _import(capture, ws, import_options, cancel),
                   inputs=list(capture.calibration_files) + list(frame.images.values()),
                   params={"reader": asdict(options.reader), "sparse": asdict(options.sparse),
                           "working_radius_mm": options.working_radius_mm, "allow_invalid_rig": options.allow_invalid_rig},
                   outputs=[ws / "images", ws / "sparse", ws / "stereo" / "patch-match.cfg", ws / "stereo" / "fusion.cfg",
                            ws / "workspace.json"])
        done()
        ws_inputs = [ws / "images", ws / "sparse", ws / "stereo" / "patch-match.cfg"]
        stereo = _stereo_names(ws)

        # --- dense matching, one stage per matcher
        if "patchmatch" in matchers:
            step("patchmatch")
            refs = list(read_stereo_config(ws))
            runner.run("patchmatch", lambda resume: _patchmatch(ws, options, resume, cancel, progress),
                       inputs=ws_inputs, params=asdict(options.patchmatch), outputs=_maps(ws, refs, "patchmatch"))
            done()
        if SEEDGROW in matchers:
            step("seedgrow")
            sg_options = matcher_stage.seedgrow_options(options.seedgrow, options.max_image_size)
            runner.run("seedgrow", lambda resume: matcher_stage.run_seedgrow(ws, sg_options, progress=progress,
                                                                             cancel=cancel),
                       inputs=ws_inputs, params=matcher_stage.options_dict(sg_options),
                       outputs=lambda: sorted((ws / "stereo").rglob("*.seedgrow.bin")) + sorted(
                           (ws / "stereo" / "seedgrow").glob("*.ply")))
            done()

        # --- fusion of every matcher's maps in one stereo_fusion call, then cleanup
        step("fusion")
        raw = ws / "fused.ply"
        # confidence maps are optional (seed-and-grow without them counts every pixel as sure)
        map_inputs = [p for m in matchers for p in _maps(ws, stereo, m, confidence=m == SEEDGROW)
                      if p.is_file() or "confidence" not in p.parent.name]
        runner.run("fusion", lambda resume: _fusion(ws, raw, matchers, options, cancel),
                   inputs=[ws / "images", ws / "sparse", ws / "stereo" / "fusion.cfg"] + map_inputs,
                   params={"matchers": list(matchers), "fusion": asdict(options.fusion)},
                   outputs=[raw, Path(f"{raw}.vis")])
        done()
        step("cleanup")
        fused = folder / "fused.ply"
        runner.run("cleanup", lambda resume: _cleanup(ws, raw, fused, options),
                   inputs=[raw, Path(f"{raw}.vis"), ws / "sparse"], params=asdict(options.cleanup),
                   outputs=[fused, Path(f"{fused}.vis")])
        done()

        # --- meshing
        step("mesh")
        mesh = folder / "mesh.ply"
        runner.run("mesh", lambda resume: _mesh(ws, fused, mesh, options),
                   inputs=[fused, ws / "sparse"], params=asdict(options.meshing), outputs=[mesh])
        done()

        # --- report
        step("report")
        stats = {r.name: r.stats for r in runner.results}
        report_inputs = [fused, Path(f"{fused}.vis"), mesh, ws / "sparse"] + map_inputs + ([gt_mesh] if gt_mesh else [])
        runner.run("report", lambda resume: _report(folder, ws, matchers, stats, up, gt_mesh, options, frame.key),
                   inputs=report_inputs, params={"report": asdict(options.report), "gt": str(gt_mesh) if gt_mesh else None,
                                                 "up": [float(u) for u in up]},
                   outputs=[folder / "report.json", folder / "report.html"])
        done()
    finally:
        bar.close()
    report = json.loads((folder / "report.json").read_text())
    timings = {r.name: {"seconds": round(r.seconds, 3), "ran": r.ran} for r in runner.results}
    timings_doc = {"stages": timings, "total_s": round(sum(t["seconds"] for t in timings.values()), 3),
                   "recorded_s": {r.name: round((runner.read_record(r.name) or {}).get("seconds", 0.0), 3)
                                  for r in runner.results}}
    atomic.write_text(folder / "timings.json", json.dumps(timings_doc, indent=2) + "\n")
    atomic.write_text(folder / "params.json", json.dumps({"frame": frame.key, "matchers": list(matchers),
                                                          "gt": str(gt_mesh) if gt_mesh else None,
                                                          "options": options.to_dict()}, indent=2, default=str) + "\n")
    return FrameResult(frame.key, folder, ws, fused, mesh, folder / "report.json", report.get("quality", {}), timings_doc)


def _import(capture: Capture, ws: Path, import_options: ImportOptions, cancel: CancelToken) -> dict:
    result = import_rig(capture.root, ws, import_options, cancel=cancel)
    return {"sparse_points": result.num_points3D, "median_reprojection_px": result.median_reprojection_px}


def _patchmatch(ws: Path, options: ReconstructOptions, resume: bool, cancel: CancelToken, progress: bool) -> dict:
    from tqdm import tqdm

    refs = list(read_stereo_config(ws))
    passes = 2 if options.patchmatch.geom_consistency else 1
    with tqdm(total=len(refs) * passes, desc="  patchmatch", unit="map", disable=not progress, leave=False) as bar:
        timings = patch_match(ws, options.patchmatch, force=not resume, cancel=cancel,
                              on_image=lambda kind, name: (bar.set_postfix_str(f"{kind} {Path(name).stem}"), bar.update(1)))
    return {"images": {t.name: {"photometric_s": t.photometric_s, "geometric_s": t.geometric_s,
                                "valid_pixels": t.valid_pixels} for t in timings}}


def _fusion(ws: Path, raw: Path, matchers: tuple[str, ...], options: ReconstructOptions, cancel: CancelToken) -> dict:
    cloud, stats = fuse(ws, matchers, options.fusion, cancel=cancel)
    write_fused(raw, cloud)
    return stats


def _cleanup(ws: Path, raw: Path, fused: Path, options: ReconstructOptions) -> dict:
    centres = np.array([v.centre for v in workspace_views(ws)])
    cloud, stats = clean_cloud(read_fused(raw), centres, options.cleanup)
    write_fused(fused, cloud)
    return stats


def _mesh(ws: Path, fused: Path, mesh: Path, options: ReconstructOptions) -> dict:
    stereo = set(_stereo_names(ws))
    views = [v for v in workspace_views(ws) if v.name in stereo]
    return mesh_cloud(fused, mesh, views, options.meshing)


def _report(folder: Path, ws: Path, matchers, stats: dict, up, gt_mesh, options: ReconstructOptions, key: str) -> dict:
    t0 = time.perf_counter()
    report = build_report(folder, ws, workspace_views(ws), matchers, stats, up, gt_mesh=gt_mesh, options=options.report,
                          title=f"frame {key}")
    return {"quality": report["quality"], "seconds": time.perf_counter() - t0}
