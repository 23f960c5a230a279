"""Exact distances from points to a triangle mesh (mm).

The triangles go into a bounding-volume hierarchy (a linear BVH: triangles sorted along a
Morton curve, each node split where its codes first differ, so a node is a compact block of
space). A query descends nearer child first and skips every box farther than the best
triangle found so far; a box's distance is a lower bound for every triangle in it, so the
skipped triangles cannot be closer and the answer is the exact closest triangle (the same
distance brute force over all triangles gives, up to rounding).

Queries run compiled (numba) and in parallel over points; the points are visited in Morton
order so that neighbouring queries walk the same nodes.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

LEAF_TRIANGLES = 4
MORTON_BITS = 21  # per axis: 63-bit codes
# a triangle whose sine of its angle at a is below this is treated as its three edges: the exact
# formula divides by its area, and such a sliver lies within 1e-10 of its edges' length of them
SLIVER_SIN2 = 1e-20
STACK = 160  # >= tree depth: at most 63 bit splits plus log2(triangles) median splits


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float, seed: int = 0):
    """Area-uniform random samples about ``spacing_mm`` apart: ((N, 3) points, (N,) face index).

    Faces are drawn by inverting the cumulative area (the draw ``Generator.choice`` makes with
    these weights) and points placed by two uniforms folded into the triangle; the random numbers
    come from numpy, the millions of searches and interpolations run compiled on every core."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    areas = triangle_areas(vertices, faces)
    n = max(int(np.ceil(areas.sum() / spacing_mm**2)), 1)
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas / areas.sum())
    cdf /= cdf[-1]
    tri = np.empty(n, np.int64)
    _search_right(cdf, rng.random(n), tri)
    u, v = rng.random(n), rng.random(n)
    points = np.empty((n, 3))
    _place_on_triangles(vertices, faces, tri, u, v, points)
    return points, tri


@njit(cache=True, parallel=True)
def _search_right(cdf, x, out):
    """out[i] = the first index whose cdf exceeds x[i] (numpy's searchsorted, side="right"), for x in [0, 1).

    A table of where each of len(cdf) equal steps of [0, 1] starts narrows every search to the few
    entries of three neighbouring steps (the one x falls in and one on either side, so rounding in
    x * steps cannot leave the answer outside); the answer is the same one a search of the whole
    cdf finds, for a fraction of the cache misses."""
    n = len(cdf)
    steps = max(n, 1)
    first = np.empty(steps + 2, np.int64)  # first[k]: entries with cdf <= k / steps
    j = 0
    for k in range(steps + 1):
        edge = k / steps
        while j < n and cdf[j] <= edge:
            j += 1
        first[k] = j
    first[steps + 1] = n
    for i in prange(len(x)):
        k = min(max(int(x[i] * steps), 0), steps - 1)
        lo, hi = first[max(k - 1, 0)], first[k + 2]
        while lo < hi:
            mid = (lo + hi) // 2
            if cdf[mid] <= x[i]:
                lo = mid + 1
            else:
                hi = mid
        out[i] = lo


@njit(cache=True, parallel=True)
def _place_on_triangles(vertices, faces, tri, u, v, out):
    """a + u (b - a) + v (c - a), with (u, v) past the diagonal folded back inside the triangle."""
    for i in prange(len(tri)):
        uu, vv = u[i], v[i]
        if uu + vv > 1:
            uu, vv = 1 - uu, 1 - vv
        f = tri[i]
        for k in range(3):
            a = vertices[faces[f, 0], k]
            out[i, k] = a + uu * (vertices[faces[f, 1], k] - a) + vv * (vertices[faces[f, 2], k] - a)


@njit(cache=True)
def _counting_order(keys, n_keys):
    """The stable permutation sorting integer ``keys`` in [0, n_keys), in linear time."""
    first = np.zeros(n_keys + 1, np.int64)
    for k in keys:
        first[k + 1] += 1
    for k in range(n_keys):
        first[k + 1] += first[k]
    order = np.empty(len(keys), np.int64)
    for i in range(len(keys)):
        order[first[keys[i]]] = i
        first[keys[i]] += 1
    return order


def surface_order(vertices: np.ndarray, faces: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """A visiting order for points lying on faces ``tri`` (as ``sample_surface`` returns them): along a
    Morton curve through the faces' centres. Sorting the faces and then binning the points costs a
    fraction of sorting millions of points' own codes, and keeps neighbouring queries together as well."""
    centres = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64).reshape(-1, 3)].mean(axis=1)
    rank = np.empty(len(centres), np.int64)
    rank[np.argsort(morton_codes(centres, centres.min(axis=0), centres.max(axis=0)), kind="stable")] = np.arange(len(centres))
    return _counting_order(rank[np.asarray(tri, dtype=np.int64)], len(centres))


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points on triangles (a, b, c) to points p, all (N, 3) (Voronoi regions of the triangle).
    Vectorised numpy; the BVH's compiled kernel is a separate scalar form, so each checks the other."""
    ab, ac = b - a, c - a
    d1, d2 = np.einsum("ij,ij->i", ab, p - a), np.einsum("ij,ij->i", ac, p - a)
    d3, d4 = np.einsum("ij,ij->i", ab, p - b), np.einsum("ij,ij->i", ac, p - b)
    d5, d6 = np.einsum("ij,ij->i", ab, p - c), np.einsum("ij,ij->i", ac, p - c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        out = a + ab * (vb / denom)[:, None] + ac * (vc / denom)[:, None]  # inside the face
        edge_bc = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
        edge_ac = a + ac * (d2 / (d2 - d6))[:, None]
        edge_ab = a + ab * (d1 / (d1 - d3))[:, None]
    # the regions are disjoint; later assignments take precedence only where tests overlap at boundaries
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), edge_bc),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), edge_ac),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), edge_ab),
        ((d6 >= 0) & (d5 <= d6), c),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, value in regions:
        out = np.where(mask[:, None], value, out)
    return out


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """21-bit integers -> every third bit of a uint64 (one axis of a Morton code)."""
    x = x.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def morton_codes(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Morton codes of points within the box [lo, hi] (points outside are clamped onto it)."""
    scale = (2**MORTON_BITS - 1) / np.maximum(hi - lo, 1e-300)
    q = np.clip((points - lo) * scale, 0, 2**MORTON_BITS - 1).astype(np.int64)
    return _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))


@njit(cache=True)
def _split(codes, lo, hi):
    """Where [lo, hi) of sorted codes splits: the first code with the highest differing bit set."""
    x = codes[lo] ^ codes[hi - 1]
    if x == 0:
        return (lo + hi) // 2  # identical codes: halve the range
    bit = 63
    while (x >> np.uint64(bit)) & np.uint64(1) == 0:
        bit -= 1
    first, last = lo + 1, hi - 1  # codes[last] has the bit set, codes[lo] has not
    while first < last:
        mid = (first + last) // 2
        if (codes[mid] >> np.uint64(bit)) & np.uint64(1):
            last = mid
        else:
            first = mid + 1
    return first


def visit_order(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, order: np.ndarray | None) -> np.ndarray:
    """``order`` checked to be a permutation of the points, or their Morton order within [lo, hi]."""
    if order is None:
        return np.argsort(morton_codes(points, lo, hi), kind="stable")
    order = np.ascontiguousarray(order, dtype=np.int64)
    if order.shape != (len(points),) or not np.array_equal(np.bincount(order, minlength=len(points)),
                                                           np.ones(len(points), np.int64)):
        raise ValueError("the visiting order must be a permutation of the points")
    return order


@njit(cache=True)
def build_tree(codes, tri_lo, tri_hi, leaf):
    """Nodes over primitives (triangles, points) already in code order, each with its box (lo, hi):
    (range start, end, left child (-1 = leaf), box min, max).
    Children are numbered after their parent, so one backward pass computes every box."""
    n = len(codes)
    cap = max(2 * n, 1)
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    left = np.full(cap, -1, np.int64)
    start[0], end[0] = 0, n
    count = 1
    todo = np.empty(cap, np.int64)
    todo[0] = 0
    top = 1
    while top:
        top -= 1
        i = todo[top]
        if end[i] - start[i] <= leaf:
            continue
        s = _split(codes, start[i], end[i])
        left[i] = count
        start[count], end[count] = start[i], s
        start[count + 1], end[count + 1] = s, end[i]
        todo[top], todo[top + 1] = count, count + 1
        top += 2
        count += 2
    bmin = np.empty((count, 3))
    bmax = np.empty((count, 3))
    for i in range(count - 1, -1, -1):
        if left[i] < 0:
            for k in range(3):
                bmin[i, k], bmax[i, k] = np.inf, -np.inf
            for t in range(start[i], end[i]):
                for k in range(3):
                    bmin[i, k] = min(bmin[i, k], tri_lo[t, k])
                    bmax[i, k] = max(bmax[i, k], tri_hi[t, k])
        else:
            c = left[i]
            for k in range(3):
                bmin[i, k] = min(bmin[c, k], bmin[c + 1, k])
                bmax[i, k] = max(bmax[c, k], bmax[c + 1, k])
    return start[:count].copy(), end[:count].copy(), left[:count].copy(), bmin, bmax


@njit(cache=True, inline="always")
def box_d2(p0, p1, p2, bmin, bmax, i):
    d = 0.0
    g = max(bmin[i, 0] - p0, 0.0, p0 - bmax[i, 0])
    d += g * g
    g = max(bmin[i, 1] - p1, 0.0, p1 - bmax[i, 1])
    d += g * g
    g = max(bmin[i, 2] - p2, 0.0, p2 - bmax[i, 2])
    d += g * g
    return d


@njit(cache=True, inline="always")
def push_children(stack, lower, top, c, dl, dr, best):
    """Push children c and c + 1 of a node (box distances dl, dr) that may hold something nearer than
    ``best``, the farther first so that the nearer one is opened next; returns the new stack top."""
    if dl <= dr:
        if dr < best:
            stack[top], lower[top] = c + 1, dr
            top += 1
        if dl < best:
            stack[top], lower[top] = c, dl
            top += 1
    else:
        if dl < best:
            stack[top], lower[top] = c, dl
            top += 1
        if dr < best:
            stack[top], lower[top] = c + 1, dr
            top += 1
    return top


@njit(cache=True, inline="always")
def _segment_d2(x0, x1, x2, e0, e1, e2):
    """Squared distance from x (relative to the segment's start) to the segment start + [0, 1] e."""
    ee = e0 * e0 + e1 * e1 + e2 * e2
    t = 0.0
    if ee > 0.0:
        t = min(max((x0 * e0 + x1 * e1 + x2 * e2) / ee, 0.0), 1.0)
    y0, y1, y2 = x0 - t * e0, x1 - t * e1, x2 - t * e2
    return y0 * y0 + y1 * y1 + y2 * y2


@njit(cache=True, inline="always")
def _triangle_d2(p0, p1, p2, tri, t):
    """Squared distance from p to triangle t. tri rows: a, ab, ac, ab.ab, ab.ac, ac.ac, sliver flag."""
    x0, x1, x2 = p0 - tri[t, 0], p1 - tri[t, 1], p2 - tri[t, 2]
    b0, b1, b2 = tri[t, 3], tri[t, 4], tri[t, 5]
    c0, c1, c2 = tri[t, 6], tri[t, 7], tri[t, 8]
    if tri[t, 12] != 0.0:
        return min(_segment_d2(x0, x1, x2, b0, b1, b2), _segment_d2(x0, x1, x2, c0, c1, c2),
                   _segment_d2(x0 - b0, x1 - b1, x2 - b2, c0 - b0, c1 - b1, c2 - b2))
    bb, bc, cc = tri[t, 9], tri[t, 10], tri[t, 11]
    d1 = b0 * x0 + b1 * x1 + b2 * x2  # ab.ap
    d2 = c0 * x0 + c1 * x1 + c2 * x2  # ac.ap
    # the same products from b and c: ab.bp, ac.bp, ab.cp, ac.cp
    d3, d4, d5, d6 = d1 - bb, d2 - bc, d1 - bc, d2 - cc
    v, w = 0.0, 0.0
    if d1 <= 0.0 and d2 <= 0.0:
        pass  # vertex a
    elif d3 >= 0.0 and d4 <= d3:
        v = 1.0  # vertex b
    elif d6 >= 0.0 and d5 <= d6:
        w = 1.0  # vertex c
    else:
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)  # edge ab
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)  # edge ac
        elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))  # edge bc
            v = 1.0 - w
        else:
            s = 1.0 / (va + vb + vc)  # inside the face
            v, w = vb * s, vc * s
    y0 = x0 - v * b0 - w * c0
    y1 = x1 - v * b1 - w * c1
    y2 = x2 - v * b2 - w * c2
    return y0 * y0 + y1 * y1 + y2 * y2


@njit(cache=True, parallel=True)
def _query(points, order, start, end, left, bmin, bmax, tri, out_d2, out_tri):
    n = len(order)
    block = 256
    for b in prange((n + block - 1) // block):
        stack = np.empty(STACK, np.int64)
        lower = np.empty(STACK)
        for k in range(b * block, min(n, (b + 1) * block)):
            i = order[k]
            p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
            best, best_t = np.inf, -1
            stack[0], lower[0] = 0, box_d2(p0, p1, p2, bmin, bmax, 0)
            top = 1
            while top:
                top -= 1
                if lower[top] >= best:
                    continue
                node = stack[top]
                c = left[node]
                if c < 0:
                    for t in range(start[node], end[node]):
                        d = _triangle_d2(p0, p1, p2, tri, t)
                        if d < best:
                            best, best_t = d, t
                    continue
                top = push_children(stack, lower, top, c, box_d2(p0, p1, p2, bmin, bmax, c),
                                    box_d2(p0, p1, p2, bmin, bmax, c + 1), best)
            out_d2[i] = best
            out_tri[i] = best_t


class MeshDistance:
    """Exact point-to-surface distances to one mesh; build once, query many times."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(self.faces) == 0:
            raise ValueError("a mesh with no triangles has no distance")
        v = self.vertices[self.faces]
        self.lo, self.hi = v.min(axis=(0, 1)), v.max(axis=(0, 1))
        codes = morton_codes(v.mean(axis=1), self.lo, self.hi)
        self.face_order = np.argsort(codes, kind="stable")
        v = v[self.face_order]
        a, ab, ac = v[:, 0], v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
        bb, bc, cc = (np.einsum("ij,ij->i", x, y) for x, y in ((ab, ab), (ab, ac), (ac, ac)))
        cross2 = np.einsum("ij,ij->i", *(np.cross(ab, ac),) * 2)
        sliver = cross2 <= SLIVER_SIN2 * bb * cc
        self.tri = np.ascontiguousarray(np.column_stack([a, ab, ac, bb, bc, cc, sliver.astype(np.float64)]))
        self.start, self.end, self.left, self.bmin, self.bmax = build_tree(
            codes[self.face_order], np.ascontiguousarray(v.min(axis=1)), np.ascontiguousarray(v.max(axis=1)),
            LEAF_TRIANGLES)

    def query(self, points: np.ndarray, *, return_faces: bool = False, order: np.ndarray | None = None):
        """(N, 3) points -> (N,) exact distance to the surface, mm (and with ``return_faces`` the
        index of a closest face). ``order``: the order to visit the points in, a permutation keeping
        near points together (``surface_order``); the points' Morton order by default. Only the
        speed depends on it."""
        points = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        d2 = np.empty(len(points))
        t = np.empty(len(points), np.int64)
        if len(points):
            order = visit_order(points, self.lo, self.hi, order)
            _query(points, order, self.start, self.end, self.left, self.bmin, self.bmax, self.tri, d2, t)
        d = np.sqrt(d2)
        return (d, self.face_order[t]) if return_faces else d


def _segments_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    e, x = b - a, p - a
    ee = np.einsum("ij,ij->i", e, e)
    t = np.clip(np.einsum("ij,ij->i", x, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
    return np.linalg.norm(x - t[:, None] * e, axis=1)


def brute_force_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, chunk: int = 64) -> np.ndarray:
    """Distance of each point to every triangle, the minimum kept (numpy, for checking MeshDistance);
    zero-area triangles are measured as their three edges."""
    points = np.asarray(points, dtype=np.float64)
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64).reshape(-1, 3)]
    a, b, c = v[:, 0], v[:, 1], v[:, 2]
    ab, ac = b - a, c - a
    cross2 = np.einsum("ij,ij->i", *(np.cross(ab, ac),) * 2)
    flat = cross2 <= SLIVER_SIN2 * np.einsum("ij,ij->i", ab, ab) * np.einsum("ij,ij->i", ac, ac)
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk]
        rep = np.repeat(p, len(v), axis=0)
        tile = lambda x: np.tile(x, (len(p), 1))  # noqa: E731
        with np.errstate(invalid="ignore"):
            d = np.linalg.norm(rep - closest_on_triangles(rep, tile(a), tile(b), tile(c)), axis=1)
        edges = np.minimum.reduce([_segments_distance(rep, tile(x), tile(y)) for x, y in ((a, b), (a, c), (b, c))])
        d = np.where(np.tile(flat, len(p)), edges, d)
        out[s:s + chunk] = d.reshape(len(p), len(v)).min(axis=1)
    return out
