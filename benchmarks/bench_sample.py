"""The sample capture and the scoring: the numbers issue 3 names, printed (times with CPU time and
the load average: the machine is shared).

    .venv/bin/python benchmarks/bench_sample.py
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from clock import Clock  # noqa: E402

from colmap_bridge.calibration import read_calibration  # noqa: E402
from colmap_bridge.evaluate import sample_surface, score_points  # noqa: E402
from colmap_bridge.exr import read_exr  # noqa: E402
from colmap_bridge.meshio import read_mesh  # noqa: E402
from samples.generator.ground_truth import ensure_ground_truth  # noqa: E402
from samples.generator.markers import detect_markers, match  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        with Clock() as clock:
            gt = ensure_ground_truth(SAMPLE, cache=tmp)
        print(f"== ground truth regenerated from sample.json in {clock}")
        points = np.loadtxt(SAMPLE / "markers" / "markers.txt")
        print("== marker reprojection through the calibration files read back (px): mean / max over all markers")
        for name in ("1A", "1B", "1C", "2A", "2B", "2C"):
            image = cv2.imread(str(SAMPLE / "markers" / f"MARKERS_{name}.png"), cv2.IMREAD_UNCHANGED)
            found = detect_markers(image)
            row = []
            for src in (f"calib/calib_{name}.tka", f"tsai/calib_{name}.cal"):
                cam = read_calibration(SAMPLE / src)[0]
                cam = cam.replace(height=cam.height or image.shape[0])
                e = match(found, cam.project(points)[0])
                row.append(f"{Path(src).suffix} {np.nanmean(e):.4f} / {np.nanmax(e):.4f} ({np.isnan(e).sum()} missed)")
            prefix = "TEXTURE" if name.endswith("C") else "STEREO"
            img = cv2.imread(str(SAMPLE / "frame_000" / f"{prefix}_{name}_000.png"), cv2.IMREAD_GRAYSCALE)
            depth = read_exr(gt / "ground_truth" / "frame_000" / f"depth_{name}.exr")
            iou = ((img > 5) & (depth > 0)).sum() / ((img > 5) | (depth > 0)).sum()
            print(f"  {name}: {'   '.join(row)}   silhouette IoU {iou:.4f}")

        v, f = read_mesh(gt / "ground_truth" / "frame_000" / "mesh.ply")
        print(f"== metrics on the sample's true mesh ({len(f)} triangles)")
        pts, tri = sample_surface(v, f, 0.5, seed=0)
        with Clock() as clock:
            s = score_points(pts, v, f, tolerance_mm=2.5, sample_spacing_mm=0.5, seed=0)
        print(f"  truth vs itself: accuracy {s.accuracy_mm:.2e} mm, completeness {s.completeness_mm:.2e} mm, "
              f"F1 {s.f1_pct:.1f} % ({len(pts)} points, {clock})")
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        s = score_points(pts + 0.1 * n[tri], v, f, tolerance_mm=2.5, sample_spacing_mm=0.5, seed=0)
        print(f"  offset 0.1 mm along the normals: accuracy {s.accuracy_mm:.4f} mm, completeness {s.completeness_mm:.4f} mm")


if __name__ == "__main__":
    main()
