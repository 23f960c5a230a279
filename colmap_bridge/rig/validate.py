"""The rig report a user reads before trusting a capture."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum

import numpy as np

from ..calibration.rotation import check_rotation
from ..calibration.to_colmap import DEFAULT_TOLERANCE_PX, fit_colmap_camera, image_grid
from .model import Rig, Role
from .pairs import VERTICAL_SHARE, baseline_mm, convergence_deg, convergence_point, sees, vertical_share, volume_samples

MIN_PAIR_OVERLAP = 0.5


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
        lines.append(f"{'camera':<10}{'role':<9}{'size':>11}{'fx':>10}{'fy':>10}{'dist@corner':>13}{'model':>13}{'fit px':>10}")
        for c in self.cameras:
            lines.append(f"{c['name']:<10}{c['role']:<9}{c['width']:>5}x{c['height']:<5}{c['fx']:>10.1f}{c['fy']:>10.1f}"
                         f"{c['corner_distortion_px']:>13.2f}{c['colmap_model']:>13}{c['colmap_max_residual_px']:>10.4f}")
        lines.append("")
        if self.pairs:
            lines.append(f"{'pair (top/bottom)':<20}{'baseline mm':>12}{'converge °':>12}{'vertical':>10}{'overlap':>10}")
            for p in self.pairs:
                lines.append(f"{p['top'] + '/' + p['bottom']:<20}{p['baseline_mm']:>12.1f}{p['convergence_deg']:>12.1f}"
                             f"{p['vertical_share']:>10.2f}{p['overlap']:>9.0%} ")
        else:
            lines.append("no vertical stereo pairs")
        wv = self.working_volume
        lines += ["", f"working volume: centre ({', '.join(f'{v:.1f}' for v in wv['centre_mm'])}) mm, radius {wv['radius_mm']:.0f} mm, "
                  f"{wv['seen_by_two_stereo']:.0%} of it seen by at least two stereo cameras", ""]
        for f in self.findings:
            lines.append(f"{f.level.upper():<8} {f.subject}: {f.message}")
        lines.append("rig OK" if self.ok else "rig has ERRORS")
        return "\n".join(lines)


def _corner_distortion_px(cam) -> float:
    corners = image_grid(cam.width, cam.height, max(cam.width, cam.height))
    xu = cam.pixels_to_normalized(corners)
    pinhole = np.stack([xu[:, 0] * cam.fx + cam.cx, xu[:, 1] * cam.fy + cam.cy], axis=1)
    return float(np.linalg.norm(pinhole - corners, axis=1).max())


def validate_rig(rig: Rig, *, working_radius_mm: float | None = None, tolerance_px: float = DEFAULT_TOLERANCE_PX) -> RigReport:
    findings: list[Finding] = []
    cams = []
    for cam in rig.cameras:
        if (reason := check_rotation(cam.rotation)) is not None:
            findings.append(Finding(Level.ERROR, cam.name, f"rotation is {reason}"))
        fit = fit_colmap_camera(cam, tolerance_px=tolerance_px)
        if fit.max_residual_px > tolerance_px:
            findings.append(Finding(Level.WARNING, cam.name, f"best COLMAP model {fit.model} misses the calibration by "
                                    f"{fit.max_residual_px:.4f} px (tolerance {tolerance_px} px)"))
        cams.append({"name": cam.name, "role": rig.roles[cam.name].value, "width": cam.width, "height": cam.height,
                     "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "centre_mm": cam.center.tolist(),
                     "distortion": cam.distortion.kind, "corner_distortion_px": _corner_distortion_px(cam),
                     "colmap_model": fit.model, "colmap_max_residual_px": fit.max_residual_px,
                     "source": str(cam.source) if cam.source else None})

    stereo = rig.stereo_cameras
    if len(stereo) < 2:
        findings.append(Finding(Level.ERROR, "rig", f"needs at least two stereo cameras, has {len(stereo)}"))
    looking = stereo if len(stereo) >= 2 else rig.cameras
    centre = convergence_point(looking) if len(looking) >= 2 else looking[0].center + 500 * looking[0].viewing_direction
    distances = [np.linalg.norm(c.center - centre) for c in rig.cameras]
    radius = working_radius_mm or 0.12 * float(np.median(distances))
    samples = volume_samples(centre, radius)
    seen = {c.name: sees(c, samples) for c in rig.cameras}
    for cam in rig.cameras:
        if not sees(cam, centre[None])[0]:
            findings.append(Finding(Level.ERROR, cam.name, "does not see the working volume's centre "
                                    f"({', '.join(f'{v:.0f}' for v in centre)}) mm: wrong pose or pointing away"))
        elif seen[cam.name].mean() < 0.5:
            findings.append(Finding(Level.WARNING, cam.name, f"sees only {seen[cam.name].mean():.0%} of the working volume"))
    counts = sum(seen[c.name].astype(int) for c in stereo) if stereo else np.zeros(len(samples), int)
    seen_two = float(np.mean(counts >= 2))

    pairs = []
    paired = set()
    for pair in rig.pairs:
        a, b = rig.camera(pair.top), rig.camera(pair.bottom)
        paired.update((a.name, b.name))
        either = seen[a.name] | seen[b.name]
        overlap = float((seen[a.name] & seen[b.name]).sum() / max(either.sum(), 1))
        share = vertical_share(a, b)
        pairs.append({"top": a.name, "bottom": b.name, "baseline_mm": baseline_mm(a, b),
                      "convergence_deg": convergence_deg(a, b), "vertical_share": share, "overlap": overlap})
        for name in (a.name, b.name):
            if rig.roles[name] is not Role.STEREO:
                findings.append(Finding(Level.ERROR, f"{a.name}/{b.name}", f"pair member {name} is a {rig.roles[name]} camera"))
        if share < VERTICAL_SHARE:
            findings.append(Finding(Level.WARNING, f"{a.name}/{b.name}", f"baseline is not vertical in the images "
                                    f"(only {share:.0%} along image y); seed-and-grow expects vertical pairs"))
        if overlap < MIN_PAIR_OVERLAP:
            findings.append(Finding(Level.WARNING, f"{a.name}/{b.name}", f"fields of view share only {overlap:.0%} of the working volume"))
    for cam in stereo:
        if cam.name not in paired:
            findings.append(Finding(Level.INFO, cam.name, "stereo camera in no vertical pair (used by PatchMatch only)"))
    return RigReport(cameras=cams, pairs=pairs, findings=findings,
                     working_volume={"centre_mm": centre.tolist(), "radius_mm": radius, "seen_by_two_stereo": seen_two})
