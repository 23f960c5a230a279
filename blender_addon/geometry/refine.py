"""Refinement of hole patches (Liepa 2003): split triangles until the vertex density inside
matches the boundary's, swapping edges to keep the triangulation Delaunay-like.

All patches of a mesh are refined together: the arrays hold every patch at once (they share
no interior edges), so each pass is a handful of numpy operations whatever the hole count.
"""
from __future__ import annotations

import numpy as np

from . import topology
from .rim_trim import ANGLE_TARGET_DEG

DENSITY = np.sqrt(2.0)  # Liepa's density factor alpha


def _interior_edges(faces: np.ndarray, n: int):
    """Edges shared by exactly two consistently oriented faces: (h1, h2) half-edge pairs, keys of all edges."""
    a, b = topology.half_edges(faces)
    groups = topology.edge_groups(faces, n)
    h1, h2 = groups.pairs()
    consistent = a[h1] == b[h2]
    return h1[consistent], h2[consistent], groups.keys


def _corner_angle(p: np.ndarray, q: np.ndarray, apex: np.ndarray) -> np.ndarray:
    u, v = p - apex, q - apex
    cos = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _flip_edges(points: np.ndarray, faces: np.ndarray, locked_keys, gain, max_passes: int):
    """Swap interior edges while ``gain(a, b, c1, c2, faces)`` is positive for them.

    An edge a -> b (face a b c1) / b -> a (face b a c2) becomes c1 - c2. Each pass flips an
    independent set (no face takes part twice, highest gain first) and never creates an edge
    that exists already or is locked. Returns (faces, number of flips).
    """
    faces = np.array(faces, dtype=np.int64)
    n = len(points)
    locked = np.zeros(0, np.int64) if locked_keys is None else np.asarray(locked_keys, np.int64)
    total = 0
    for _ in range(max_passes):
        h1, h2, keys = _interior_edges(faces, n)
        if len(h1) == 0:
            break
        a, b = faces.ravel()[h1], faces.ravel()[h2]
        f1, f2 = h1 // 3, h2 // 3
        c1 = faces[f1, (h1 % 3 + 2) % 3]
        c2 = faces[f2, (h2 % 3 + 2) % 3]
        g = gain(a, b, c1, c2, faces)
        new_keys = topology.edge_keys(c1, c2, n)
        want = (g > 1e-9) & (c1 != c2) & ~np.isin(new_keys, keys) & ~np.isin(new_keys, locked)
        if not want.any():
            break
        cand = np.nonzero(want)[0]
        priority = g[cand] + 1e-12 * np.arange(len(cand)) / max(len(cand), 1)
        best = np.full(len(faces), -np.inf)
        np.maximum.at(best, f1[cand], priority)
        np.maximum.at(best, f2[cand], priority)
        sel = cand[(best[f1[cand]] == priority) & (best[f2[cand]] == priority)]
        _, first = np.unique(new_keys[sel], return_index=True)
        sel = sel[np.sort(first)]
        aa, bb, cc1, cc2 = a[sel], b[sel], c1[sel], c2[sel]
        faces[f1[sel]] = np.stack([aa, cc2, cc1], axis=1)
        faces[f2[sel]] = np.stack([cc2, bb, cc1], axis=1)
        total += len(sel)
    return faces, total


def delaunay_flips(points: np.ndarray, faces: np.ndarray, locked_keys: np.ndarray | None = None,
                   max_passes: int = 100) -> tuple[np.ndarray, int]:
    """Swap interior edges whose opposite angles sum to more than pi, until none is left.

    points : (n, 3); faces : (m, 3) patch faces (their boundary edges are never touched).
    locked_keys : undirected edge keys (``topology.edge_keys`` with n = len(points)) that must
        not be created, e.g. mesh edges outside the patch joining two of its boundary vertices.
    Returns (faces, number of flips).
    """
    def excess(a, b, c1, c2, faces):
        return (_corner_angle(points[a], points[b], points[c1])
                + _corner_angle(points[a], points[b], points[c2]) - np.pi)
    return _flip_edges(points, faces, locked_keys, excess, max_passes)


def split_long_edges(points: np.ndarray, sigma: np.ndarray, faces: np.ndarray, limit: float = 4.0 / 3.0,
                     max_passes: int = 20):
    """Split interior edges longer than ``limit`` times the mean sigma of their ends at the midpoint.

    Patch boundary edges are left alone (they belong to the surrounding mesh). Each pass splits
    an independent set (no face takes part twice). Returns (points, sigma, faces).
    """
    points = np.array(points, dtype=np.float64)
    sigma = np.array(sigma, dtype=np.float64)
    faces = np.array(faces, dtype=np.int64)
    for _ in range(max_passes):
        h1, h2, _ = _interior_edges(faces, len(points))
        a, b = faces.ravel()[h1], faces.ravel()[h2]
        length = np.linalg.norm(points[a] - points[b], axis=1)
        excess = length / (0.5 * (sigma[a] + sigma[b])) - limit
        cand = np.nonzero(excess > 0)[0]
        if len(cand) == 0:
            break
        f1, f2 = h1[cand] // 3, h2[cand] // 3
        priority = excess[cand] + 1e-12 * np.arange(len(cand)) / len(cand)
        best = np.full(len(faces), -np.inf)
        np.maximum.at(best, f1, priority)
        np.maximum.at(best, f2, priority)
        keep = (best[f1] == priority) & (best[f2] == priority)
        sel, f1, f2 = cand[keep], f1[keep], f2[keep]
        aa, bb = a[sel], b[sel]
        c1 = faces[f1, (h1[sel] % 3 + 2) % 3]
        c2 = faces[f2, (h2[sel] % 3 + 2) % 3]
        x = len(points) + np.arange(len(sel))
        points = np.vstack([points, 0.5 * (points[aa] + points[bb])])
        sigma = np.concatenate([sigma, 0.5 * (sigma[aa] + sigma[bb])])
        faces[f1] = np.stack([aa, x, c1], 1)
        faces[f2] = np.stack([bb, x, c2], 1)
        faces = np.vstack([faces, np.stack([x, bb, c1], 1), np.stack([x, aa, c2], 1)])
    return points, sigma, faces


def refine_patches(points: np.ndarray, sigma: np.ndarray, faces: np.ndarray,
                   locked_keys: np.ndarray | None = None, density: float = DENSITY,
                   max_rounds: int = 40, max_vertices: int = 2_000_000, long_edge_limit: float | None = 1.5):
    """Liepa refinement of patch triangles.

    points : (n, 3) patch vertices (boundary vertices first); sigma : (n,) target edge length at
    each vertex (mean length of the mesh edges at a boundary vertex); faces : (m, 3) patch faces.
    A triangle is split at its centroid c when density * |c - v| exceeds both sigma(c) and
    sigma(v) for each of its corners v; sigma(c) is the mean of the corners'.
    Edges still longer than ``long_edge_limit`` times their ends' sigma (chords the triangulation
    drew between boundary vertices) are then split at their midpoints.
    Returns (points, sigma, faces) with new vertices appended.
    """
    points = np.array(points, dtype=np.float64)
    sigma = np.array(sigma, dtype=np.float64)
    faces, _ = delaunay_flips(points, faces, locked_keys)
    n0 = len(points)
    for _ in range(max_rounds):
        corners = points[faces]
        centroid = corners.mean(axis=1)
        s_c = sigma[faces].mean(axis=1)
        reach = density * np.linalg.norm(corners - centroid[:, None, :], axis=2)
        split = np.all(reach > s_c[:, None], axis=1) & np.all(reach > sigma[faces], axis=1)
        if not split.any() or len(points) + int(split.sum()) > max_vertices:
            break
        idx = np.nonzero(split)[0]
        x = len(points) + np.arange(len(idx))
        points = np.vstack([points, centroid[idx]])
        sigma = np.concatenate([sigma, s_c[idx]])
        a, b, c = faces[idx, 0], faces[idx, 1], faces[idx, 2]
        faces = np.vstack([np.delete(faces, idx, axis=0), np.stack([a, b, x], 1), np.stack([b, c, x], 1),
                           np.stack([c, a, x], 1)])
        # locked keys were computed for the original vertex count; keep them comparable
        faces, _ = delaunay_flips(points, faces, _rekey(locked_keys, n0, len(points)))
    if long_edge_limit:
        points, sigma, faces = split_long_edges(points, sigma, faces, long_edge_limit)
        faces, _ = delaunay_flips(points, faces, _rekey(locked_keys, n0, len(points)))
    return points, sigma, faces


def _rekey(keys: np.ndarray | None, n_old: int, n_new: int) -> np.ndarray | None:
    if keys is None or len(keys) == 0:
        return keys
    lo, hi = np.divmod(np.asarray(keys, np.int64), n_old)
    return lo * n_new + hi


def collapse_short_edges(points: np.ndarray, sigma: np.ndarray, faces: np.ndarray, n_fixed: int,
                         limit: float = 0.55, locked_keys: np.ndarray | None = None, max_passes: int = 10,
                         low_valence_limit: float = 0.9, planar: bool = False):
    """Collapse interior edges shorter than ``limit`` times their ends' mean sigma (or than
    ``low_valence_limit`` times it when a free end has valence 3 or 4).

    Only vertices with index >= n_fixed move: an edge between two such vertices collapses to its
    midpoint, an edge from one to a fixed vertex collapses onto the fixed one. An edge collapses
    only when its ends share exactly its two opposite vertices (the link condition, so the patch
    stays a manifold disc) and when no locked edge would be created. Each pass collapses edges
    far enough apart that no face is touched twice. Returns (points, sigma, faces); vertices that
    disappear are dropped and the rest renumbered (fixed vertices keep their indices).
    ``planar``: the points lie in the z = 0 plane, faces counter-clockwise; a collapse that would
    turn a face over (or flatten it) there is not made.
    """
    points = np.array(points, dtype=np.float64)
    sigma = np.array(sigma, dtype=np.float64)
    faces = np.array(faces, dtype=np.int64)
    locked = np.zeros(0, np.int64) if locked_keys is None else np.asarray(locked_keys, np.int64)
    n = len(points)
    for _ in range(max_passes):
        h1, h2, keys = _interior_edges(faces, n)
        a, b = faces.ravel()[h1], faces.ravel()[h2]
        length = np.linalg.norm(points[a] - points[b], axis=1)
        movable = (a >= n_fixed) | (b >= n_fixed)
        mean_sigma = 0.5 * (sigma[a] + sigma[b])
        # free vertices of valence 3 or 4 squeeze their neighbours; they go at a looser limit
        valence = np.bincount(topology.unique_edges(faces).ravel(), minlength=n)
        crowded = ((a >= n_fixed) & (valence[a] <= 4)) | ((b >= n_fixed) & (valence[b] <= 4))
        cand = np.nonzero(movable & ((length < limit * mean_sigma) | (crowded & (length < low_valence_limit * mean_sigma))))[0]
        if len(cand) == 0:
            break
        # the vertex that goes away (src) and the one that stays (dst)
        ca, cb = a[cand], b[cand]
        # the free end goes; between two free ends, the crowded (lower valence) one goes
        a_goes = (ca >= n_fixed) & ((cb < n_fixed) | (valence[ca] <= valence[cb]))
        src = np.where(a_goes, ca, cb)
        dst = np.where(a_goes, cb, ca)
        both_free = (ca >= n_fixed) & (cb >= n_fixed) & (valence[ca] > 4) & (valence[cb] > 4)
        # link condition: exactly two common neighbours
        all_edges = topology.unique_edges(faces)
        nbr_i = np.concatenate([all_edges[:, 0], all_edges[:, 1]])
        nbr_j = np.concatenate([all_edges[:, 1], all_edges[:, 0]])
        order = np.argsort(nbr_i, kind="stable")
        nbr_i, nbr_j = nbr_i[order], nbr_j[order]
        start = np.searchsorted(nbr_i, np.arange(n))
        count = np.bincount(nbr_i, minlength=n)
        adjacency = np.sort(topology.directed_keys(nbr_i, nbr_j, n))
        owner = np.repeat(np.arange(len(cand)), count[src])
        offs = np.arange(count[src].sum()) - np.repeat(np.cumsum(count[src]) - count[src], count[src])
        neighbour = nbr_j[start[src][owner] + offs]
        probe = topology.directed_keys(dst[owner], neighbour, n)
        pos = np.minimum(np.searchsorted(adjacency, probe), len(adjacency) - 1)
        common = np.bincount(owner, weights=(adjacency[pos] == probe), minlength=len(cand))
        # edges the survivor gains must not be locked mesh edges
        gained = topology.edge_keys(dst[owner], neighbour, n)
        bad_gain = np.bincount(owner, weights=np.isin(gained, locked) & (neighbour != dst[owner]),
                               minlength=len(cand))
        ok = (common == 2) & (bad_gain == 0)
        cand, src, dst, both_free = cand[ok], src[ok], dst[ok], both_free[ok]
        if len(cand) == 0:
            break
        # independence: the edge must be the top candidate over every face around both ends
        priority = 1.0 + 1e-9 * np.arange(len(cand)) / len(cand) - length[cand] / length[cand].max()
        vp = np.full(n, -np.inf)
        np.maximum.at(vp, src, priority)
        np.maximum.at(vp, dst, priority)
        fp = vp[faces].max(axis=1)
        region = np.full(n, -np.inf)
        np.maximum.at(region, faces.ravel(), np.repeat(fp, 3))
        sel = (region[src] == priority) & (region[dst] == priority)
        src, dst, both_free = src[sel], dst[sel], both_free[sel]
        if planar:
            keep = _collapses_keep_orientation(points, faces, src, dst, both_free)
            src, dst, both_free = src[keep], dst[keep], both_free[keep]
            if len(src) == 0:
                break
        points[dst[both_free]] = 0.5 * (points[dst[both_free]] + points[src[both_free]])
        target = np.arange(n)
        target[src] = dst
        faces = target[faces]
        alive = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
        faces = faces[alive]
    # drop vanished free vertices, keep fixed ones in place
    used = np.zeros(n, bool)
    used[faces.ravel()] = True
    used[:n_fixed] = True
    remap = np.cumsum(used) - 1
    return points[used], sigma[used], remap[faces]


def _collapses_keep_orientation(points: np.ndarray, faces: np.ndarray, src: np.ndarray, dst: np.ndarray,
                                moved: np.ndarray) -> np.ndarray:
    """(c,) bool: which of these independent collapses (src onto dst; onto their midpoint where
    ``moved``) leave every surviving face counter-clockwise in the z = 0 plane."""
    n = len(points)
    new_xy = points[:, :2].copy()
    new_xy[dst[moved]] = 0.5 * (points[dst[moved], :2] + points[src[moved], :2])
    new_xy[src] = new_xy[dst]
    target = np.arange(n)
    target[src] = dst
    after = target[faces]
    alive = (after[:, 0] != after[:, 1]) & (after[:, 1] != after[:, 2]) & (after[:, 2] != after[:, 0])
    owner = np.full(n, -1, np.int64)
    owner[src] = np.arange(len(src))
    owner[dst[moved]] = np.nonzero(moved)[0]
    touched = owner[faces].max(axis=1)
    p = new_xy[after]
    area2 = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    q = points[faces][:, :, :2]
    before = (q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1]) - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0])
    # a face may shrink, not vanish: keep a tenth of its old area as the least it may have
    bad = alive & (touched >= 0) & (area2 <= 0.1 * np.abs(before))
    keep = np.ones(len(src), bool)
    keep[touched[bad]] = False
    return keep


def improve_patches(points: np.ndarray, sigma: np.ndarray, faces: np.ndarray, n_fixed: int,
                    locked_keys: np.ndarray | None = None, planar: bool = False):
    """Even out edge lengths after the patch took its faired shape: split too-long edges, swap to
    Delaunay, then collapse too-short edges and crowded low-valence vertices.
    locked_keys are keyed with n = n_fixed; ``planar``: the patch lies in the z = 0 plane (no
    collapse may fold it there).
    """
    points, sigma, faces = split_long_edges(points, sigma, faces)
    faces, _ = delaunay_flips(points, faces, _rekey(locked_keys, n_fixed, len(points)))
    points, sigma, faces = collapse_short_edges(points, sigma, faces, n_fixed,
                                                locked_keys=_rekey(locked_keys, n_fixed, len(points)), planar=planar)
    if planar:
        faces, _ = delaunay_flips(points, faces, _rekey(locked_keys, n_fixed, len(points)))
    return points, sigma, faces


def tangential_relaxation(points: np.ndarray, faces: np.ndarray, n_fixed: int, iterations: int = 5,
                          step: float = 0.5) -> np.ndarray:
    """Move free vertices (index >= n_fixed) towards the area-weighted centre of their faces,
    within their tangent planes, which evens out triangle sizes without changing the shape
    beyond second order in the edge length."""
    points = np.array(points, dtype=np.float64)
    n = len(points)
    corner_vertex = faces.ravel()
    free = np.arange(n) >= n_fixed
    for _ in range(iterations):
        tri = points[faces]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        centre = tri.mean(axis=1)
        weight = np.bincount(corner_vertex, weights=np.repeat(area, 3), minlength=n)
        target = np.stack([np.bincount(corner_vertex, weights=np.repeat(area * centre[:, c], 3), minlength=n)
                           for c in range(3)], axis=1) / np.maximum(weight, 1e-300)[:, None]
        normal = np.stack([np.bincount(corner_vertex, weights=np.repeat(cross[:, c], 3), minlength=n)
                           for c in range(3)], axis=1)
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
        move = target - points
        move -= np.einsum("ij,ij->i", move, normal)[:, None] * normal
        ok = free & (weight > 0)
        points[ok] += step * move[ok]
    return points


def _smallest_angle_around(xy: np.ndarray, tri: np.ndarray, p: int, at: np.ndarray) -> float:
    """Smallest angle (deg) of the planar triangles ``tri`` with vertex p placed at ``at``; -1 when
    one of them would turn over or vanish."""
    q = xy[tri]
    q[tri == p] = at
    d1, d2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    if ((d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) <= 0).any():
        return -1.0
    flat = np.c_[q.reshape(-1, 2), np.zeros(q.size // 2)]
    return float(topology.corner_angles(flat, np.arange(len(flat)).reshape(-1, 3)).min())


def relocate_for_angles(points: np.ndarray, faces: np.ndarray, n_fixed: int, target_deg: float = ANGLE_TARGET_DEG,
                        passes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Move free vertices (index >= n_fixed) of triangles with an angle under ``target_deg`` to
    where the smallest angle of their own triangles is largest, among points on the way to the
    centre of their link and to the apex of an equilateral triangle over the edge opposite them
    in their worst triangle (a needle on a short rim edge wants its apex closer and centred).
    Planar patches only (z = 0, faces counter-clockwise); a move never turns a triangle over.
    Only the few vertices of bad triangles are visited, so the Python loop stays short."""
    points = np.array(points, dtype=np.float64)
    faces = np.array(faces, np.int64)
    if len(faces) == 0:
        return points, faces
    points, faces = _split_fixed_needles(points, faces, n_fixed, target_deg)
    order = np.argsort(faces.ravel(), kind="stable")
    starts = np.searchsorted(faces.ravel()[order], np.arange(len(points) + 1))
    for _ in range(passes):
        bad = topology.triangle_min_angles(points, faces) < target_deg
        movers = np.unique(faces[bad][faces[bad] >= n_fixed])
        moved = False
        xy = points[:, :2]
        for p in movers.tolist():
            tri = faces[order[starts[p]:starts[p + 1]] // 3]
            here = xy[p].copy()
            best, best_at = _smallest_angle_around(xy, tri, p, here), None
            k = int(np.argmin(topology.triangle_min_angles(points, tri)))
            a, b = [int(x) for x in tri[k] if x != p]
            mid, edge = 0.5 * (xy[a] + xy[b]), xy[b] - xy[a]
            normal = np.array([-edge[1], edge[0]])
            normal *= np.sign(np.dot(normal, here - mid)) or 1.0
            for goal in (xy[np.unique(tri[tri != p])].mean(axis=0), mid + normal * (np.sqrt(3.0) / 2.0)):
                for t in (0.25, 0.5, 0.75, 1.0):
                    at = here + t * (goal - here)
                    value = _smallest_angle_around(xy, tri, p, at)
                    if value > best + 1e-6:
                        best, best_at = value, at
            if best_at is not None:
                points[p, :2] = best_at
                moved = True
        if not moved:
            break
    return points, faces


def _split_fixed_needles(points, faces, n_fixed, target_deg):
    """Triangles under ``target_deg`` between three fixed vertices (rim to rim) have no vertex to
    move: the longer interior edge at their smallest angle is split at its midpoint (both its
    faces), giving the relocation a free vertex there."""
    angles = topology.corner_angles(points, faces)
    bad = np.flatnonzero((angles.min(axis=1) < target_deg) & (faces < n_fixed).all(axis=1))
    if len(bad) == 0:
        return points, faces
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    where = {(int(x), int(y)): h for h, (x, y) in enumerate(zip(a.tolist(), b.tolist()))}
    used = np.zeros(len(faces), bool)
    new_points, new_faces = [], []
    for f in bad.tolist():
        k = int(np.argmin(angles[f]))
        best = None
        for j in (k, (k + 2) % 3):  # this face's two edges at the apex, as it runs them: x -> y
            x, y = int(faces[f, j]), int(faces[f, (j + 1) % 3])
            across = where.get((y, x))
            if across is None:
                continue  # a rim edge
            length = float(np.linalg.norm(points[x] - points[y]))
            if best is None or length > best[0]:
                best = (length, x, y, 3 * f + j, across)
        if best is None:
            continue
        _, x, y, h1, h2 = best
        f1, f2 = h1 // 3, h2 // 3
        if used[f1] or used[f2]:
            continue
        used[f1] = used[f2] = True
        m = len(points) + len(new_points)
        new_points.append(0.5 * (points[x] + points[y]))
        c1 = int(faces[f1, (h1 % 3 + 2) % 3])  # face f1 runs x -> y -> c1
        c2 = int(faces[f2, (h2 % 3 + 2) % 3])  # face f2 runs y -> x -> c2
        faces[f1] = [x, m, c1]
        faces[f2] = [y, m, c2]
        new_faces += [[m, y, c1], [m, x, c2]]
    if not new_points:
        return points, faces
    return np.vstack([points, new_points]), np.vstack([faces, new_faces])
