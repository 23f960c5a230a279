"""``reconstruct`` with defaults on every real and sample capture we have, one table.

    .venv/bin/python benchmarks/bench_corpus.py [--max-image-size N] [--only sample,cones,dino,dino8] [CAPTURE ...]

Captures: the face-rig sample (scored against its true mesh), the Middlebury cones pair (a rectified
two-camera capture made from tests/data as its PROVENANCE says: f = 1000 px, baseline 100 mm; scored
per pixel against its ground-truth disparity, over all ground-truth pixels and over those both views
see), Middlebury's dinoSparseRing (tests/data: 16 views, 640x480; ``--only dino8`` for the tests'
8-view 320x240 copy), and any capture folder given on the command line. A folder whose README gives a bounding box and a silhouette threshold (Middlebury's multi-view
sets) is scored by the share of fused points inside the box + 5 mm and by the share of each image's
foreground (pixels above the threshold) that fused points facing the camera project onto; one with a
``ground_truth/`` folder by its mesh. Every capture runs with the defaults (matchers auto); only
``--max-image-size`` (for a quick run) is passed, and it applies to all of them.

Columns: cameras, pairs, matchers run, fused points, scores against the capture's truth, seconds per
stage (import, patchmatch, seedgrow, fusion, cleanup, mesh, report) and in all, the output folders.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from colmap_bridge import ReconstructOptions, reconstruct  # noqa: E402
from colmap_bridge.calibration.options import ReaderOptions  # noqa: E402
from colmap_bridge.evaluate.capture_truth import box_share, foreground, foreground_coverage  # noqa: E402
from colmap_bridge.evaluate.disparity import density_bad, nonoccluded  # noqa: E402
from colmap_bridge.fusion.cloud import read_fused  # noqa: E402
from colmap_bridge.mvs.registry import matcher as registered  # noqa: E402
from colmap_bridge.pipeline.options import STAGES  # noqa: E402
from colmap_bridge.rig import load_capture  # noqa: E402
from colmap_bridge.validation import size_or_none  # noqa: E402
from colmap_bridge.workspace import DenseWorkspace  # noqa: E402

DATA = REPO / "tests" / "data"
SAMPLE = REPO / "samples" / "face_rig"
CONES = DATA / "middlebury-cones"
DINO = DATA / "middlebury" / "dinoSparseRing"  # 16 views, 640x480, with the set's README
DINO8 = DATA / "dinoSparseRing"  # 8 of them at 320x240 (the smoke test's)
CONES_FOCAL, CONES_BASELINE_M = 1000.0, 0.1
BOX_MARGIN_MM = 5.0

_TRIPLE = r"\(\s*([-+0-9.eE]+)[\s,]+([-+0-9.eE]+)[\s,]+([-+0-9.eE]+)\s*\)"


def readme_truth(text: str, unit_mm: float) -> dict:
    """Box (mm) and foreground threshold from a Middlebury-style README; {} where it gives neither."""
    out = {}
    m = re.search(r"bounding box[^(]*" + _TRIPLE + r"\s*" + _TRIPLE, text, re.IGNORECASE)
    if m:
        v = np.array([float(x) for x in m.groups()]) * unit_mm
        out["box_mm"] = (v[:3], v[3:])
    t = re.search(r"threshold(?:ed)?\s+at\s+([0-9.]+)", text, re.IGNORECASE)
    if t:
        out["foreground_threshold"] = float(t.group(1))
    return out


def cones_capture(folder: Path) -> Path:
    """The cones pair as a calibrated capture: left at the origin, right 100 mm along the images' +x."""
    folder.mkdir(parents=True)
    for name in ("left.png", "right.png"):
        shutil.copy(CONES / name, folder / name)
    h, w = cv2.imread(str(CONES / "left.png"), cv2.IMREAD_GRAYSCALE).shape
    K = f"{CONES_FOCAL} 0 {(w - 1) / 2} 0 {CONES_FOCAL} {(h - 1) / 2} 0 0 1"
    eye = "1 0 0 0 1 0 0 0 1"
    (folder / "cones_par.txt").write_text(f"2\nleft.png {K} {eye} 0 0 0\nright.png {K} {eye} {-CONES_BASELINE_M} 0 0\n")
    return folder


def cones_scores(ws: DenseWorkspace, matchers) -> dict:
    """Density and bad-2 of each matcher's left depth map as disparity, the best (densest with bad-2
    within the target) first: over the non-occluded and over all ground-truth pixels."""
    gt = cv2.imread(str(CONES / "disp_left.tif"), cv2.IMREAD_UNCHANGED).astype(np.float32)
    nocc, known = nonoccluded(gt), gt > 0
    image = ws.image_name("000", "left")
    out = {}
    for m in matchers:
        if image not in registered(m).covers(ws):
            continue
        z = ws.read_map(image, registered(m).map_kind)
        z = cv2.resize(z, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_NEAREST)  # depth is metric
        with np.errstate(divide="ignore"):
            d = np.where(z > 0, CONES_FOCAL * CONES_BASELINE_M * 1000 / z, np.nan)
        dn, bn = density_bad(d, gt, nocc)
        da, ba = density_bad(d, gt, known)
        out[m] = f"{m}: nocc {dn:.3f}/{bn:.3f} all {da:.3f}/{ba:.3f}"
    return {"disparity (density/bad-2)": "; ".join(out.values()) or "no map of the left view"}


def box_and_foreground(capture_dir: Path, cloud, truth: dict) -> dict:
    out = {}
    if "box_mm" in truth:
        lo, hi = truth["box_mm"]
        out["in box+5mm"] = f"{100 * box_share(cloud.xyz, lo, hi, BOX_MARGIN_MM):.1f} %"
    if "foreground_threshold" in truth:
        capture = load_capture(capture_dir)
        per_image = {c: foreground_coverage(capture.rig.camera(c), foreground(p, truth["foreground_threshold"]),
                                            cloud.xyz, cloud.normals)
                     for f in capture.frames[:1] for c, p in f.images.items()}
        cover = np.array([v for v in per_image.values() if np.isfinite(v)])
        if cover.size:
            out["foreground covered"] = (f"mean {100 * cover.mean():.0f} %, min {100 * cover.min():.0f} % "
                                         f"({cover.size} images: "
                                         + " ".join(f"{c} {100 * v:.0f}" for c, v in per_image.items()) + ")")
    return out


def run_one(label: str, capture_dir: Path, out: Path, options: ReconstructOptions, gt, score) -> dict:
    t0 = time.perf_counter()
    result = reconstruct(capture_dir, out, ReconstructOptions(max_image_size=options.max_image_size, gt=gt))
    wall = time.perf_counter() - t0
    frame = result.frames[0]
    ws = DenseWorkspace(frame.workspace)
    stages = json.loads((frame.folder / "timings.json").read_text())["stages"]
    report = json.loads(frame.report.read_text())
    scores = dict(score(frame, ws) if score else {})
    gt_scores = report.get("ground_truth")
    if gt_scores:
        scores["mesh accuracy"] = f"{gt_scores['mesh_accuracy_mm']:.3f} mm"
        scores["fused F1"] = f"{gt_scores['fused_f1_pct']:.1f} %"
    return {"capture": label, "cameras": len(ws.meta.roles), "pairs": len(ws.meta.pairs),
            "matchers": "+".join(frame.matchers), "fused": report["fused"]["points"], "scores": scores,
            "seconds": {s: stages.get(s, {}).get("seconds") for s in STAGES}, "total": wall,
            "folders": ",".join(sorted(p.name for p in out.iterdir() if p.is_dir()))}


def print_table(rows: list[dict]) -> None:
    head = ["capture", "cams", "pairs", "matchers", "fused pts"] + list(STAGES) + ["total s", "output folders"]
    body = [[r["capture"], str(r["cameras"]), str(r["pairs"]), r["matchers"], str(r["fused"])]
            + ["-" if r["seconds"][s] is None else f"{r['seconds'][s]:.1f}" for s in STAGES]
            + [f"{r['total']:.1f}", r["folders"]] for r in rows]
    widths = [max(len(x[i]) for x in [head] + body) for i in range(len(head))]
    for line in [head] + body:
        print("  ".join(v.ljust(w) if i in (0, 3, len(head) - 1) else v.rjust(w)
                        for i, (v, w) in enumerate(zip(line, widths))).rstrip())
    print("\nscores against each capture's truth:")
    for r in rows:
        print(f"  {r['capture']}: " + ("; ".join(f"{k} {v}" for k, v in r["scores"].items()) or "no truth"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("captures", nargs="*", type=Path, help="more capture folders, run with defaults")
    ap.add_argument("--max-image-size", type=int, default=-1, help="match at this size (quick run); -1: full size")
    ap.add_argument("--only", default="sample,cones,dino", help="which built-in captures (comma list; '' for none)")
    ap.add_argument("--keep", type=Path, help="keep the outputs here instead of a temporary folder")
    args = ap.parse_args()
    import numba

    options = ReconstructOptions(max_image_size=size_or_none(args.max_image_size))
    print(f"numba threads {numba.get_num_threads()}, cpus {os.cpu_count()}, load average before "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; max_image_size {options.max_image_size or 'full'}")
    unit_mm = ReaderOptions().krt_unit.to_mm
    builtin = [b for b in args.only.split(",") if b]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        jobs = []
        if "sample" in builtin:
            from samples.generator.ground_truth import ensure_ground_truth

            jobs.append(("sample (face rig)", SAMPLE, ensure_ground_truth(SAMPLE) / "ground_truth", None))
        if "cones" in builtin:
            jobs.append(("cones pair", cones_capture(Path(tmp) / "cones"), None,
                         lambda frame, ws: cones_scores(ws, frame.matchers)))
        truth = readme_truth((DINO / "README.txt").read_text(), unit_mm)
        for name, folder, label in (("dino", DINO, "dinoSparseRing 16x640"), ("dino8", DINO8, "dinoSparseRing 8x320")):
            if name in builtin:
                jobs.append((label, folder, None,
                             lambda frame, ws, t=truth, f=folder: box_and_foreground(f, read_fused(frame.fused), t)))
        for folder in args.captures:
            readme = next((p for p in sorted(folder.glob("README*")) if p.is_file()), None)
            truth = readme_truth(readme.read_text(errors="replace"), unit_mm) if readme else {}
            jobs.append((folder.name, folder, "auto",
                         lambda frame, ws, t=truth, f=folder: box_and_foreground(f, read_fused(frame.fused), t)))
        for i, (label, capture_dir, gt, score) in enumerate(jobs):
            print(f"... {label}", flush=True)
            rows.append(run_one(label, capture_dir, root / f"out{i}", options, gt, score))
    print(f"\nload average after {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    print_table(rows)


if __name__ == "__main__":
    main()
