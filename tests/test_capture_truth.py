"""Scores against the weak truth real captures come with: a box, a bright foreground, disparity."""
import cv2
import numpy as np

from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.evaluate.capture_truth import box_share, foreground_coverage
from colmap_bridge.evaluate.disparity import density_bad, nonoccluded

from .conftest import CONES


def test_foreground_coverage_counts_only_points_that_face_the_camera():
    cam = CalibratedCamera(name="c", width=40, height=30, fx=50.0, fy=50.0, cx=20.0, cy=15.0,
                           rotation=np.eye(3), translation=np.zeros(3))
    mask = np.zeros((30, 40), bool)
    mask[10:20, 10:30] = True
    u, v = np.meshgrid(np.arange(10, 30) + 0.5, np.arange(10, 20) + 0.5)
    z = 100.0
    pts = np.stack([(u.ravel() - 20) * z / 50, (v.ravel() - 15) * z / 50, np.full(u.size, z)], axis=1)
    towards = np.tile([0.0, 0.0, -1.0], (len(pts), 1))
    assert foreground_coverage(cam, mask, pts, towards) == 1.0
    assert foreground_coverage(cam, mask, pts, -towards) == 0.0
    assert foreground_coverage(cam, mask, pts[::4], towards[::4]) < 1.0  # every 4th pixel's point, one pixel apart
    assert box_share(pts, pts.min(axis=0), pts.max(axis=0)) == 1.0
    assert box_share(pts, pts.min(axis=0) + 1, pts.max(axis=0) + 1) < 1.0


def test_occlusion_from_ground_truth_disparity():
    # one row: a near object (disparity 6) on a far background (2); x_right = x_left - d
    gt = np.full((1, 20), 2.0, np.float32)
    gt[0, 10:14] = 6.0
    occ = ~nonoccluded(gt)
    # background pixels 6..9 land at 4..7 in the right image, where the object (16..19 -> 4..7) lies
    assert occ[0].tolist() == [True] * 2 + [False] * 4 + [True] * 4 + [False] * 10
    disp = np.where(np.arange(20) % 2 == 0, gt + 3.0, gt)[None].astype(np.float32)
    assert density_bad(disp, gt, gt > 0) == (1.0, 0.5)
    assert density_bad(np.full_like(gt, np.nan), gt, gt > 0) == (0.0, 0.0)


def test_cones_nonoccluded_share_is_the_published_one():
    gt = cv2.imread(str(CONES / "disp_left.tif"), cv2.IMREAD_UNCHANGED)
    share = nonoccluded(gt).sum() / (gt > 0).sum()
    assert 0.85 < share < 0.89  # issue 13: 87 % of the ground-truth pixels
