"""Calibration and rig import: the numbers issue 2 names, printed.

    .venv/bin/python benchmarks/bench_calibration.py
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pycolmap

from colmap_bridge import import_rig
from colmap_bridge.calibration import read_tsai
from colmap_bridge.calibration.to_colmap import fit_colmap_camera, image_grid
from colmap_bridge.calibration.tsai import parse_tsai
from colmap_bridge.colmap_model import reprojection_errors
from samples.synthetic import face_rig, synthesize_capture

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clock import Clock, load  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "tsai-willson"


def colmap_vs_exact(cam, fit):
    uv = image_grid(cam.width, cam.height, 1.0)
    xu = cam.pixels_to_normalized(uv)
    back = np.asarray(fit.to_pycolmap(1).img_from_cam(np.hstack([xu, np.ones((len(xu), 1))])))
    return float(np.linalg.norm(back - uv, axis=1).max())


def main() -> None:
    print(f"== {load()} (the machine is shared: times at high load are indicative)")
    print("== Willson's sample data: reprojection of the calibration points (px)")
    for params, points in (("cc_cpcc", "cc_cd"), ("ncc_cpcc", "ncc_cd")):
        p = parse_tsai((DATA / f"{params}.dat").read_text(), DATA / params)
        d = np.loadtxt(DATA / f"{points}.dat")
        e = np.linalg.norm(p.project(d[:, :3]) - d[:, 3:], axis=1)
        print(f"  {params:<9} mean {e.mean():.4f}  max {e.max():.4f}")

    print("== COLMAP camera vs exact calibration, max over every pixel of the full image (px)")
    cams = [(n, read_tsai(DATA / f"{n}.dat")[0].replace(height=480)) for n in ("cc_cpcc", "ncc_cpcc")]
    cams += [(f"rig {c.name} ({k:+.0f} px corners)", c) for k in (5.0, 25.0) for c in face_rig(corner_distortion_px=k)[:2]]
    for name, cam in cams:
        t = time.perf_counter()
        fit = fit_colmap_camera(cam)
        dt = time.perf_counter() - t
        print(f"  {name:<28} {fit.model:<12} fit {fit.max_residual_px:.2e}  pycolmap {colmap_vs_exact(cam, fit):.2e}  ({dt * 1000:.0f} ms, load {os.getloadavg()[0]:.1f})")

    print("== import-rig on a synthetic 1280x1024 six-camera face rig")
    with tempfile.TemporaryDirectory() as tmp:
        with Clock() as synthesis:
            cap = synthesize_capture(Path(tmp) / "cap")
        with Clock() as importing:
            result = import_rig(cap, Path(tmp) / "ws")
        rec = pycolmap.Reconstruction(str(Path(tmp) / "ws" / "distorted" / "sparse"))
        worst = 0.0
        for image in rec.images.values():
            cam = result.capture.rig.camera(Path(image.name).stem.split("_")[1])
            m = image.cam_from_world().matrix()
            worst = max(worst, np.abs(m[:, :3] - cam.rotation).max(), np.abs(m[:, 3] - cam.translation).max())
        e = reprojection_errors(rec)
        print(f"  synthesize {synthesis}; import {importing}; {rec.num_points3D()} sparse points, "
              f"reprojection median {np.median(e):.3f} px; max pose deviation from calibration {worst:.1e}")


if __name__ == "__main__":
    main()
