"""Vectorised triangle rasterisation: which pixel centres each triangle covers, with barycentrics.

Every (triangle, pixel of its bounding box) pair is generated at once with ``np.repeat`` (no
loop over triangles or pixels), tested against the triangle's edge functions, and processed in
chunks of a few million candidates to bound memory. Pixel (row i, column j) has its centre at
(j + 0.5, i + 0.5), COLMAP's convention, so image points and pixel indices agree with
:mod:`.cameras`.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

CHUNK = 1 << 22  # candidate pixels per batch: a few hundred MB at most
EDGE_EPS = 1e-6  # texel centres exactly on a shared edge belong to both triangles
SPAN_SLACK = 1e-3  # pixels added to each side of a row's computed span (rounding safety)


@dataclass(frozen=True)
class Fragments:
    """Covered pixel centres of one batch: flat pixel index (k,), triangle (k,), barycentrics (k,3)."""

    pixel: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    outside: np.ndarray | None = None  # (k,) pixels beyond the nearest edge, with ``grow`` > 0


def fragments(xy: np.ndarray, faces: np.ndarray, width: int, height: int, *,
              valid: np.ndarray | None = None, grow: float = 0.0, chunk: int = CHUNK) -> Iterator[Fragments]:
    """Yield batches of the pixel centres covered by each triangle.

    xy: (n,2) vertex positions in pixels; faces: (m,3) vertex indices; valid: optional (m,) bool
    mask of the triangles to draw. Triangle ids in the output index ``faces``. With ``grow`` > 0
    pixel centres up to ``grow`` pixels beyond a triangle's edges are included too, with
    barycentrics extrapolated (outside [0,1]) and their distance beyond the edge in ``outside``.
    """
    xy = np.asarray(xy, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    p0, p1, p2 = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
    lo = np.minimum(np.minimum(p0, p1), p2) - grow
    hi = np.maximum(np.maximum(p0, p1), p2) + grow
    with np.errstate(invalid="ignore"):
        col0 = np.clip(np.ceil(lo[:, 0] - 0.5), 0, width)
        col1 = np.clip(np.floor(hi[:, 0] - 0.5), -1, width - 1)
        row0 = np.clip(np.ceil(lo[:, 1] - 0.5), 0, height)
        row1 = np.clip(np.floor(hi[:, 1] - 0.5), -1, height - 1)
    area2 = (p1[:, 0] - p0[:, 0]) * (p2[:, 1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (p2[:, 0] - p0[:, 0])
    ok = np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1) & (np.abs(area2) > 1e-12)
    if valid is not None:
        ok &= valid
    nx = np.where(ok, col1 - col0 + 1, 0).astype(np.int64)
    ny = np.where(ok, row1 - row0 + 1, 0).astype(np.int64)
    nx[ny <= 0] = 0
    ny[nx <= 0] = 0
    tris = np.nonzero(nx * ny)[0]
    if not len(tris):
        return
    nx, ny, col0, row0 = nx[tris], ny[tris], col0[tris].astype(np.int64), row0[tris].astype(np.int64)
    p0, p1, p2, area2 = p0[tris], p1[tris], p2[tris], area2[tris]
    # Barycentrics as affine functions of the pixel centre: l_k = a_k x + b_k y + c_k.
    inv = 1.0 / area2
    a1, b1 = (p2[:, 1] - p0[:, 1]) * inv, (p0[:, 0] - p2[:, 0]) * inv
    c1 = -(a1 * p0[:, 0] + b1 * p0[:, 1])
    a2, b2 = (p0[:, 1] - p1[:, 1]) * inv, (p1[:, 0] - p0[:, 0]) * inv
    c2 = -(a2 * p0[:, 0] + b2 * p0[:, 1])
    # Pixels per unit of each barycentric (its gradient's length): converts l_k to a distance.
    g1, g2 = np.hypot(a1, b1), np.hypot(a2, b2)
    g0 = np.hypot(a1 + a2, b1 + b2)
    # Per bounding-box row, the x-span where every barycentric is >= -margin (its distance
    # bound with ``grow``): candidates then cover about the triangle's area instead of its box.
    # The span is widened by SPAN_SLACK pixels; the exact test below decides.
    row_tri = np.repeat(np.arange(len(tris)), ny)
    row = row0[row_tri] + (np.arange(len(row_tri)) - np.repeat(np.cumsum(ny) - ny, ny))
    y = row + 0.5
    lo_x = np.full(len(row_tri), -np.inf)
    hi_x = np.full(len(row_tri), np.inf)
    for a_k, b_k, c_k, g_k in ((a1, b1, c1, g1), (a2, b2, c2, g2), (-(a1 + a2), -(b1 + b2), 1.0 - c1 - c2, g0)):
        margin = (grow * g_k if grow > 0 else np.full(len(g_k), EDGE_EPS))[row_tri]
        a_r = a_k[row_tri]
        rest = b_k[row_tri] * y + c_k[row_tri] + margin  # l_k + margin = a_r x + rest >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -rest / a_r
        lo_x = np.where(a_r > 0, np.maximum(lo_x, bound), lo_x)
        hi_x = np.where(a_r < 0, np.minimum(hi_x, bound), hi_x)
        hi_x = np.where((a_r == 0) & (rest < 0), -np.inf, hi_x)
    first = np.maximum(col0[row_tri], np.ceil(lo_x - 0.5 - SPAN_SLACK)).astype(np.int64)
    last = np.minimum(col0[row_tri] + nx[row_tri] - 1, np.floor(np.clip(hi_x, -1e18, 1e18) - 0.5 + SPAN_SLACK))
    counts = np.maximum(last.astype(np.int64) - first + 1, 0)
    ends = np.cumsum(counts)
    if not len(ends) or ends[-1] == 0:
        return
    starts = ends - counts
    cuts = np.searchsorted(ends, np.arange(chunk, int(ends[-1]), chunk), side="left")
    bounds = np.unique(np.concatenate([[0], cuts + 1, [len(row_tri)]]))
    for a, b in zip(bounds[:-1], bounds[1:]):
        c = counts[a:b]
        local_row = np.repeat(np.arange(a, b), c)
        col = first[local_row] + (np.arange(int(c.sum()), dtype=np.int64) - np.repeat(starts[a:b] - starts[a], c))
        local_tri = row_tri[local_row]
        x, yy = col + 0.5, y[local_row]
        l1 = a1[local_tri] * x + b1[local_tri] * yy + c1[local_tri]
        l2 = a2[local_tri] * x + b2[local_tri] * yy + c2[local_tri]
        l0 = 1.0 - l1 - l2
        outside = None
        if grow > 0:
            outside = np.maximum(np.maximum(-l0 / g0[local_tri], -l1 / g1[local_tri]), -l2 / g2[local_tri])
            inside = outside <= grow
        else:
            inside = (l0 >= -EDGE_EPS) & (l1 >= -EDGE_EPS) & (l2 >= -EDGE_EPS)
        if not inside.any():
            continue
        bary = np.stack([l0[inside], l1[inside], l2[inside]], axis=1).astype(np.float32)
        if grow > 0:
            outside = outside[inside].astype(np.float32)
        else:
            np.clip(bary, 0.0, 1.0, out=bary)
        yield Fragments(pixel=row[local_row[inside]] * width + col[inside],
                        triangle=tris[local_tri[inside]].astype(np.int32), bary=bary, outside=outside)


def depth_buffer(xy: np.ndarray, depth: np.ndarray, faces: np.ndarray, width: int, height: int, *,
                 near: float = 1e-9, chunk: int = CHUNK) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer: ((H,W) float32 depth, inf where empty; (H,W) int32 front triangle, -1 where empty).

    xy: (n,2) projected vertices in pixels, depth: (n,) z of each vertex; triangles with a
    vertex closer than ``near`` are skipped. Depth is interpolated as 1/z (exact under
    perspective projection).
    """
    faces = np.asarray(faces, dtype=np.int64)
    depth = np.asarray(depth, dtype=np.float64)
    valid = (depth[faces] > near).all(axis=1)
    inv_z = np.where(depth > near, 1.0 / np.maximum(depth, near), 0.0)
    zbuf = np.full(width * height, np.inf, dtype=np.float64)
    front = np.full(width * height, -1, dtype=np.int32)
    for frag in fragments(xy, faces, width, height, valid=valid, chunk=chunk):
        iz = (frag.bary * inv_z[faces[frag.triangle]]).sum(axis=1)
        z = 1.0 / iz
        np.minimum.at(zbuf, frag.pixel, z)
        won = z <= zbuf[frag.pixel]
        front[frag.pixel[won]] = frag.triangle[won]
    return zbuf.astype(np.float32).reshape(height, width), front.reshape(height, width)


def coverage(xy: np.ndarray, faces: np.ndarray, width: int, height: int, *, border: np.ndarray | None = None,
             grow: float = 0.0, chunk: int = CHUNK) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Non-overlapping 2D layouts (a UV atlas): every covered pixel once.

    Returns (k,) flat pixel indices (sorted), (k,) int32 triangle, (k,3) float32 barycentrics; a
    pixel centre on an edge shared by two triangles is kept for one of them. With ``grow`` > 0,
    pixels within ``grow`` of a ``border`` triangle ((m,) bool: those on a chart's outline) but
    inside none are added too, given to the nearest such triangle with extrapolated
    barycentrics, so that lookups straddling a chart's edge read real surface colour.
    """
    owner = np.full(width * height, -1, dtype=np.int32)
    bary_img = np.zeros((width * height, 3), dtype=np.float32)
    for frag in fragments(xy, faces, width, height, chunk=chunk):
        owner[frag.pixel] = frag.triangle
        bary_img[frag.pixel] = frag.bary
    if grow > 0 and border is not None and border.any():
        best = np.full(width * height, np.inf, dtype=np.float32)
        best[owner >= 0] = -1.0  # inside a triangle: never given away
        for frag in fragments(xy, faces, width, height, valid=border, grow=grow, chunk=chunk):
            out = np.maximum(frag.outside, 0.0)
            np.minimum.at(best, frag.pixel, out)
            held = best[frag.pixel]
            won = (held >= 0) & (out <= held)
            owner[frag.pixel[won]] = frag.triangle[won]
            bary_img[frag.pixel[won]] = frag.bary[won]
    pixel = np.flatnonzero(owner >= 0)
    return pixel, owner[pixel], bary_img[pixel]
