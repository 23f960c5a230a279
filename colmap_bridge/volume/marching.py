"""Iso-surfaces of sampled scalar fields as closed triangle meshes (marching tetrahedra).

Each cube cell is split into the six tetrahedra of its Kuhn triangulation (all sharing the
diagonal from corner 0 to corner 7). That split is the same in every cell and matches across
shared faces, and a tetrahedron has no ambiguous case, so the surface is watertight and
manifold by construction, which the lookup-table marching cubes does not guarantee. Vertices
lie on cell edges, interpolated linearly; a vertex is identified by its edge (lower node's key
and direction), so neighbouring cells share it exactly.

Corner ``c`` of a cell (0..7) sits at offset ``(c & 1, c >> 1 & 1, c >> 2 & 1)``.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

# the six tetrahedra: corner paths 0 -> 1<<a -> 1<<a | 1<<b -> 7
_TETS = np.array([[0, 1 << a, (1 << a) | (1 << b), 7] for a, b in
                  ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))], dtype=np.int64)
_OFFSETS = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)


@njit(cache=True)
def _tet_triangles(n_in: int) -> int:
    if n_in == 0 or n_in == 4:
        return 0
    return 2 if n_in == 2 else 1


@njit(cache=True, parallel=True)
def _count(values, iso, tets):
    m = values.shape[0]
    counts = np.zeros(m, np.int64)
    for i in prange(m):
        total = 0
        for k in range(6):
            n_in = 0
            for q in range(4):
                if values[i, tets[k, q]] > iso:
                    n_in += 1
            total += _tet_triangles(n_in)
        counts[i] = total
    return counts


@njit(cache=True)
def _vertex(i, a, b, values, keys, origins, h, iso, offsets, out_pos, out_key, slot):
    """Crossing on cell ``i``'s edge between corners ``a`` and ``b`` (one inside, one outside)."""
    lo, hi = (a, b) if (a & b) == a else (b, a)
    fa, fb = values[i, a], values[i, b]
    t = (iso - fa) / (fb - fa)
    t = min(max(t, 1e-4), 1.0 - 1e-4)
    for d in range(3):
        pa = origins[i, d] + offsets[a, d] * h
        pb = origins[i, d] + offsets[b, d] * h
        out_pos[slot, d] = pa + t * (pb - pa)
    out_key[slot] = keys[i, lo] * 8 + (lo ^ hi)


@njit(cache=True)
def _emit(i, values, keys, origins, h, iso, offsets, out_pos, out_key, base, inner, outer):
    """One triangle from three edges ``(inner[e], outer[e])``, wound so its normal points outwards."""
    for e in range(3):
        _vertex(i, inner[e], outer[e], values, keys, origins, h, iso, offsets, out_pos, out_key, base + e)
    p0 = out_pos[base]
    ux, uy, uz = out_pos[base + 1, 0] - p0[0], out_pos[base + 1, 1] - p0[1], out_pos[base + 1, 2] - p0[2]
    vx, vy, vz = out_pos[base + 2, 0] - p0[0], out_pos[base + 2, 1] - p0[1], out_pos[base + 2, 2] - p0[2]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    # outwards: from the inside corners towards the outside ones
    dx = dy = dz = 0.0
    for e in range(3):
        dx += offsets[outer[e], 0] - offsets[inner[e], 0]
        dy += offsets[outer[e], 1] - offsets[inner[e], 1]
        dz += offsets[outer[e], 2] - offsets[inner[e], 2]
    if nx * dx + ny * dy + nz * dz < 0:
        for d in range(3):
            tmp = out_pos[base + 1, d]
            out_pos[base + 1, d] = out_pos[base + 2, d]
            out_pos[base + 2, d] = tmp
        tk = out_key[base + 1]
        out_key[base + 1] = out_key[base + 2]
        out_key[base + 2] = tk


@njit(cache=True, parallel=True)
def _fill(values, keys, origins, h, iso, tets, offsets, starts, out_pos, out_key):
    m = values.shape[0]
    for i in prange(m):
        tri = starts[i]
        inner = np.empty(3, np.int64)
        outer = np.empty(3, np.int64)
        ins = np.empty(4, np.int64)
        outs = np.empty(4, np.int64)
        for k in range(6):
            n_in = 0
            n_out = 0
            for q in range(4):
                c = tets[k, q]
                if values[i, c] > iso:
                    ins[n_in] = c
                    n_in += 1
                else:
                    outs[n_out] = c
                    n_out += 1
            if n_in == 0 or n_in == 4:
                continue
            if n_in == 1 or n_in == 3:
                lone_inside = n_in == 1
                for e in range(3):
                    if lone_inside:
                        inner[e] = ins[0]
                        outer[e] = outs[e]
                    else:
                        inner[e] = ins[e]
                        outer[e] = outs[0]
                _emit(i, values, keys, origins, h, iso, offsets, out_pos, out_key, 3 * tri, inner, outer)
                tri += 1
            else:
                a, b = ins[0], ins[1]
                c, d = outs[0], outs[1]
                # quad a-c, a-d, b-d, b-c as two triangles
                inner[0], outer[0] = a, c
                inner[1], outer[1] = a, d
                inner[2], outer[2] = b, d
                _emit(i, values, keys, origins, h, iso, offsets, out_pos, out_key, 3 * tri, inner, outer)
                tri += 1
                inner[0], outer[0] = a, c
                inner[1], outer[1] = b, d
                inner[2], outer[2] = b, c
                _emit(i, values, keys, origins, h, iso, offsets, out_pos, out_key, 3 * tri, inner, outer)
                tri += 1


def march_cells(origins: np.ndarray, h: float, values: np.ndarray, keys: np.ndarray, iso: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
    """Mesh of ``{value > iso}``'s boundary over the given cells.

    ``origins`` (M, 3): each cell's corner 0 (mm); ``h``: cell size; ``values`` (M, 8): the field at
    each cell's corners; ``keys`` (M, 8) int64: a global id per corner node (the same node has the
    same id and value in every cell). Returns (vertices (N, 3), faces (F, 3)) with faces wound so
    their normals point from the inside (value > iso) out. The mesh is closed where the cells cover
    every sign change.
    """
    origins = np.ascontiguousarray(origins, dtype=np.float64)
    values = np.ascontiguousarray(values, dtype=np.float64)
    keys = np.ascontiguousarray(keys, dtype=np.int64)
    if len(values) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    counts = _count(values, float(iso), _TETS)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    total = int(counts.sum())
    pos = np.empty((3 * total, 3))
    ekey = np.empty(3 * total, np.int64)
    _fill(values, keys, origins, float(h), float(iso), _TETS, _OFFSETS, starts, pos, ekey)
    uniq, first, inverse = np.unique(ekey, return_index=True, return_inverse=True)
    return pos[first], inverse.reshape(-1, 3).astype(np.int64)


def march_grid(values: np.ndarray, origin: np.ndarray, h: float, iso: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Mesh of ``{value > iso}``'s boundary for a dense grid of samples ``values[i, j, k]`` at
    ``origin + (i, j, k) * h``. Samples on the grid's faces should be outside for a closed mesh."""
    v = np.asarray(values, dtype=np.float64)
    nx, ny, nz = v.shape
    inside = v > iso
    c = inside[:-1, :-1, :-1].astype(np.int8)
    mixed = np.zeros(c.shape, bool)
    for ox, oy, oz in _OFFSETS[1:]:
        mixed |= inside[ox:nx - 1 + ox, oy:ny - 1 + oy, oz:nz - 1 + oz] != inside[:-1, :-1, :-1]
    cells = np.argwhere(mixed)
    corner = cells[:, None, :] + _OFFSETS[None]
    vals = v[corner[..., 0], corner[..., 1], corner[..., 2]]
    keys = (corner[..., 0] * ny + corner[..., 1]) * nz + corner[..., 2]
    return march_cells(np.asarray(origin, dtype=np.float64) + cells * h, h, vals, keys, iso)


def edges_shared_twice(faces: np.ndarray) -> bool:
    """True when every edge of the mesh has exactly two faces, once in each direction (closed, oriented)."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    fwd = directed[:, 0] * n + directed[:, 1]
    if len(np.unique(fwd)) != len(fwd):
        return False
    rev = np.sort(directed[:, 1] * n + directed[:, 0])
    return bool(np.array_equal(np.sort(fwd), rev))
