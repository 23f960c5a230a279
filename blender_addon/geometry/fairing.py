"""Fairing: move free vertices so the surface is as smooth as its fixed surroundings allow.

order 1 solves the Laplace equation (membrane, meets the surroundings with C0 continuity);
order 2 solves the bi-Laplace equation (thin plate, C1: the tangent planes of the fixed ring
carry into the patch). Weights are uniform (graph umbrella) or cotangent (the discrete
Laplace-Beltrami operator, which follows the shape of uneven surrounding triangles better; its
weights come from the current positions and are kept positive). The fixed ring must include
the one-ring of the boundary for order 2.
"""
from __future__ import annotations

import numpy as np

from . import topology
from .sparse import CooMatrix, GraphLaplacian, conjugate_gradient


WEIGHTS = ("uniform", "cotangent")


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(e, 2) edges and their cotangent weights (cot a + cot b) / 2, clamped to stay positive."""
    edges = topology.unique_edges(faces)
    n = len(vertices)
    keys = topology.edge_keys(edges[:, 0], edges[:, 1], n)
    w = np.zeros(len(edges))
    v = vertices[faces]
    for k in range(3):  # the corner k is opposite the edge (k+1, k+2)
        u1 = v[:, (k + 1) % 3] - v[:, k]
        u2 = v[:, (k + 2) % 3] - v[:, k]
        # slivers would give unbounded weights; 1e3 is an angle of about 0.06 degrees
        cot = np.clip(np.einsum("ij,ij->i", u1, u2) / np.maximum(np.linalg.norm(np.cross(u1, u2), axis=1), 1e-300),
                      -1e3, 1e3)
        idx = np.searchsorted(keys, topology.edge_keys(faces[:, (k + 1) % 3], faces[:, (k + 2) % 3], n))
        np.add.at(w, idx, 0.5 * cot)
    return edges, np.maximum(w, 1e-2 * max(float(np.median(w)), 1e-12))


def _fair(values: np.ndarray, positions: np.ndarray, faces: np.ndarray, free: np.ndarray, order: int,
          weights: str, mass: str, tol: float, max_iterations: int, start: str) -> tuple[np.ndarray, int]:
    """Values (n,c) where the ``free`` vertices solve L^order-type equations on the mesh ``faces``
    whose weights come from ``positions`` (n,3): order 1 L x = 0; order 2 L M^-1 L x = 0, with M the
    vertices' summed weights (``mass`` "degree": the umbrella operator) or their lumped barycentric
    areas ("area": the Laplace-Beltrami operator). ``start``: "values" (the free values given) or
    "mean" (the fixed values' mean) for the conjugate gradients."""
    if order not in (1, 2):
        raise ValueError(f"order={order} but expected 1 (Laplacian) or 2 (bi-Laplacian)")
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r} but expected one of {WEIGHTS}")
    values = np.array(values, dtype=np.float64)
    free = np.unique(np.asarray(free, dtype=np.int64))
    faces = np.asarray(faces, dtype=np.int64)
    if len(free) == 0 or len(faces) == 0:
        return values, 0
    used, local_faces = np.unique(faces.ravel(), return_inverse=True)
    local_faces = local_faces.reshape(-1, 3)
    n = len(used)
    free_local = np.searchsorted(used, free)
    if np.any(free_local >= n) or np.any(used[np.minimum(free_local, n - 1)] != free):
        raise ValueError("every free vertex must belong to one of the given faces")
    if weights == "cotangent":
        edges, w = cotangent_weights(positions[used], local_faces)
        rows = np.concatenate([edges[:, 0], edges[:, 1]])
        cols = np.concatenate([edges[:, 1], edges[:, 0]])
        ww = np.concatenate([w, w])
        deg = np.bincount(rows, weights=ww, minlength=n)
        K = CooMatrix.build(np.concatenate([rows, np.arange(n)]), np.concatenate([cols, np.arange(n)]),
                            np.concatenate([ww, -deg]), (n, n))
    else:
        lap = GraphLaplacian.from_edges(n, topology.unique_edges(local_faces))
        K = CooMatrix.laplacian(lap)
        deg = lap.degree
    if mass == "area":
        area = topology.face_areas(positions[used], local_faces)
        deg = np.bincount(local_faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    # order 1: -K (positive definite on the free block); order 2: K D^-1 K, symmetric because the
    # operator D^-1 K is multiplied by D
    M = K.scale_rows(-np.ones(n)) if order == 1 else K @ K.scale_rows(1.0 / np.maximum(deg, 1e-300))
    x = values[used].reshape(n, -1)
    is_free = np.zeros(n, bool)
    is_free[free_local] = True
    fixed_local = np.nonzero(~is_free)[0]
    A = M.select(free_local, free_local)
    b = -M.select(free_local, fixed_local)(x[fixed_local])
    x0 = x[free_local] if start == "values" else np.broadcast_to(
        x[fixed_local].mean(axis=0) if len(fixed_local) else 0.0, (len(free_local), x.shape[1])).copy()
    u, iterations = conjugate_gradient(A, b, x0, 1.0 / A.diagonal(), tol, max_iterations)
    values[free] = u.reshape(values[free].shape)
    return values, iterations


def fair(vertices: np.ndarray, faces: np.ndarray, free: np.ndarray, order: int = 2,
         tol: float = 1e-9, max_iterations: int = 5000, weights: str = "uniform") -> tuple[np.ndarray, int]:
    """New (n, 3) vertices where the ``free`` vertex indices solve Delta^order x = 0.

    faces : (m, 3) every face touching a free vertex or a vertex adjacent to one (the rest of the
        mesh does not influence the solution and may be left out).
    Returns (vertices, CG iterations).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    return _fair(vertices, vertices, faces, free, order, weights, "degree", tol, max_iterations, "values")


def fair_heights(uv: np.ndarray, heights: np.ndarray, faces: np.ndarray, free: np.ndarray, order: int = 2,
                 tol: float = 1e-10, max_iterations: int = 5000) -> tuple[np.ndarray, int]:
    """Heights (n,) over a planar mesh (uv (n,2), faces (m,3)) where the ``free`` vertices solve the
    thin-plate equation L M^-1 L h = 0 (``order`` 2; 1: the membrane, L h = 0) and the others keep theirs.

    L is the cotangent Laplacian of the planar mesh and M its lumped (barycentric) area: the
    discrete Laplace operator of the plane, under which quadratic height functions have a
    constant Laplacian and so are reproduced, up to the discretisation, from the fixed heights.
    The faces must include every face touching a free vertex or a vertex next to one.
    Returns (heights, CG iterations).
    """
    flat = np.hstack([np.asarray(uv, dtype=np.float64), np.zeros((len(uv), 1))])
    return _fair(np.asarray(heights, dtype=np.float64), flat, faces, free, order, "cotangent", "area", tol,
                 max_iterations, "mean")


def harmonic_fill(values: np.ndarray, faces: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Per-vertex values (n, c) (colours, weights) for the ``free`` vertices, interpolated from
    the fixed vertices of ``faces`` by the graph Laplace equation: each free value is the mean of
    its neighbours', so a patch takes the colours of its rim and blends them inwards.
    Returns a new (n, c) float64 array; free vertices no face reaches keep their values."""
    values = np.asarray(values, dtype=np.float64)
    free = np.intersect1d(np.asarray(free, dtype=np.int64), np.asarray(faces).ravel())
    if len(free) == 0:
        return values.copy()
    # uniform weights make the operator depend on connectivity only, so positions are not needed
    out, _ = fair(values, faces, free, order=1, weights="uniform")
    return out
