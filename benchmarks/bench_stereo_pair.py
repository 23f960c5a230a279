"""Two-view quality on a real rectified pair with ground truth (Middlebury cones, tests/data):
density and bad-2 of seed-and-grow beside OpenCV StereoSGBM measured in the same run, over the
pixels both views see (non-occluded, derived from the ground truth) and over all ground-truth pixels.

    .venv/bin/python benchmarks/bench_stereo_pair.py [--scale 0.5]

The pair becomes a calibrated two-camera capture as the data's PROVENANCE says (f = 1000 px,
horizontal baseline 100 mm, identical principal points); seed-and-grow runs with its defaults
except for the seed volume, which is the left camera's frustum over the disparity range any
matcher is given here (SGBM's numDisparities); a second seed-and-grow row has the patches'
support weights off (support_contrast=0), the matching cost before them.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from clock import Clock, load  # noqa: E402

from colmap_bridge.mvs.seedgrow import SeedGrowOptions  # noqa: E402
from tests.fixtures.stereo_pair import check_scores, load_cones, nonoccluded, pair_views, score, seedgrow_disparity  # noqa: E402


def sgbm_disparity(left, right, num_disparities: int, mode: int):
    block = 5
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num_disparities, blockSize=block,
                                 P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2, mode=mode)
    d = sgbm.compute(left.astype(np.uint8), right.astype(np.uint8)).astype(np.float32) / 16.0
    return np.where(d > 0, d, np.nan)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0, help="image scale (0.5 for a quick run)")
    args = ap.parse_args()
    import numba

    left, right, gt = load_cones(args.scale)
    nocc = nonoccluded(gt)
    known = gt > 0
    num = int(np.ceil(gt.max() * 1.15 / 16)) * 16
    d_range = (1.0, float(num))
    print(f"cones {left.shape[1]}x{left.shape[0]}, non-occluded {nocc.sum()} of {known.sum()} ground-truth pixels "
          f"({100 * nocc.sum() / known.sum():.1f} %); disparity search 0..{num}; numba threads {numba.get_num_threads()}")
    seedgrow_disparity(*pair_views(left[:64, :96], right[:64, :96]), d_range)  # compile outside the timing
    rows = []
    with Clock() as clock:
        d, state = seedgrow_disparity(*pair_views(left, right), d_range)
    rows.append(("seed-and-grow (defaults)", d, clock))
    # the matching cost without its support weights (every patch sample counts alike), for comparison
    plain = SeedGrowOptions(support_contrast=0)
    seedgrow_disparity(*pair_views(left[:64, :96], right[:64, :96]), d_range, plain)
    with Clock() as clock:
        d_plain, _ = seedgrow_disparity(*pair_views(left, right), d_range, plain)
    rows.append(("seed-and-grow, plain patch", d_plain, clock))
    for name, mode in (("SGBM 5x5 HH", cv2.STEREO_SGBM_MODE_HH), ("SGBM 5x5 3-way", cv2.STEREO_SGBM_MODE_SGBM_3WAY)):
        with Clock() as clock:
            disp = sgbm_disparity(left, right, num, mode)
        rows.append((name, disp, clock))
    print(f"{'matcher':<26} | non-occluded: density  bad-2 | all ground truth: density  bad-2 | time")
    for name, disp, clock in rows:
        dn, bn = score(disp, gt, nocc)
        da, ba = score(disp, gt, known)
        print(f"{name:<26} |               {dn:6.3f} {bn:6.3f} |                   {da:6.3f} {ba:6.3f} | {clock}")
    print("target (issue 13): non-occluded density >= 0.970 with bad-2 <= 0.015")
    # each post-check of the default seed-and-grow against the ground truth: a check earns its
    # place when what it removes is wrong far more often than the grown map is
    ref = pair_views(left, right)[0]
    for label, region in (("non-occluded", nocc), ("all ground truth", known)):
        scores = check_scores(ref, state, gt, region)
        grown, wrong = scores.pop("grown")
        print(f"seed-and-grow before any check, {label}: density {grown / region.sum():.3f}, bad-2 "
              f"{wrong / max(grown, 1):.3f}; removed by")
        for name, (n, w) in scores.items():
            print(f"    {name:<12} {n:6d} px, {100 * w / max(n, 1):4.0f} % of them off by > 2 px")
    print(f"seed-and-grow stats: {state.stats}")
    print(load())


if __name__ == "__main__":
    main()
