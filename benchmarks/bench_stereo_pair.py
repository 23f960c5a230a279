"""Two-view quality on a real rectified pair with ground truth (Middlebury cones, tests/data):
density and bad-2 of seed-and-grow beside OpenCV StereoSGBM measured in the same run, over the
pixels both views see (non-occluded, derived from the ground truth) and over all ground-truth pixels.

    .venv/bin/python benchmarks/bench_stereo_pair.py [--scale 0.5] [--patchmatch]

The pair becomes a calibrated two-camera capture as the data's PROVENANCE says (f = 1000 px,
horizontal baseline 100 mm, identical principal points); seed-and-grow runs with its defaults
except for the seed volume, which is the left camera's frustum over the disparity range any
matcher is given here (SGBM's numDisparities).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from colmap_bridge.mvs.seedgrow import SeedGrowOptions, match_pair  # noqa: E402
from colmap_bridge.mvs.seedgrow.outputs import depth_on_pixels  # noqa: E402
from colmap_bridge.workspace import View  # noqa: E402

CONES = REPO / "tests" / "data" / "middlebury-cones"
FOCAL = 1000.0  # px, as PROVENANCE suggests: any value gives the same disparities
BASELINE = 100.0  # mm


def load_cones(scale: float = 1.0):
    """(left grey, right grey, ground-truth disparity of the left view, 0 = unknown) as float32,
    resized by ``scale`` (disparities scaled with the image; unknown pixels stay unknown)."""
    left = cv2.imread(str(CONES / "left.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(str(CONES / "right.png"), cv2.IMREAD_GRAYSCALE)
    gt = cv2.imread(str(CONES / "disp_left.tif"), cv2.IMREAD_UNCHANGED).astype(np.float32)
    if scale != 1.0:
        size = (round(left.shape[1] * scale), round(left.shape[0] * scale))
        left = cv2.resize(left, size, interpolation=cv2.INTER_AREA)
        right = cv2.resize(right, size, interpolation=cv2.INTER_AREA)
        known = cv2.resize((gt > 0).astype(np.float32), size, interpolation=cv2.INTER_NEAREST) > 0.5
        gt = np.where(known, cv2.resize(gt, size, interpolation=cv2.INTER_NEAREST) * scale, 0).astype(np.float32)
    return left.astype(np.float32), right.astype(np.float32), gt


def pair_views(left: np.ndarray, right: np.ndarray, focal: float = FOCAL, baseline: float = BASELINE):
    """Left and right as calibrated views (world = left camera frame, mm; COLMAP's K, pixel
    centres at +0.5): the right camera sits ``baseline`` mm along +x."""
    h, w = left.shape
    K = np.array([[focal, 0, w / 2 + 0.5], [0, focal, h / 2 + 0.5], [0, 0, 1.0]])
    eye = np.eye(3)
    ref = View("left.png", K, eye, np.zeros(3), w, h, camera="left", image=left)
    tgt = View("right.png", K, eye, np.array([-baseline, 0.0, 0.0]), w, h, camera="right", image=right)
    return ref, tgt


def seed_box(view: View, d_min: float, d_max: float, focal: float = FOCAL, baseline: float = BASELINE,
             base: SeedGrowOptions = SeedGrowOptions()) -> SeedGrowOptions:
    """Seed volume = the left frustum between the depths of disparities d_max and d_min; the grid
    spacing is a quarter of its depth (the pixel lattice of seeds does the rest)."""
    near, far = focal * baseline / d_max, focal * baseline / d_min
    h, w = view.image.shape
    half_x, half_y = far * (w / 2) / focal, far * (h / 2) / focal
    return replace(base, seed_xmin=-half_x, seed_xmax=half_x, seed_ymin=-half_y, seed_ymax=half_y,
                   seed_zmin=near, seed_zmax=far,
                   seedspacing=(far - near) / 4)


def nonoccluded(gt: np.ndarray) -> np.ndarray:
    """Left pixels the right view sees: known, inside the right image, and not hidden by a pixel
    to their right whose larger disparity lands it at or left of them in the right image."""
    h, w = gt.shape
    xr = np.arange(w)[None, :] - gt
    # the smallest right-image position of any pixel further right in the row (reverse cumulative min)
    later = np.where(gt > 0, xr, np.inf)
    right_min = np.minimum.accumulate(later[:, ::-1], axis=1)[:, ::-1]
    hidden = np.zeros_like(gt, bool)
    hidden[:, :-1] = right_min[:, 1:] < xr[:, :-1]
    return (gt > 0) & (xr >= 0) & ~hidden


def score(disparity: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(density, bad-2) over ``mask``: share of its pixels with an estimate, and share of those
    estimates more than 2 px from the truth."""
    est = mask & np.isfinite(disparity) & (disparity > 0)
    bad = est & (np.abs(disparity - gt) > 2.0)
    return est.sum() / max(mask.sum(), 1), bad.sum() / max(est.sum(), 1)


def seedgrow_disparity(left, right, d_range, options: SeedGrowOptions = SeedGrowOptions()):
    ref, tgt = pair_views(left, right)
    state = match_pair(ref, tgt, seed_box(ref, *d_range, base=options))
    z = depth_on_pixels(ref, state.pair.R_ref, state.pair.K, state.z)
    return FOCAL * BASELINE / z, state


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
    seedgrow_disparity(left[:64, :96], right[:64, :96], d_range)  # compile outside the timing
    rows = []
    t = time.perf_counter()
    d, state = seedgrow_disparity(left, right, d_range)
    rows.append(("seed-and-grow (defaults)", d, time.perf_counter() - t))
    for name, mode in (("SGBM 5x5 HH", cv2.STEREO_SGBM_MODE_HH), ("SGBM 5x5 3-way", cv2.STEREO_SGBM_MODE_SGBM_3WAY)):
        t = time.perf_counter()
        rows.append((name, sgbm_disparity(left, right, num, mode), time.perf_counter() - t))
    print(f"{'matcher':<26} | non-occluded: density  bad-2 | all ground truth: density  bad-2 | seconds")
    for name, disp, sec in rows:
        dn, bn = score(disp, gt, nocc)
        da, ba = score(disp, gt, known)
        print(f"{name:<26} |               {dn:6.3f} {bn:6.3f} |                   {da:6.3f} {ba:6.3f} | {sec:6.2f}")
    print(f"target (issue 13): non-occluded density >= 0.970 with bad-2 <= 0.015")
    print(f"seed-and-grow stats: {state.stats}")
    print(f"load average: {os.getloadavg()}")


if __name__ == "__main__":
    main()
