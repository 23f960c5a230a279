"""CPU PatchMatch on the sample capture: seconds per image and accuracy against ground truth.

    .venv/bin/python benchmarks/bench_patchmatch.py [--sizes -1,640]

Accuracy counts ground-truth pixels seen by at least one other stereo camera (issue 4's measure).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from colmap_bridge import import_rig  # noqa: E402
from colmap_bridge.validation import size_or_none  # noqa: E402
from colmap_bridge.evaluate.workspace_depth import score_workspace_depth_maps  # noqa: E402
from colmap_bridge.mvs.patchmatch import CpuPatchMatch, PatchMatchOptions, patch_match  # noqa: E402
from samples.generator.ground_truth import ensure_ground_truth  # noqa: E402

SAMPLE = REPO / "samples" / "face_rig"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="-1,640", help="max_image_size values (-1: full resolution)")
    args = ap.parse_args()
    import numba

    print(f"numba threads: {numba.get_num_threads()}")
    gt_mesh = ensure_ground_truth(SAMPLE) / "ground_truth" / "frame_000" / "mesh.ply"
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(tmp) / "ws"
        import_rig(SAMPLE, ws)
        # compile the kernels outside the timings
        patch_match(ws, PatchMatchOptions(max_image_size=200, num_iterations=1, geom_iterations=1), force=True)
        for size in (int(s) for s in args.sizes.split(",")):
            options = replace(PatchMatchOptions(), max_image_size=size_or_none(size))
            t0 = time.perf_counter()
            timings = patch_match(ws, options, force=True)
            wall = time.perf_counter() - t0
            settings = {k: val for k, val in asdict(options).items() if k in (
                "window_radius", "window_step", "num_iterations", "geom_iterations", "max_image_size",
                "filter_min_num_consistent")}
            print(f"\n== {'full resolution' if size < 0 else f'max_image_size {size}'}: {settings}")
            scores = score_workspace_depth_maps(ws, gt_mesh, max_image_size=options.max_image_size)
            rows = []
            for t in timings:
                s, depth, _ = scores[t.name]
                rows.append((t.photometric_s + t.geometric_s, s))
                print(f"  {Path(t.name).stem:<16} {depth.shape[1]}x{depth.shape[0]}  photometric {t.photometric_s:5.2f} s  "
                      f"geometric {t.geometric_s:5.2f} s  | median {s.median_abs_mm:.4f} mm, valid within 1 mm "
                      f"{s.valid_within_pct:5.1f} %, > 2 mm {s.outliers_pct:4.2f} %")
            sec = np.mean([r[0] for r in rows])
            print(f"  mean: {sec:.2f} s per image (wall {wall:.1f} s for {len(rows)} images); median "
                  f"{np.mean([r[1].median_abs_mm for r in rows]):.4f} mm, valid {np.mean([r[1].valid_within_pct for r in rows]):.1f} %, "
                  f"outliers {np.mean([r[1].outliers_pct for r in rows]):.2f} %")


def middlebury() -> None:
    """Generality: neighbouring depth maps of Middlebury's dino ring agree (no ground truth there)."""
    from colmap_bridge.evaluate.agreement import neighbour_agreement

    data = REPO.parent / "shared" / "data" / "middlebury" / "dinoSparseRing"
    names = ["dinoSR0004.png", "dinoSR0005.png", "dinoSR0006.png"]
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(tmp) / "ws"
        import_rig(data, ws)
        options = PatchMatchOptions(depth_min=500.0, depth_max=900.0)
        t0 = time.perf_counter()
        patch_match(ws, options, images=names)
        print(f"\n== Middlebury dinoSparseRing (640x480, real, weak texture), {time.perf_counter() - t0:.1f} s")
        pm = CpuPatchMatch(ws, options)
        for name in names:
            view = pm.view(name)
            d = pm.ws.read_map(name, "geometric")
            other = pm.view(pm.config[name][0])
            share, landed = neighbour_agreement(d, view.K, view.R, view.t,
                                                pm.ws.read_map(other.name, "photometric"), other.K, other.R, other.t)
            print(f"  {name}: {int((d > 0).sum())} depths; {share:.1%} of the {landed} that land on {other.name}'s map "
                  f"agree within 1 % depth")


if __name__ == "__main__":
    main()
    middlebury()
