"""A frame's quality report (seed step 22): ``report.json`` for machines, ``report.html`` for people.

Without ground truth it says what can be said from the data itself: how much of each stereo
image each matcher matched, how many cameras agree on each fused point, how much of the matched
surface the mesh keeps, and whether the mesh is manifold. With a ground-truth mesh it adds the
evaluator's scores and an error picture.
"""
from __future__ import annotations

import base64
import html
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .. import atomic
from ..evaluate.distance import sample_surface, surface_order
from ..evaluate.raster import rasterize
from ..fusion.cloud import read_fused
from ..meshio import read_mesh, read_ply
from ..mvs.registry import matcher as registered
from ..validation import check_fields, positive, at_least
from ..workspace import DenseWorkspace, View, read_grey, resize_grey
from . import pictures
from .waterfall import foreground, foreground_shares, map_points, truth_waterfall


@dataclass(frozen=True, kw_only=True)
class ReportOptions:
    min_stereo_views: int = 2  # ground truth counts where this many stereo cameras see it
    cloud_tolerance_mm: float = 0.5
    mesh_tolerance_mm: float = 1.0
    heatmap_max_mm: float = 0.5
    sample_spacing_mm: float | None = None  # ground-truth sampling; None = tolerance / 5 (the evaluator's)

    def validate(self) -> "ReportOptions":
        check_fields(self)
        at_least(self, 0, "min_stereo_views")
        positive(self, "cloud_tolerance_mm", "mesh_tolerance_mm", "heatmap_max_mm", "sample_spacing_mm")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


def _depth_section(ws: DenseWorkspace, stereo: list[View], matchers: tuple[str, ...]) -> tuple[dict, dict, dict]:
    # the maps each matcher covers (seed-and-grow: the paired cameras only)
    cover = {m: set(registered(m).covers(ws)) for m in matchers}
    maps = {(v.name, m): ws.read_map(v.name, registered(m).map_kind) for v in stereo for m in matchers
            if v.name in cover[m]}
    valid = np.concatenate([d[d > 0] for d in maps.values()] or [np.zeros(1)])
    lo, hi = (np.percentile(valid, [1, 99]) if valid.size > 1 else (0.0, 1.0))
    stats = {f"{n}|{m}": {"valid_pct": 100 * float((d > 0).mean()), "size": [d.shape[1], d.shape[0]]}
             for (n, m), d in maps.items()}
    pics = {f"depth {m} {Path(n).stem}": pictures.depth_picture(d, lo, hi) for (n, m), d in maps.items()}
    return stats, pics, maps


def _coverage(ws: DenseWorkspace, stereo: list[View], maps: dict, matchers, vertices, faces) -> tuple[dict, dict]:
    stats, pics = {}, {}
    for view in stereo:
        # the matchers that cover this image (seed-and-grow covers paired cameras only)
        own = {m: maps[(view.name, m)] > 0 for m in matchers if (view.name, m) in maps}
        if not own:
            continue
        matched = np.logical_or.reduce(list(own.values()))
        h, w = matched.shape
        cam = view.scaled(w, h).calibrated()
        _, ids = rasterize(cam, vertices, faces, pixel_offset=0.0)
        meshed = ids >= 0
        path = ws.image_path(view.name)
        grey = resize_grey(read_grey(path), w, h) if path.is_file() else np.zeros((h, w), np.uint8)
        stats[view.name] = {"matched_pct_of_image": 100 * float(matched.mean()),
                            "meshed_pct_of_matched": 100 * float((meshed & matched).sum() / max(matched.sum(), 1)),
                            "filled_pct_of_matched": 100 * float((meshed & ~matched).sum() / max(matched.sum(), 1))}
        if path.is_file():  # what of the subject's own pixels ends up matched and meshed (no truth needed)
            stats[view.name] |= foreground_shares(foreground(grey), own, meshed)
        pics[f"coverage {Path(view.name).stem}"] = pictures.coverage_picture(grey, matched, meshed)
    return stats, pics


def _triangle_quality(vertices: np.ndarray, faces: np.ndarray) -> dict:
    tri = vertices[faces]
    edges = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    # 1 for an equilateral triangle, towards 0 for slivers
    quality = 4 * np.sqrt(3) * area / np.maximum((edges**2).sum(axis=1), 1e-12)
    return {"area_mm2": float(area.sum()), "edge_mm_median": float(np.median(edges)),
            "triangle_quality_median": float(np.median(quality)), "triangle_quality_p5": float(np.percentile(quality, 5))}


def _waterfall(ws: DenseWorkspace, stereo: list[View], maps: dict, matchers, raw, cloud, mesh_samples, gv, gf,
               views, options: ReportOptions) -> dict:
    """Completeness against the truth after each stage (report/waterfall.py)."""
    stages = {f"matcher {m}": [map_points(v.scaled(maps[(v.name, m)].shape[1], maps[(v.name, m)].shape[0]),
                                          maps[(v.name, m)]) for v in stereo] for m in matchers}
    stages["matchers"] = None  # their union
    if raw is not None:
        stages["fusion"] = raw.xyz
    stages["cleanup"] = cloud.xyz
    stages["mesh"] = mesh_samples
    return truth_waterfall(stages, gv, gf, stereo_views=views, min_stereo_views=options.min_stereo_views,
                           tolerance_mm=options.mesh_tolerance_mm)


def mesh_samples(vertices: np.ndarray, faces: np.ndarray, options: ReportOptions) -> tuple[np.ndarray, np.ndarray]:
    """The mesh sampled as the evaluator samples ground truth ((N, 3) points, (N,) face): what the mesh's
    scores and its waterfall row measure (one draw for both)."""
    return sample_surface(vertices, faces, options.sample_spacing_mm or options.mesh_tolerance_mm / 5, seed=1)


def _ground_truth(gt_mesh: Path, cloud, vertices, faces, options: ReportOptions, frame,
                  waterfall=None, sampled=None) -> tuple[dict, dict]:
    from ..evaluate import MeshDistance, score_points

    gt = read_ply(gt_mesh)
    gv = np.stack([gt["vertex"][k] for k in "xyz"], axis=1).astype(np.float64)
    gf = gt["face"]["vertex_indices"].astype(np.int64)
    visible = gt["face"]["stereo_views"] >= options.min_stereo_views if "stereo_views" in gt["face"] else None
    spacing = options.sample_spacing_mm
    truth = MeshDistance(gv, gf)
    fused, to_gt = score_points(cloud.xyz, gv, gf, tolerance_mm=options.cloud_tolerance_mm, gt_visible_faces=visible,
                                sample_spacing_mm=spacing, return_distances=True, distance=truth)
    samples, on = sampled if sampled is not None else mesh_samples(vertices, faces, options)
    mesh, mesh_d = score_points(samples, gv, gf, tolerance_mm=options.mesh_tolerance_mm, gt_visible_faces=visible,
                                sample_spacing_mm=spacing, return_distances=True, distance=truth,
                                points_order=surface_order(vertices, faces, on))
    cams = cloud.visibility_counts()
    regions = {}
    for label, sel in (("seen_by_1_camera", cams <= 1), ("seen_by_2_cameras", cams == 2), ("seen_by_3+_cameras", cams >= 3)):
        if sel.any():
            regions[label] = {"points": int(sel.sum()), "accuracy_mm": float(np.mean(to_gt[sel])),
                              "within_tolerance_pct": 100 * float(np.mean(to_gt[sel] <= options.cloud_tolerance_mm))}
    out = {"mesh": str(gt_mesh), "fused": fused.to_dict(),
           **({"waterfall": waterfall(gv, gf, gt["face"].get("stereo_views"))} if waterfall else {}),
           "mesh_scores": mesh.to_dict(), "fused_by_support": regions,
           "mesh_accuracy_mm": mesh.accuracy_mm, "mesh_completeness_pct": mesh.recall_pct,
           "mesh_completeness_within_mm": options.mesh_tolerance_mm, "fused_f1_pct": fused.f1_pct,
           "fused_f1_tolerance_mm": options.cloud_tolerance_mm}
    pics = {"mesh error against ground truth (mm)": pictures.front_heatmap(samples, mesh_d, frame, options.heatmap_max_mm)}
    return out, pics


def build_report(frame_dir: Path, workspace: str | Path | DenseWorkspace, matchers: tuple[str, ...], stage_stats: dict,
                 up: np.ndarray, *, gt_mesh: Path | None = None, options: ReportOptions = ReportOptions(),
                 title: str = "", raw_fused: Path | None = None) -> dict:
    """Write ``frame_dir/report.json`` and ``report.html`` (of ``frame_dir``'s fused.ply and mesh.ply and
    the workspace's maps); returns the JSON content. ``raw_fused``: the cloud before cleanup, for the
    ground-truth waterfall."""
    options.validate()
    ws = workspace if isinstance(workspace, DenseWorkspace) else DenseWorkspace(workspace)
    stereo = ws.stereo_views()
    cloud = read_fused(frame_dir / "fused.ply")
    vertices, faces = read_mesh(frame_dir / "mesh.ply")
    depth_stats, pics, maps = _depth_section(ws, stereo, matchers)
    coverage, cov_pics = _coverage(ws, stereo, maps, matchers, vertices, faces)
    pics |= cov_pics
    pics |= pictures.silhouette_pictures(ws, stereo)
    forward = np.mean([v.R[2] for v in stereo], axis=0)
    frame = pictures.front_frame(np.asarray(up, float), forward)
    d, _ = cKDTree(cloud.xyz).query(cloud.xyz, k=9, workers=-1)
    spacing = d[:, 1:].mean(axis=1)
    pics["fused point spacing (mm; dense = blue)"] = pictures.front_heatmap(cloud.xyz, spacing, frame,
                                                                            3 * float(np.median(spacing)))
    cams = cloud.visibility_counts()
    mesh_stats = stage_stats.get("mesh", {})
    report = {
        "format": "colmap-bridge-report", "version": 1, "units": "mm", "title": title, "matchers": list(matchers),
        "depth_maps": depth_stats,
        "fusion": stage_stats.get("fusion", {}), "cleanup": stage_stats.get("cleanup", {}),
        "fused": {"points": len(cloud), "median_spacing_mm": float(np.median(spacing)),
                  "cameras_per_point": {str(k): int(v) for k, v in enumerate(np.bincount(cams)) if v}},
        "mesh": mesh_stats | _triangle_quality(vertices, faces),
        "coverage": coverage,
    }
    if "hull" in stage_stats:
        report["hull"] = stage_stats["hull"]
    meshed = [c["meshed_pct_of_matched"] for c in coverage.values()]
    report["quality"] = {
        "fused_points": len(cloud), "mesh_faces": int(len(faces)),
        "manifold": bool(mesh_stats.get("topology", {}).get("manifold", False)),
        "mesh_parts": mesh_stats.get("topology", {}).get("parts"),
        "meshed_pct_of_matched": float(np.mean(meshed)) if meshed else 0.0,
        "multi_camera_points_pct": 100 * float(np.mean(cams >= 2)) if len(cams) else 0.0,
    }
    fg = [c["meshed_pct_of_foreground"] for c in coverage.values() if "meshed_pct_of_foreground" in c]
    if fg:
        report["quality"]["meshed_pct_of_foreground"] = float(np.mean(fg))
    if gt_mesh is not None:
        raw = read_fused(raw_fused) if raw_fused is not None and Path(raw_fused).is_file() else None
        sampled = mesh_samples(vertices, faces, options)
        waterfall = lambda gv, gf, views: _waterfall(ws, stereo, maps, matchers, raw, cloud, sampled[0],  # noqa: E731
                                                     gv, gf, views, options)
        report["ground_truth"], gt_pics = _ground_truth(Path(gt_mesh), cloud, vertices, faces, options, frame,
                                                        waterfall, sampled)
        pics |= gt_pics
        report["quality"] |= {k: report["ground_truth"][k] for k in ("mesh_accuracy_mm", "mesh_completeness_pct",
                                                                      "mesh_completeness_within_mm", "fused_f1_pct")}
        report["quality"]["completeness_waterfall_pct"] = report["ground_truth"]["waterfall"]["completeness_pct"]
    report["pictures"] = list(pics)
    atomic.write_text(frame_dir / "report.json", json.dumps(report, indent=2) + "\n")
    atomic.write_text(frame_dir / "report.html", render_html(report, pics))
    return report


def _table(d: dict) -> str:
    rows = []
    for k, v in d.items():
        if isinstance(v, dict):
            v = _table(v)
        elif isinstance(v, float):
            v = html.escape(f"{v:.4g}")
        else:
            v = html.escape(str(v))
        rows.append(f"<tr><th>{html.escape(str(k))}</th><td>{v}</td></tr>")
    return "<table>" + "".join(rows) + "</table>"


def render_html(report: dict, pics: dict[str, bytes]) -> str:
    figures = "".join(
        f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'
        f"<figcaption>{html.escape(name)}</figcaption></figure>" for name, data in pics.items())
    sections = "".join(f"<h2>{html.escape(k)}</h2>{_table(v)}" for k, v in report.items() if isinstance(v, dict))
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>colmap-bridge report {html.escape(report.get('title', ''))}</title>
<style>body{{font-family:sans-serif;margin:1em 2em}}table{{border-collapse:collapse;margin:.3em 0}}
th,td{{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top;font-size:90%}}
figure{{display:inline-block;margin:4px}}figcaption{{font-size:80%}}</style></head>
<body><h1>Reconstruction report {html.escape(report.get('title', ''))}</h1>
<p>Matchers: {html.escape(', '.join(report.get('matchers', [])))}. Units: mm.</p>
{_table(report['quality'])}
<h2>Pictures</h2>{figures}
{sections}
</body></html>
"""
