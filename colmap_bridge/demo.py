"""``make demo``: the pipeline as far as it exists, on a synthetic face-rig capture.

Stages that have landed run; the report says which have not yet.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from . import atomic, import_rig
from .synthetic import synthesize_capture


def run(out: Path) -> int:
    out = Path(out)
    capture = out / "capture"
    t0 = time.perf_counter()
    if not (capture / "calib").is_dir():
        print(f"synthesizing a 1280x1024 six-camera face-rig capture in {capture} ...")
        synthesize_capture(capture)
    t1 = time.perf_counter()
    print("importing the rig into a COLMAP workspace ...")
    result = import_rig(capture, out / "workspace")
    t2 = time.perf_counter()
    print(result.report.format_text())
    report = {
        "capture": str(capture), "workspace": str(result.workspace),
        "sparse_points": result.num_points3D, "median_reprojection_px": result.median_reprojection_px,
        "seconds": {"synthesize": round(t1 - t0, 2), "import_rig": round(t2 - t1, 2)},
        "stages_not_yet_built": ["patch-match", "seed-grow", "fusion", "meshing", "blender import", "texture", "export"],
    }
    atomic.write_text(out / "report.json", json.dumps(report, indent=2) + "\n")
    print(f"\nworkspace: {result.workspace}\nreport: {out / 'report.json'}")
    print(f"{result.num_points3D} sparse points, median reprojection {result.median_reprojection_px:.3f} px, "
          f"import {t2 - t1:.1f} s")
    print("not yet built (see the issues): " + ", ".join(report["stages_not_yet_built"]))
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1] if len(sys.argv) > 1 else "build/demo")))
