"""Surface smoothing: Laplacian, Taubin lambda/mu and bilateral normal filtering, plus the
legacy ``ftype`` presets.

Presets (legacy ``ftype``):
    0  light: 5 Taubin iterations (lambda 0.5, mu -0.51); removes speckle-scale noise and keeps
       volume and features.
    2  aggressive: bilateral normal filtering (8 normal passes, 10 vertex passes), which flattens
       noise while keeping creases such as the lip line, then 10 Taubin iterations.

Boundary vertices stay fixed by default: on an open scan, moving them would pull the outer
border inwards. Vertices move along their normal only (``normal_only``): noise lies across the
surface, and the umbrella operator's tangential part would slide each vertex along it (towards
its neighbours' centre), dragging what belongs to the vertex (colours, UVs) with it.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict
from enum import Enum

import numpy as np

from . import topology
from .boundary import boundary_half_edges
from .sparse import GraphLaplacian


class Method(str, Enum):
    LAPLACIAN = "laplacian"
    TAUBIN = "taubin"
    BILATERAL = "bilateral"


@dataclass(kw_only=True)
class SmoothOptions:
    method: Method | str = Method.TAUBIN
    iterations: int = 10
    lam: float = 0.5  # Laplacian / Taubin shrink step
    mu: float = -0.51  # Taubin inflate step (|mu| > lam; pass-band k = 1/lam + 1/mu = 0.04)
    fix_boundary: bool = True
    normal_iterations: int = 8  # bilateral: normal filtering passes
    normal_sigma: float = 0.35  # bilateral: range sigma on |n_i - n_j|
    then_taubin: int = 0  # extra Taubin iterations after bilateral filtering
    normal_only: bool = True  # move vertices along their normals only (no sliding along the surface)

    def __post_init__(self):
        self.method = Method(self.method)
        if self.iterations < 0:
            raise ValueError(f"iterations={self.iterations} but expected >= 0")
        if self.method is Method.TAUBIN and not self.mu < -self.lam < 0:
            raise ValueError(f"Taubin needs mu < -lam < 0, got lam={self.lam}, mu={self.mu}")


PRESETS = {
    0: SmoothOptions(method=Method.TAUBIN, iterations=5),
    2: SmoothOptions(method=Method.BILATERAL, iterations=10, normal_iterations=8, then_taubin=10),
}


@dataclass(kw_only=True)
class SmoothReport:
    method: str
    iterations: int
    vertices_moved: int
    mean_displacement: float  # mm
    max_displacement: float  # mm

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        return (f"smoothing ({self.method}, {self.iterations} iterations): {self.vertices_moved} vertices moved, "
                f"mean {self.mean_displacement:.4f} mm, max {self.max_displacement:.4f} mm")


def options_for(preset: int | None = None, **overrides) -> SmoothOptions:
    """The options of a legacy ``ftype`` preset (0 light, 2 aggressive), with overrides."""
    if preset is None:
        return SmoothOptions(**overrides)
    if preset not in PRESETS:
        raise ValueError(f"preset (ftype)={preset!r} but expected one of {sorted(PRESETS)}")
    return SmoothOptions(**{**asdict(PRESETS[preset]), **overrides})


def _movable(faces: np.ndarray, n: int, fix_boundary: bool) -> np.ndarray:
    movable = np.zeros(n, bool)
    movable[faces.ravel()] = True
    if fix_boundary and len(faces):
        h = boundary_half_edges(faces, n)
        movable[faces.ravel()[h]] = False
        movable[faces[:, [1, 2, 0]].ravel()[h]] = False
    return movable


def vertex_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,3) unit area-weighted vertex normals (zero for vertices without faces)."""
    cross = topology.face_normals(x, faces, unit=False)
    acc = np.stack([np.bincount(faces.ravel(), weights=np.repeat(cross[:, c], 3), minlength=len(x))
                    for c in range(3)], axis=1)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def along_normals(move: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
    """The part of each move (n,3) along its vertex's normal (all of it when normals is None)."""
    if normals is None:
        return move
    return normals * np.einsum("ij,ij->i", move, normals)[:, None]


def laplacian_steps(vertices: np.ndarray, lap: GraphLaplacian, steps, movable: np.ndarray,
                    faces: np.ndarray | None = None) -> np.ndarray:
    """x += step * (mean of neighbours - x) for each step in turn, only where movable; with
    ``faces`` only the move's component along the current vertex normal."""
    x = vertices.copy()
    for step in steps:
        move = along_normals(lap.umbrella(x), None if faces is None else vertex_normals(x, faces))
        x[movable] += step * move[movable]
    return x


def bilateral_normal_filter(vertices: np.ndarray, faces: np.ndarray, movable: np.ndarray, normal_iterations: int,
                            vertex_iterations: int, normal_sigma: float, normal_only: bool = True) -> np.ndarray:
    """Bilateral filtering of face normals over edge neighbours, then vertices moved to fit
    the filtered normals (Zheng et al. 2011), along their vertex normals with ``normal_only``."""
    n = len(vertices)
    x = vertices.copy()
    h1, h2 = topology.edge_groups(faces, n).pairs()
    f1, f2 = h1 // 3, h2 // 3
    i = np.concatenate([f1, f2, np.arange(len(faces))])
    j = np.concatenate([f2, f1, np.arange(len(faces))])
    tri = x[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(2 * area, 1e-300)[:, None]
    centre = tri.mean(axis=1)
    dist = np.linalg.norm(centre[i] - centre[j], axis=1)
    sigma_s = max(float(dist[dist > 0].mean()) if (dist > 0).any() else 1.0, 1e-12)
    spatial = area[j] * np.exp(-0.5 * (dist / sigma_s) ** 2)
    for _ in range(normal_iterations):
        diff = np.linalg.norm(normal[i] - normal[j], axis=1)
        w = spatial * np.exp(-0.5 * (diff / normal_sigma) ** 2)
        filtered = np.stack([np.bincount(i, weights=w * normal[j, c], minlength=len(faces)) for c in range(3)], 1)
        normal = filtered / np.maximum(np.linalg.norm(filtered, axis=1, keepdims=True), 1e-300)
    corner = faces.ravel()
    valence = np.maximum(np.bincount(corner, minlength=n), 1)
    for _ in range(vertex_iterations):
        centre = x[faces].mean(axis=1)
        # each face pulls its corners onto its plane through its centroid along its filtered normal
        corner_x = x[corner]
        face_n = np.repeat(normal, 3, axis=0)
        face_c = np.repeat(centre, 3, axis=0)
        pull = face_n * np.einsum("ij,ij->i", face_n, face_c - corner_x)[:, None]
        move = np.stack([np.bincount(corner, weights=pull[:, c], minlength=n) for c in range(3)], 1) / valence[:, None]
        move = along_normals(move, vertex_normals(x, faces) if normal_only else None)
        x[movable] += move[movable]
    return x


def smooth(vertices, faces, preset: int | None = None, method: str | None = None, iterations: int | None = None,
           options: SmoothOptions | None = None, **overrides):
    """Smooth a triangle mesh. vertices : (n, 3) mm; faces : (m, 3).

    Give a legacy ``preset`` (ftype 0 or 2), or a ``method`` ("laplacian", "taubin", "bilateral")
    with ``iterations`` and other SmoothOptions fields as keywords, or a full ``options``.
    Returns (vertices (n, 3) float64, SmoothReport); faces are unchanged. Inputs are not modified.
    """
    if options is None:
        if method is not None:
            overrides["method"] = method
        if iterations is not None:
            overrides["iterations"] = iterations
        options = options_for(preset, **overrides)
    x0, faces = topology.as_mesh(vertices, faces)
    n = len(x0)
    if len(faces) == 0:  # nothing connects the vertices: nothing to smooth
        return x0, SmoothReport(method=options.method.value, iterations=options.iterations, vertices_moved=0,
                                mean_displacement=0.0, max_displacement=0.0)
    movable = _movable(faces, n, options.fix_boundary)
    lap = GraphLaplacian.from_edges(n, topology.unique_edges(faces))
    x = x0
    taubin_steps = lambda count: [options.lam, options.mu] * count  # noqa: E731
    along = faces if options.normal_only else None
    if options.method is Method.LAPLACIAN:
        x = laplacian_steps(x, lap, [options.lam] * options.iterations, movable, along)
    elif options.method is Method.TAUBIN:
        x = laplacian_steps(x, lap, taubin_steps(options.iterations), movable, along)
    else:
        x = bilateral_normal_filter(x, faces, movable, options.normal_iterations, options.iterations,
                                    options.normal_sigma, options.normal_only)
        if options.then_taubin:
            x = laplacian_steps(x, lap, taubin_steps(options.then_taubin), movable, along)
    moved = np.linalg.norm(x - x0, axis=1)
    report = SmoothReport(method=options.method.value, iterations=options.iterations,
                          vertices_moved=int((moved > 0).sum()),
                          mean_displacement=float(moved.mean()) if n else 0.0,
                          max_displacement=float(moved.max()) if n else 0.0)
    return x, report
