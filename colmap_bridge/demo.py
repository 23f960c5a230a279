"""``make demo``: the pipeline as far as it exists, on the committed sample capture.

Stages that have landed run; the report says which have not yet.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from . import atomic, import_rig
from .meshio import write_ply

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "face_rig"
NOT_YET = ["seed-grow", "fusion", "meshing", "blender import", "texture", "export"]


def run(out: Path) -> int:
    import numpy as np
    import pycolmap

    from .evaluate import EvaluateOptions, evaluate

    sys.path.insert(0, str(REPO))
    from samples.generator.ground_truth import ensure_ground_truth

    out = Path(out)
    t0 = time.perf_counter()
    print(f"sample capture: {SAMPLE}")
    gt = ensure_ground_truth(SAMPLE)
    t1 = time.perf_counter()
    print("importing the rig into a COLMAP workspace ...")
    result = import_rig(SAMPLE, out / "workspace")
    t2 = time.perf_counter()
    print(result.report.format_text())
    rec = pycolmap.Reconstruction(str(out / "workspace" / "sparse"))
    sparse = write_ply(out / "sparse_points.ply", np.array([p.xyz for p in rec.points3D.values()]))
    print("\nsparse points against the ground-truth mesh (all of it, since sparse points cover little):")
    scores = evaluate(sparse, gt_mesh=gt / "ground_truth" / "frame_000" / "mesh.ply",
                      options=EvaluateOptions(tolerance_mm=0.5, min_stereo_views=0),
                      json_path=out / "sparse_scores.json", heatmap_path=out / "sparse_error.png")
    print(scores.format_text())
    t3 = time.perf_counter()
    print("\nPatchMatch (CPU) on the stereo images ...")
    from .mvs.patchmatch import PatchMatchOptions, patch_match

    timings = patch_match(out / "workspace", PatchMatchOptions(), force=True,
                          on_image=lambda kind, name: print(f"  {kind:<11} {name}"))
    t4 = time.perf_counter()
    depth_scores = _score_depth_maps(out / "workspace", gt / "ground_truth" / "frame_000" / "mesh.ply", out)
    for name, sc in depth_scores.items():
        print(f"  {name}: median {sc['median_abs_mm']:.3f} mm, {sc['valid_within_pct']:.1f} % within 1 mm, "
              f"{sc['outliers_pct']:.2f} % beyond 2 mm")
    report = {
        "capture": str(SAMPLE), "workspace": str(result.workspace), "sparse_points": result.num_points3D,
        "median_reprojection_px": result.median_reprojection_px, "sparse_scores": scores.to_dict(),
        "depth_maps": depth_scores,
        "seconds": {"ground_truth": round(t1 - t0, 2), "import_rig": round(t2 - t1, 2), "evaluate": round(t3 - t2, 2),
                    "patch_match": round(t4 - t3, 2),
                    "patch_match_per_image": {t.name: round(t.photometric_s + t.geometric_s, 2) for t in timings}},
        "stages_not_yet_built": NOT_YET,
    }
    atomic.write_text(out / "report.json", json.dumps(report, indent=2) + "\n")
    print(f"\nworkspace: {result.workspace}\nreport: {out / 'report.json'}, error picture: {out / 'sparse_error.png'}")
    print(f"{result.num_points3D} sparse points, median reprojection {result.median_reprojection_px:.3f} px, "
          f"accuracy {scores.accuracy_mm:.3f} mm; import {t2 - t1:.1f} s")
    print("not yet built (see the issues): " + ", ".join(NOT_YET))
    return 0


def _score_depth_maps(workspace: Path, gt_mesh: Path, out: Path) -> dict:
    from .evaluate.heatmap import depth_heatmap
    from .evaluate.workspace_depth import score_workspace_depth_maps

    scores = {}
    for name, (sc, depth, gt) in score_workspace_depth_maps(workspace, gt_mesh).items():
        scores[name] = sc.to_dict()
        depth_heatmap(out / f"depth_error_{Path(name).stem}.png", depth, gt, max_mm=0.2)
    return scores


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1] if len(sys.argv) > 1 else "build/demo")))
