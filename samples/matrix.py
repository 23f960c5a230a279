"""The accuracy matrix: face captures that are not the sample, generated on demand with ground truth,
and every stage's figures against that truth.

Each variant changes what issue 16 names: the subject (``face_hard``: brow ridge, deep-set eyes,
nostrils, lips, ears, chin and neck, hairline), the rig (distance 0.6-1.4 m, pair baseline and
tilt, azimuth spread, focal length, principal-point offsets, corner distortion up to 15 px) and
the speckle (size in camera pixels, contrast, projector falloff, darker skin). Captures are
rendered with the generator's raster renderer (the Cycles shading, without Blender; see
samples/generator/rasterized.py) and cached by their settings. ``scale`` shrinks the images and
the focal length together, so every variant keeps its framing at a fraction of the pixels; the
speckle keeps its size in pixels (so it grows on the skin), else a reduced capture would have
speckle far below a pixel that no matcher can see.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from colmap_bridge import atomic
from samples.generator.generate import SampleSettings, generate

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CACHE = REPO / "build" / "matrix"
BASE_FOCAL_PX = 2600.0  # the sample's, at 1280 px width
REPORT_SPACING_MM = 0.25

# name: (what it tests, settings at full size 1280 x 1024)
VARIANTS: dict[str, tuple[str, dict]] = {
    "sample": ("the sample's subject and rig", {}),
    "issue": ("hard face, 1.05 m, +-34 deg, +-8.5 deg pairs, 10 px corners, offset principal points",
              {"subject": "face_hard", "distance_mm": 1050.0, "focal_px": 3100.0,
               "pair_baseline_mm": 2 * 1050.0 * float(np.tan(np.radians(8.5))), "corner_distortion_px": 10.0,
               "principal_offset_px": (14.0, -10.0), "principal_spread_px": 15.0}),
    "near_wide": ("hard face, 0.6 m, +-40 deg, short lens, 15 px corners",
                  {"subject": "face_hard", "distance_mm": 600.0, "focal_px": 1900.0, "azimuth_deg": 40.0,
                   "texture_azimuth_deg": 24.0, "pair_baseline_mm": 170.0, "corner_distortion_px": 15.0,
                   "principal_offset_px": (-25.0, 18.0)}),
    "far_narrow": ("hard face, 1.4 m, +-28 deg, long lens, pods tilted up 4 deg",
                   {"subject": "face_hard", "distance_mm": 1400.0, "focal_px": 4200.0, "azimuth_deg": 28.0,
                    "texture_azimuth_deg": 16.0, "pair_baseline_mm": 2 * 1400.0 * float(np.tan(np.radians(6.0))),
                    "pair_tilt_deg": 4.0, "corner_distortion_px": 8.0}),
    "dark_skin": ("hard face, darker skin, low-contrast speckle, projector falloff",
                  {"subject": "face_hard", "distance_mm": 900.0, "focal_px": 2900.0, "skin_grey": 0.3,
                   "skin_tone": 0.45, "speckle_contrast": 0.6, "projector_falloff": 2.0, "speckle_px": 1.6}),
    "fine_speckle": ("hard face, +-45 deg, speckle under a pixel, 2 DN noise, 12 px corners",
                     {"subject": "face_hard", "azimuth_deg": 45.0, "texture_azimuth_deg": 28.0, "speckle_px": 0.9,
                      "noise_dn": 2.0, "corner_distortion_px": 12.0, "principal_offset_px": (30.0, -20.0)}),
    "coarse_speckle": ("sample face, 1.0 m, 3 px speckle, pods below the face, 250 mm baseline",
                       {"distance_mm": 1000.0, "focal_px": 3200.0, "speckle_px": 3.0, "pair_tilt_deg": -5.0,
                        "pair_baseline_mm": 250.0}),
}

# issue 16's targets (the table's last column): (figure, "<=" or ">=", value)
TARGETS = {
    "pm_median_mm": ("<=", 0.05), "pm_within_1mm_pct": (">=", 97.0), "pm_over_2mm_pct": ("<=", 0.5),
    "sg_median_mm": ("<=", 0.04), "sg_within_1mm_pct": (">=", 97.0),
    "fused_accuracy_mm": ("<=", 0.04), "fused_completeness_1mm_pct": (">=", 97.0), "fused_f1_05_pct": (">=", 97.0),
    "mesh_accuracy_mm": ("<=", 0.05), "mesh_completeness_1mm_pct": (">=", 97.0),
}


def variant_settings(name: str, scale: float = 1.0) -> SampleSettings:
    """The variant's generator settings with images and focal length scaled by ``scale``."""
    if name not in VARIANTS:
        raise KeyError(f"unknown variant {name!r}, expected one of {', '.join(VARIANTS)}")
    over = dict(VARIANTS[name][1])
    focal = over.pop("focal_px", BASE_FOCAL_PX)
    s = SampleSettings(renderer="raster", image_format="png", markers=0, focal_px=focal, **over)
    if scale == 1.0:
        return s
    return replace(s, width=round(1280 * scale), height=round(1024 * scale), focal_px=focal * scale,
                   speckle_px=s.speckle_camera_px())


def ensure_variant(name: str, scale: float = 1.0, cache: str | Path = DEFAULT_CACHE, *, albedo: str = "vertex") -> Path:
    """The variant's capture folder (images, calibration, ground_truth/), generated once per settings.

    ``albedo="detailed"`` gives its colour cameras the generator's detailed skin (issue 20's texture
    benchmark), its features scaled with the pixels (1 / scale: the same size in pixels)."""
    s = variant_settings(name, scale)
    if albedo != "vertex":
        s = replace(s, albedo=albedo, albedo_detail=1.0 / scale)
    doc = asdict(s)
    if doc["albedo"] == "vertex":  # settings added later, left out at their old behaviour: the cache keys stay
        doc.pop("albedo"), doc.pop("albedo_detail")
    key = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:12]
    out = Path(cache) / f"{name}-{key}"
    if not (out / "sample.json").is_file():
        with atomic.atomic_dir(out) as tmp:
            generate(tmp, s)
    return out


def _pooled_depth(items, tolerance_mm: float = 1.0, outlier_mm: float = 2.0) -> dict:
    """Median |error|, % of truth pixels within tolerance, % of estimates off by more than outlier_mm,
    over all images' pixels together (``items``: (depth, truth with 0 where not scored))."""
    errs, n_gt = [], 0
    for depth, gt in items:
        est = (gt > 0) & (depth > 0)
        errs.append(np.abs(depth[est] - gt[est]))
        n_gt += int((gt > 0).sum())
    err = np.concatenate(errs) if errs else np.zeros(0)
    return {"median_mm": float(np.median(err)) if len(err) else float("nan"),
            "within_pct": 100 * float((err <= tolerance_mm).sum() / max(n_gt, 1)),
            "over_pct": 100 * float((err > outlier_mm).mean()) if len(err) else 0.0, "gt_pixels": n_gt}


def depth_figures(workspace: Path, gt_mesh: Path, matchers: tuple[str, ...]) -> dict:
    """PatchMatch maps over surface another stereo camera sees; seed-and-grow maps over surface the
    image's pair partner sees (all a pair can match)."""
    from colmap_bridge.evaluate.covisibility import covisible
    from colmap_bridge.evaluate.workspace_depth import workspace_ground_truth
    from colmap_bridge.mvs.registry import matcher as registered
    from colmap_bridge.mvs.seedgrow.views import pair_jobs
    from colmap_bridge.workspace import DenseWorkspace

    ws = DenseWorkspace(workspace)
    truth = workspace_ground_truth(ws.path, gt_mesh)
    out = {}
    if "patchmatch" in matchers:
        items = []
        for name, (cam, gt) in truth.items():
            mask = covisible(cam, gt, [truth[o] for o in truth if o != name])
            items.append((ws.read_map(name, registered("patchmatch").map_kind), np.where(mask, gt, 0.0)))
        out["pm"] = _pooled_depth(items)
    if "seedgrow" in matchers:
        items = []
        for job in pair_jobs(ws):
            a, b = ws.image_name(job.frame, job.ref), ws.image_name(job.frame, job.tgt)
            for me, partner in ((a, b), (b, a)):
                path = ws.map_path(me, registered("seedgrow").map_kind)
                if path.is_file():
                    cam, gt = truth[me]
                    mask = covisible(cam, gt, [truth[partner]])
                    items.append((ws.read_map(me, registered("seedgrow").map_kind), np.where(mask, gt, 0.0)))
        out["sg"] = _pooled_depth(items)
    return out


def run_variant(name: str, out: Path, *, scale: float = 1.0, cache: str | Path = DEFAULT_CACHE,
                options=None) -> dict:
    """Generate (or reuse) the variant, reconstruct it with ground truth, and return its figures."""
    from colmap_bridge.pipeline import ReconstructOptions, reconstruct

    capture = ensure_variant(name, scale, cache)
    load_before = os.getloadavg()[0]
    if options is None:  # truth sampled every 0.25 mm (not tolerance / 5): an unbiased, quicker estimate
        from colmap_bridge.report.build import ReportOptions

        options = ReconstructOptions(report=ReportOptions(sample_spacing_mm=REPORT_SPACING_MM))
    result = reconstruct(capture, out, replace(options, gt="auto"))
    frame = result.frames[0]
    report = json.loads(frame.report.read_text())
    gt = report["ground_truth"]
    gt_mesh = capture / "ground_truth" / f"frame_{frame.key}" / "mesh.ply"
    depth = depth_figures(frame.workspace, gt_mesh, tuple(report["matchers"]))
    timings = frame.timings["stages"]
    pipeline_s = sum(t["seconds"] for n, t in timings.items() if n != "report")
    waterfall = gt["waterfall"]
    figures = {
        "pm_median_mm": depth.get("pm", {}).get("median_mm"), "pm_within_1mm_pct": depth.get("pm", {}).get("within_pct"),
        "pm_over_2mm_pct": depth.get("pm", {}).get("over_pct"),
        "sg_median_mm": depth.get("sg", {}).get("median_mm"), "sg_within_1mm_pct": depth.get("sg", {}).get("within_pct"),
        "fused_accuracy_mm": gt["fused"]["accuracy_mm"],
        # the waterfall's cleanup stage: truth within 1 mm of the fused (cleaned) cloud
        "fused_completeness_1mm_pct": waterfall["completeness_pct"]["cleanup"],
        "fused_f1_05_pct": gt["fused"]["f1_pct"],
        "mesh_accuracy_mm": gt["mesh_scores"]["accuracy_mm"], "mesh_completeness_1mm_pct": gt["mesh_scores"]["recall_pct"],
    }
    return {"variant": name, "scale": scale, "capture": str(capture), "figures": figures,
            "seconds_per_frame": pipeline_s, "report_s": timings.get("report", {}).get("seconds"),
            "stage_s": {n: t["seconds"] for n, t in timings.items()},
            "load": [load_before, os.getloadavg()[0]], "waterfall": waterfall,
            "foreground": {n: {k: v for k, v in c.items() if "foreground" in k}
                           for n, c in report["coverage"].items()}}


def margins(figures: dict) -> dict:
    """{figure: signed margin to its target}, positive when the target is met."""
    out = {}
    for key, (op, target) in TARGETS.items():
        value = figures.get(key)
        if value is None or not np.isfinite(value):
            continue
        out[key] = (target - value) if op == "<=" else (value - target)
    return out
