"""Filling what no camera saw: push-pull diffusion (on the atlas or on the surface in 3D), and
dilation past chart borders."""
from __future__ import annotations

import itertools

import numpy as np


def _downsample(color: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted 2^d-cell mean of a d-dimensional grid: colour (*S, C), weight (*S) -> half size."""
    pad = [(0, n % 2) for n in weight.shape]
    if any(p[1] for p in pad):
        color = np.pad(color, pad + [(0, 0)])
        weight = np.pad(weight, pad)
    wc = color * weight[..., None]
    # Sum the 2^d interleaved sub-grids (strided views: much faster than a reshape and a sum
    # over the interleaved axes).
    corners = list(itertools.product((slice(0, None, 2), slice(1, None, 2)), repeat=weight.ndim))
    wsum = sum(weight[c] for c in corners)
    csum = sum(wc[c] for c in corners)
    mean = np.divide(csum, wsum[..., None], out=np.zeros_like(csum), where=wsum[..., None] > 0)
    return mean, np.minimum(wsum, 1.0)


def _upsample(coarse: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Multilinear 2x upsampling (weights 3/4, 1/4 per axis) of (*S, C), cropped to ``shape``."""
    out = coarse
    for axis in range(len(shape)):
        n = out.shape[axis]
        idx = np.arange(n)
        prev = np.take(out, np.maximum(idx - 1, 0), axis=axis)
        nxt = np.take(out, np.minimum(idx + 1, n - 1), axis=axis)
        pair = np.stack([0.75 * out + 0.25 * prev, 0.75 * out + 0.25 * nxt], axis=axis + 1)
        new_shape = list(out.shape)
        new_shape[axis] = 2 * n
        out = pair.reshape(new_shape)
    return out[tuple(slice(0, n) for n in shape)]


def _pyramid_fill(color: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Push a weighted-mean pyramid up to one cell, pull it back: cells of weight 1 keep their
    value, empty ones take the upsampled coarser level, partial ones blend by weight."""
    levels = [(color.astype(np.float32), weight.astype(np.float32))]
    while max(levels[-1][1].shape) > 1:
        levels.append(_downsample(*levels[-1]))
    filled = levels[-1][0]
    for c, w in reversed(levels[:-1]):
        up = _upsample(filled, w.shape)
        filled = c * w[..., None] + up * (1.0 - w[..., None])
    return filled.astype(np.float32)


def push_pull(color: np.ndarray, known: np.ndarray, *, skip_levels: int = 0) -> np.ndarray:
    """Fill the unknown texels of an (H,W,C) image (known: (H,W) bool) smoothly from the known ones.

    ``skip_levels`` > 0 fills at 1/2^k resolution and repeats each coarse texel over its block:
    much cheaper, for regions where smoothness does not matter (the atlas background).
    """
    color = np.asarray(color, np.float32)
    c, w = color, np.asarray(known, np.float32)
    for _ in range(skip_levels):
        c, w = _downsample(c, w)
    out = _pyramid_fill(c, w)
    if skip_levels:
        k = 2**skip_levels
        out = np.repeat(np.repeat(out, k, axis=0), k, axis=1)[: color.shape[0], : color.shape[1]]
    return np.where(np.asarray(known, bool)[..., None], color, out).astype(np.float32, copy=False)


MAX_GRID_CELLS = 128  # per axis: the fill is smooth, a finer grid only costs memory


def push_pull_points(known: np.ndarray, colour: np.ndarray, query: np.ndarray, cell: float) -> np.ndarray:
    """Colours (q,C) at 3D points ``query`` (q,3), diffused from ``known`` points (k,3) with ``colour`` (k,C).

    A push-pull pyramid on a voxel grid (cell size ``cell``, coarsened to at most
    MAX_GRID_CELLS per axis), read back by trilinear interpolation. Working in 3D rather than
    on the atlas keeps the fill continuous across UV seams: both sides of a seam are the same
    3D points.
    """
    known = np.asarray(known, np.float64)
    query = np.asarray(query, np.float64)
    lo, hi = known.min(axis=0), known.max(axis=0)
    if len(query):
        lo, hi = np.minimum(lo, query.min(axis=0)), np.maximum(hi, query.max(axis=0))
    extent = hi - lo
    cell = max(float(cell), float(extent.max()) / (MAX_GRID_CELLS - 2), 1e-12)
    dims = np.ceil(extent / cell).astype(np.int64) + 2
    cells = np.floor((known - lo) / cell).astype(np.int64)
    flat = np.ravel_multi_index(cells.T, dims)
    size = int(np.prod(dims))
    count = np.bincount(flat, minlength=size).astype(np.float64)
    grid = np.stack([np.bincount(flat, weights=colour[:, ch], minlength=size) for ch in range(colour.shape[1])], axis=1)
    grid = np.divide(grid, count[:, None], out=np.zeros_like(grid), where=count[:, None] > 0)
    filled = _pyramid_fill(grid.reshape(tuple(dims) + (colour.shape[1],)), np.minimum(count, 1.0).reshape(tuple(dims)))
    # Trilinear read-back with cell centres at integer + 0.5, gathering rows of the flat grid.
    x = (query - lo) / cell - 0.5
    i0 = np.clip(np.floor(x).astype(np.int64), 0, dims - 2)
    fx = np.clip(x - i0, 0.0, 1.0).astype(np.float32)
    base = np.ravel_multi_index(i0.T, dims)
    strides = np.array([dims[1] * dims[2], dims[2], 1])
    flat = filled.reshape(-1, colour.shape[1])
    weights = [(1.0 - fx[:, a], fx[:, a]) for a in range(3)]
    out = np.zeros((len(query), colour.shape[1]), np.float32)
    for corner in range(8):
        bits = [(corner >> a) & 1 for a in range(3)]
        w = weights[0][bits[0]] * weights[1][bits[1]] * weights[2][bits[2]]
        out += flat[base + int(np.dot(bits, strides))] * w[:, None]
    return out


def dilate(color: np.ndarray, known: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Grow the known region of (H,W,C) ``color`` by ``steps`` texels (mean of known 8-neighbours).

    Returns the new colour and known mask; each step touches only the one-texel ring around
    the known region's current border.
    """
    color = np.array(color, dtype=np.float32, copy=True)
    known = np.asarray(known, dtype=bool).copy()
    h, w = known.shape
    offsets = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    for _ in range(steps):
        p = np.pad(known, 1)
        ring = ~known & (p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]
                         | p[:-2, :-2] | p[:-2, 2:] | p[2:, :-2] | p[2:, 2:])
        rows, cols = np.nonzero(ring)
        if not len(rows):
            break
        acc = np.zeros((len(rows), color.shape[2]), np.float32)
        count = np.zeros(len(rows), np.float32)
        for dy, dx in offsets:
            r, c = rows + dy, cols + dx
            inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
            r, c = np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)
            k = known[r, c] & inside
            acc += color[r, c] * k[:, None]
            count += k
        color[rows, cols] = acc / np.maximum(count, 1)[:, None]
        known[rows, cols] = True
    return color, known
