"""``make demo`` (``python -m samples.demo [OUT]``): ``reconstruct`` on the committed sample capture,
scored against its ground truth, then the Blender side: the add-on's ``process`` (import -> clean and fill holes -> bake -> export)
run headless with the bpy module, ending in the textured deliverable folder.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from colmap_bridge import atomic

from samples.generator.ground_truth import ensure_ground_truth

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "face_rig"


def blender_side(output: Path, deliverable: Path) -> Path:
    """The add-on's headless ``process`` on a reconstruct output folder, in its own process (the
    add-on never imports the bridge; the bridge only hands it the folder)."""
    cmd = [sys.executable, "-m", "blender_addon", "process", str(output), "-o", str(deliverable)]
    print("$ " + " ".join(cmd))
    done = subprocess.run(cmd, cwd=REPO)
    if done.returncode != 0:
        raise SystemExit(f"the Blender side failed (exit code {done.returncode})")
    return deliverable


def run(out: Path) -> int:
    from colmap_bridge.mvs.registry import MATCHER_NAMES
    from colmap_bridge.pipeline import ReconstructOptions, reconstruct
    from colmap_bridge.progress import TqdmProgress

    out = Path(out)
    print(f"sample capture: {SAMPLE}")
    gt = ensure_ground_truth(SAMPLE) / "ground_truth"
    matchers = MATCHER_NAMES
    print(f"reconstruct with {', '.join(matchers)} (stages already done with the same inputs are skipped) ...")
    t0 = time.perf_counter()
    with TqdmProgress() as progress:
        result = reconstruct(SAMPLE, out / "reconstruct", ReconstructOptions(gt=gt), progress=progress)
    seconds = time.perf_counter() - t0
    summary = {"capture": str(SAMPLE), "manifest": str(result.manifest), "matchers": list(matchers),
               "seconds": round(seconds, 1), "frames": {}}
    for fr in result.frames:
        q = fr.quality
        summary["frames"][fr.key] = {"quality": q, "timings": fr.timings, "report": str(fr.folder / "report.html")}
        print(f"frame {fr.key}: {q['fused_points']} fused points, mesh {q['mesh_faces']} faces, "
              f"{'manifold' if q['manifold'] else 'NOT manifold'}")
        if "mesh_accuracy_mm" in q:
            print(f"  against ground truth (surface two stereo cameras see): mesh accuracy {q['mesh_accuracy_mm']:.4f} mm, "
                  f"completeness {q['mesh_completeness_pct']:.2f} % within {q['mesh_completeness_within_mm']:g} mm, "
                  f"fused cloud F1 {q['fused_f1_pct']:.2f} % at 0.5 mm")
        for name, t in fr.timings["stages"].items():
            print(f"  {name:<11} {t['seconds']:6.1f} s{'' if t['ran'] else ' (unchanged, skipped)'}")
        print(f"  report: {fr.folder / 'report.html'}")
    t1 = time.perf_counter()
    exported = blender_side(result.manifest.parent, out / "deliverable")
    summary["blender"] = {"deliverable": str(exported), "seconds": round(time.perf_counter() - t1, 1),
                          "models": sorted(p.name for p in (exported / "models").iterdir())}
    quality = exported / "metadata" / "quality.json"
    if quality.is_file():
        summary["blender"]["quality"] = json.loads(quality.read_text())
    print(f"textured model: {exported / 'models'} ({', '.join(summary['blender']['models'])})")
    atomic.write_text(out / "report.json", json.dumps(summary, indent=2) + "\n")
    print(f"manifest: {result.manifest}\ndemo summary: {out / 'report.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1] if len(sys.argv) > 1 else "build/demo")))
