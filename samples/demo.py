"""``make demo`` (``python -m samples.demo [OUT]``): ``reconstruct`` on the committed sample capture,
scored against its ground truth, then the Blender side: the add-on's ``process`` (import -> clean and fill holes -> bake -> export)
run headless with the bpy module, ending in the textured deliverable folder.

Every step keeps a stage record, the Blender side too (``OUT/stages/blender.json``: the files of the
reconstruct output it reads, the add-on's own files, its command line), so a rerun with nothing changed
only checks records. A table of each step's wall and CPU time and the load average ends the run.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "face_rig"
ADDON = REPO / "blender_addon"


def _cpu() -> float:
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


class Steps:
    """Rows of (step, ran, wall s, CPU s) for the closing table."""

    def __init__(self):
        self.rows: list[tuple[str, bool, float, float]] = []
        self.wall, self.cpu = time.perf_counter(), _cpu()

    def timed(self, name: str, fn, ran: bool = True):
        t, c = time.perf_counter(), _cpu()
        value = fn()
        self.rows.append((name, ran, time.perf_counter() - t, _cpu() - c))
        return value

    def table(self) -> str:
        wall, cpu = time.perf_counter() - self.wall, _cpu() - self.cpu
        one, five, _ = os.getloadavg()
        lines = [f"{'step':<22} {'wall s':>8} {'CPU s':>8}"]
        lines += [f"{name:<22} {w:8.2f} {c:8.2f}{'' if ran else '  (unchanged, skipped)'}"
                  for name, ran, w, c in self.rows]
        lines.append(f"{'total':<22} {wall:8.2f} {cpu:8.2f}   load average {one:.1f} (5 min {five:.1f}) "
                     f"on {os.cpu_count()} cores")
        return "\n".join(lines)


def blender_inputs(output: Path) -> tuple[list[Path], dict]:
    """What the add-on's ``process`` reads from a reconstruct output folder: per frame the mesh, cloud,
    report and the workspace's images and cameras, and the manifest (less its write time)."""
    doc = json.loads((output / "manifest.json").read_text())
    doc.pop("written", None)
    files = []
    for frame in doc["frames"]:
        files += [output / frame[k] for k in ("mesh", "fused", "report") if frame.get(k)]
        if frame.get("workspace"):
            ws = output / frame["workspace"]
            files += [ws / "images", ws / "sparse"] + [p for p in [ws / "workspace.json"] if p.is_file()]
    files += sorted(p for p in ADDON.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    return files, doc


def blender_side(output: Path, deliverable: Path, steps: Steps) -> Path:
    """The add-on's headless ``process`` on a reconstruct output folder, in its own process (the
    add-on never imports the bridge; the bridge only hands it the folder); skipped while its record holds."""
    from colmap_bridge.pipeline.stages import StageRunner

    cmd = [sys.executable, "-m", "blender_addon", "process", str(output), "-o", str(deliverable)]

    def process(resume: bool) -> dict:
        print("$ " + " ".join(cmd))
        done = subprocess.run(cmd, cwd=REPO)
        if done.returncode != 0:
            raise SystemExit(f"the Blender side failed (exit code {done.returncode})")
        return {}

    inputs, manifest = blender_inputs(output)
    runner = StageRunner(deliverable.parent, log=print)
    t = time.perf_counter()
    result = runner.run("blender", process, inputs=inputs, params={"command": cmd[1:], "manifest": manifest},
                        outputs=[deliverable])
    steps.rows.append(("blender (process)", result.ran, time.perf_counter() - t, result.cpu_seconds))
    return deliverable


def run(out: Path) -> int:
    steps = Steps()
    from colmap_bridge import atomic
    from colmap_bridge.mvs.registry import MATCHER_NAMES
    from colmap_bridge.pipeline import ReconstructOptions, reconstruct
    from colmap_bridge.progress import TqdmProgress
    from samples.generator.ground_truth import ensure_ground_truth

    steps.rows.append(("python imports", True, time.perf_counter() - steps.wall, _cpu() - steps.cpu))
    out = Path(out)
    print(f"sample capture: {SAMPLE}")
    gt = steps.timed("ground truth", lambda: ensure_ground_truth(SAMPLE) / "ground_truth")
    matchers = MATCHER_NAMES
    print(f"reconstruct with {', '.join(matchers)} (stages already done with the same inputs are skipped) ...")
    t0, c0 = time.perf_counter(), _cpu()
    with TqdmProgress() as progress:
        result = reconstruct(SAMPLE, out / "reconstruct", ReconstructOptions(gt=gt), progress=progress)
    seconds, cpu = time.perf_counter() - t0, _cpu() - c0
    summary = {"capture": str(SAMPLE), "manifest": str(result.manifest), "matchers": list(matchers),
               "seconds": round(seconds, 1), "frames": {}}
    staged_wall = staged_cpu = 0.0
    for fr in result.frames:
        q = fr.quality
        summary["frames"][fr.key] = {"quality": q, "timings": fr.timings, "report": str(fr.folder / "report.html")}
        print(f"frame {fr.key}: {q['fused_points']} fused points, mesh {q['mesh_faces']} faces, "
              f"{'manifold' if q['manifold'] else 'NOT manifold'}")
        if "mesh_accuracy_mm" in q:
            print(f"  against ground truth (surface two stereo cameras see): mesh accuracy {q['mesh_accuracy_mm']:.4f} mm, "
                  f"completeness {q['mesh_completeness_pct']:.2f} % within {q['mesh_completeness_within_mm']:g} mm, "
                  f"fused cloud F1 {q['fused_f1_pct']:.2f} % at 0.5 mm")
        print(f"  report: {fr.folder / 'report.html'}")
        for name, t in fr.timings["stages"].items():
            label = name if len(result.frames) == 1 else f"{fr.key} {name}"
            steps.rows.append((label, t["ran"], t["seconds"], t.get("cpu_s", 0.0)))
            staged_wall, staged_cpu = staged_wall + t["seconds"], staged_cpu + t.get("cpu_s", 0.0)
    # loading the capture, checking stage records, writing the manifest
    steps.rows.append(("reconstruct other", True, seconds - staged_wall, cpu - staged_cpu))
    exported = blender_side(result.manifest.parent, out / "deliverable", steps)
    summary["blender"] = {"deliverable": str(exported), "models": sorted(p.name for p in (exported / "models").iterdir())}
    quality = exported / "metadata" / "quality.json"
    if quality.is_file():
        summary["blender"]["quality"] = json.loads(quality.read_text())
    print(f"textured model: {exported / 'models'} ({', '.join(summary['blender']['models'])})")
    summary["steps"] = [{"step": n, "ran": r, "seconds": round(w, 3), "cpu_s": round(c, 3)} for n, r, w, c in steps.rows]
    atomic.write_text(out / "report.json", json.dumps(summary, indent=2) + "\n")
    print(f"manifest: {result.manifest}\ndemo summary: {out / 'report.json'}")
    print(steps.table())
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1] if len(sys.argv) > 1 else "build/demo")))
