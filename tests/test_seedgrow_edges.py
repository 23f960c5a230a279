"""The competition at depth edges (colmap_bridge/mvs/seedgrow/edges.py) on a synthetic rectified
pair with a known step: two fronto-parallel textured planes side by side (the edge runs along the
epipolar direction, so neither view has occluded pixels) and a grown map in which one surface has
spilled over the edge by most of a patch radius, as growth leaves it. The fattened pixels must go
back to their own surface and the others keep theirs, either way round; a map without a jump is
left alone."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from colmap_bridge.mvs.seedgrow.edges import compete_at_edges, jump_pixels

H, W = 72, 80
EDGE = 40  # columns < EDGE: the near plane
NEAR, FAR = 9.0, 3.0  # disparities (rows: reference (x, y) matches target (x, y - s))
LEVELS = np.array([[4, 2]], np.int64)  # the fixed 16 px patch: radius 8
NOISE = 1.0


def _pair(seed: int = 3):
    rng = np.random.default_rng(seed)
    texture = [cv2.GaussianBlur(rng.uniform(40, 220, (H + 20, W)).astype(np.float32), (0, 0), 1.0) for _ in range(2)]
    d = np.where(np.arange(W) < EDGE, NEAR, FAR)
    A = np.where(np.arange(W) < EDGE, texture[0][:H], texture[1][:H]).astype(np.float64)
    B = np.empty((H, W))
    for x in range(W):  # the target row y sees the reference row y + d
        src = texture[0] if x < EDGE else texture[1]
        B[:, x] = src[int(d[x]):int(d[x]) + H, x]
    A += rng.normal(0, NOISE, A.shape)
    B += rng.normal(0, NOISE, B.shape)
    return A, B, d


def _fit(boundary: int) -> np.ndarray:
    fit = np.zeros((H, W, 6))
    fit[..., 0] = np.where(np.arange(W) < boundary, NEAR, FAR)[None, :]
    fit[..., 3] = 1.0  # gain
    fit[..., 5] = 0.9
    return fit


@pytest.mark.parametrize("boundary", [EDGE + 6, EDGE - 6])
def test_fattened_pixels_return_to_their_surface(boundary):
    A, B, d = _pair()
    valid = np.ones((H, W), bool)
    fit = _fit(boundary)
    out, changed = compete_at_edges(A, B, valid, valid, fit, np.zeros((H, W), np.int8), LEVELS, 1.0, 2, 0.0, NOISE)
    rows = slice(12, H - 12)  # away from the image's top and bottom, where the target runs out
    got = out[rows, :, 0]
    truth = np.broadcast_to(d, got.shape)
    spilled = (np.arange(W) >= min(EDGE, boundary)) & (np.arange(W) < max(EDGE, boundary))
    # the spilled columns take the right surface (all but a pixel's width at the edge itself) ...
    assert np.mean(got[:, spilled] == truth[:, spilled]) >= 0.9, np.mean(got[:, spilled] == truth[:, spilled])
    # ... and the pixels that were right stay so
    assert np.array_equal(got[:, ~spilled], truth[:, ~spilled])
    assert changed >= 0.9 * spilled.sum() * (H - 24)


def test_no_jump_no_change():
    A, B, d = _pair()
    valid = np.ones((H, W), bool)
    fit = _fit(EDGE)
    fit[..., 0] = NEAR + 0.05 * np.arange(W)[None, :]  # one slanted surface: steps of 0.05 px, no jump
    assert not jump_pixels(fit[..., 0], 2.0).any()
    out, changed = compete_at_edges(A, B, valid, valid, fit, np.zeros((H, W), np.int8), LEVELS, 1.0, 2, 0.0, NOISE)
    assert changed == 0 and np.array_equal(out, fit)
