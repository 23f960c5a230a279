"""The compiled nearest-pixel look-up of the seed-and-grow outputs picks the pixel cv2.remap's
INTER_NEAREST picks (the maps it replaced), halves and the border included."""
from __future__ import annotations

import cv2
import numpy as np

from colmap_bridge.mvs.seedgrow import kernels


def test_nearest_picks_the_pixel_cv2_remap_picks():
    rng = np.random.default_rng(3)
    img = rng.uniform(-5, 5, (40, 50))
    img[rng.uniform(size=img.shape) < 0.1] = np.nan
    u = rng.uniform(-3, 53, (60, 70)).astype(np.float32)
    v = rng.uniform(-3, 43, (60, 70)).astype(np.float32)
    # exact halves (rounded to even by cv2's float maps) and the last pixel's edge
    u[:10] = np.round(u[:10]) + 0.5
    v[10:20] = np.round(v[10:20]) + 0.5
    u[20, :5], v[20, :5] = [-0.5, 49.5, 49.49, -0.51, 0.5], [39.5, -0.5, 39.49, 0.0, 0.5]
    out = np.empty(u.shape, np.float32)
    kernels.nearest(img, u, v, out)
    finite = np.isfinite(img)
    val = cv2.remap(np.where(finite, img, 0).astype(np.float32), u, v, cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    ok = cv2.remap(finite.astype(np.float32), u, v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                   borderValue=0) > 0.5
    expected = np.where(ok, val, np.nan)
    np.testing.assert_array_equal(out, expected)
    assert np.isfinite(out).sum() > 2000 and np.isnan(out).sum() > 300
