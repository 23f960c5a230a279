"""The rig report a user reads before trusting a capture."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum

import numpy as np

from ..calibration.rotation import check_rotation
from ..calibration.to_colmap import DEFAULT_TOLERANCE_PX, fit_colmap_camera, image_grid
from .model import Rig, Role
from .pairs import MIN_BASELINE_RATIO, baseline_mm, convergence_deg, pair_geometry, pair_problems
from .volume import WorkingVolume, ball_volume, frustum_volume, visibility

MIN_VOLUME_SHARE = 0.5  # a camera seeing less of the working volume is worth a warning
# neighbouring cameras closer than this (mm) are a unit mistake: no two camera bodies fit in 5 mm
METRES_AS_MM_BASELINE = 5.0


class Level(StrEnum):
    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass
class Finding:
    level: Level
    subject: str
    message: str


@dataclass
class RigReport:
    cameras: list[dict]
    pairs: list[dict]
    working_volume: dict
    findings: list[Finding] = field(default_factory=list)
    volume: WorkingVolume | None = field(default=None, repr=False)  # the samples behind working_volume

    @property
    def ok(self) -> bool:
        return not any(f.level is Level.ERROR for f in self.findings)

    def to_dict(self) -> dict:
        return {"ok": self.ok, "cameras": self.cameras, "pairs": self.pairs, "working_volume": self.working_volume,
                "findings": [asdict(f) for f in self.findings]}

    def format_text(self) -> str:
        lines = [f"Rig: {len(self.cameras)} cameras "
                 f"({sum(c['role'] == 'stereo' for c in self.cameras)} stereo, "
                 f"{sum(c['role'] == 'texture' for c in self.cameras)} texture)", ""]
        rows = [[c["name"], c["role"], f"{c['width']}x{c['height']}", f"{c['fx']:.1f}", f"{c['fy']:.1f}",
                 f"{c['corner_distortion_px']:.2f}", c["colmap_model"], f"{c['colmap_max_residual_px']:.4f}",
                 f"{c['sees_volume']:.0%}"] for c in self.cameras]
        lines += _table(["camera", "role", "size", "fx", "fy", "dist@corner", "model", "fit px", "sees vol"], rows)
        lines.append("")
        if self.pairs:
            rows = [[p["reference"] + "/" + p["source"], p["orientation"], f"{p['baseline_mm']:.1f}",
                     f"{p['baseline_depth_ratio']:.3f}", f"{p['convergence_deg']:.1f}", f"{p['overlap']:.0%}"]
                    for p in self.pairs]
            lines += _table(["pair (reference/source)", "orientation", "baseline mm", "base/depth", "converge °", "overlap"], rows)
        else:
            lines.append("no stereo pairs")
        wv = self.working_volume
        if wv:
            lo, hi = wv["box_mm"]
            lines += ["", f"working volume ({wv['source']}): centre ({', '.join(f'{v:.1f}' for v in wv['centre_mm'])}) mm, "
                      f"box ({', '.join(f'{v:.0f}' for v in lo)}) .. ({', '.join(f'{v:.0f}' for v in hi)}) mm, "
                      f"{wv['seen_by_two_stereo']:.0%} of it seen by at least two stereo cameras"]
        lines.append("")
        for f in self.findings:
            lines.append(f"{f.level.upper():<8} {f.subject}: {f.message}")
        lines.append("rig OK" if self.ok else "rig has ERRORS")
        return "\n".join(lines)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Columns as wide as their longest entry plus two spaces, so long names never run into the next column;
    the first column left-aligned, numbers right-aligned."""
    widths = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    def line(r):
        return "  ".join(str(v).ljust(w) if i == 0 else str(v).rjust(w) for i, (v, w) in enumerate(zip(r, widths))).rstrip()
    return [line(header)] + [line(r) for r in rows]


def _corner_distortion_px(cam) -> float:
    corners = image_grid(cam.width, cam.height, max(cam.width, cam.height))
    xu = cam.pixels_to_normalized(corners)
    pinhole = np.stack([xu[:, 0] * cam.fx + cam.cx, xu[:, 1] * cam.fy + cam.cy], axis=1)
    return float(np.linalg.norm(pinhole - corners, axis=1).max())


def validate_rig(rig: Rig, *, working_radius_mm: float | None = None, tolerance_px: float = DEFAULT_TOLERANCE_PX,
                 volume: WorkingVolume | None = None) -> RigReport:
    """The rig report. ``volume``: the working volume when known (a user box); else from the stereo cameras'
    frusta (rig/volume.py), cut to a ball of ``working_radius_mm`` around its centre when that is given."""
    findings: list[Finding] = []
    stereo = rig.stereo_cameras
    if len(stereo) < 2:
        findings.append(Finding(Level.ERROR, "rig", f"needs at least two stereo cameras, has {len(stereo)}"))
    looking = stereo if len(stereo) >= 2 else rig.cameras
    if volume is None:
        volume = frustum_volume(looking)
        if volume is not None and working_radius_mm:
            volume = ball_volume(volume, working_radius_mm)
    if volume is None and len(looking) >= 2:
        findings.append(Finding(Level.ERROR, "rig", "no point of space is seen by two cameras: their views do not overlap "
                                "(wrong poses, or cameras pointing away from each other)"))
    seen = dict(zip(rig.names, visibility(rig.cameras, volume.samples))) if volume is not None else {}

    cams = []
    for cam in rig.cameras:
        if (reason := check_rotation(cam.rotation)) is not None:
            findings.append(Finding(Level.ERROR, cam.name, f"rotation is {reason}"))
        fit = fit_colmap_camera(cam, tolerance_px=tolerance_px)
        if fit.max_residual_px > tolerance_px:
            findings.append(Finding(Level.WARNING, cam.name, f"best COLMAP model {fit.model} misses the calibration by "
                                    f"{fit.max_residual_px:.4f} px (tolerance {tolerance_px} px)"))
        share = float(seen[cam.name].mean()) if seen else 0.0
        if volume is not None and share == 0:
            findings.append(Finding(Level.ERROR, cam.name, "does not see the working volume, nothing of it "
                                    f"(centre ({', '.join(f'{v:.0f}' for v in volume.centre)}) mm): wrong pose or pointing away"))
        elif volume is not None and share < MIN_VOLUME_SHARE:
            findings.append(Finding(Level.WARNING, cam.name, f"sees only {share:.0%} of the working volume"))
        cams.append({"name": cam.name, "role": rig.roles[cam.name].value, "width": cam.width, "height": cam.height,
                     "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "centre_mm": cam.center.tolist(),
                     "distortion": cam.distortion.kind, "corner_distortion_px": _corner_distortion_px(cam),
                     "colmap_model": fit.model, "colmap_max_residual_px": fit.max_residual_px, "sees_volume": share,
                     "source": str(cam.source) if cam.source else None})
    findings += _unit_findings(rig)
    findings += _duplicate_findings(stereo)

    pairs = []
    paired = set()
    for pair in rig.pairs:
        a, b = rig.camera(pair.reference), rig.camera(pair.source)
        label = f"{a.name}/{b.name}"
        paired.update((a.name, b.name))
        geometry = pair_geometry(a, b, volume, seen)
        pairs.append({"reference": a.name, "source": b.name, **geometry})
        for name in (a.name, b.name):
            if rig.roles[name] is not Role.STEREO:
                findings.append(Finding(Level.ERROR, label, f"pair member {name} is a {rig.roles[name]} camera"))
        problems = pair_problems(geometry)
        if not np.isfinite(geometry["baseline_depth_ratio"]) or geometry["baseline_depth_ratio"] < MIN_BASELINE_RATIO:
            # no depth can come from such a pair; matching it would divide by a zero baseline
            findings += [Finding(Level.ERROR, label, p) for p in problems[:1]]
            problems = problems[1:]
        findings += [Finding(Level.WARNING, label, p) for p in problems]
        if 0 < geometry["baseline_mm"] < METRES_AS_MM_BASELINE:
            findings.append(Finding(Level.WARNING, label, f"baseline {geometry['baseline_mm']:.3f} mm: lengths in metres "
                                    "read as millimetres? (K/R/t files: --krt-unit)"))
    for cam in stereo:
        if cam.name not in paired:
            findings.append(Finding(Level.INFO, cam.name, "stereo camera in no pair (used by PatchMatch only)"))
    counts = sum(seen[c.name].astype(int) for c in stereo) if (stereo and seen) else np.zeros(1, int)
    wv = volume.to_dict() if volume is not None else {}
    if wv:
        wv["seen_by_two_stereo"] = float(np.mean(counts >= 2))
    return RigReport(cameras=cams, pairs=pairs, findings=findings, working_volume=wv, volume=volume)


def _unit_findings(rig: Rig) -> list[Finding]:
    """Camera bodies are centimetres wide at least: centres a few millimetres apart are lengths in metres."""
    centres = np.stack([c.center for c in rig.cameras])
    if len(centres) < 2:
        return []
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    np.fill_diagonal(dist, np.inf)
    nearest = dist.min(axis=1)
    nearest = nearest[nearest > 0]
    if nearest.size and float(np.median(nearest)) < METRES_AS_MM_BASELINE:
        return [Finding(Level.WARNING, "rig", f"neighbouring cameras sit only {float(np.median(nearest)):.3f} mm apart "
                        "(median): are the calibration's lengths metres read as millimetres? (K/R/t files: --krt-unit)")]
    return []


def _duplicate_findings(stereo) -> list[Finding]:
    """Two stereo cameras in one place (a ring's view repeated, rotated): no pair can be made of them."""
    out = []
    for i, a in enumerate(stereo):
        for b in stereo[i + 1:]:
            d = baseline_mm(a, b)
            scale = max(np.linalg.norm(a.center), np.linalg.norm(b.center), 1.0)
            if d <= 1e-4 * scale:
                out.append(Finding(Level.WARNING, f"{a.name}/{b.name}", f"the two cameras sit in one place ({d:.1f} mm "
                                   f"apart, optical axes {convergence_deg(a, b):.0f}° apart): no depth between them"))
    return out
