"""Hole patches over a plane: the hole and the surface around it seen as a height field.

A scan's hole is small against the surface's curvature, so the hole and the faces around it are
a height field over the plane their normals face. There the patch is meshed in two dimensions,
where Delaunay edge swaps and smoothing give well-shaped triangles and can never fold the patch,
and its heights come from the thin-plate (bi-Laplace) equation with the surrounding scan's
heights fixed: a surface that is quadratic over the plane (a sphere, a cheek, the ridge of a
nose over a few millimetres) is continued as it is, where fairing the 3D positions flattens
every curved patch towards its rim's mean plane and leaves it inside a convex surface.

Holes that are not height fields (the projected loop crosses itself, a face around it turns
away from the plane) are left to the spatial patching of :mod:`.holes`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import topology
from .fairing import fair_heights

MIN_RING_COS = 0.2  # faces around a hole tilted beyond ~78 degrees from its plane: not a height field


@dataclass(frozen=True)
class PlaneFrame:
    """origin (3,) and axes (3,3) whose rows are the plane's directions u, v and its normal."""

    origin: np.ndarray
    axes: np.ndarray

    def to_plane(self, points: np.ndarray) -> np.ndarray:
        """(n,3) world points -> (n,3) (u, v, height)."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.axes.T

    def to_world(self, uvh: np.ndarray) -> np.ndarray:
        return np.asarray(uvh, dtype=np.float64) @ self.axes + self.origin


def hole_frame(vertices: np.ndarray, loop: np.ndarray, ring_faces: np.ndarray) -> PlaneFrame:
    """The plane of a hole: the area-weighted mean normal of the faces around it, through the
    loop's centroid."""
    normal = topology.face_normals(vertices, ring_faces, unit=False).sum(axis=0)
    length = np.linalg.norm(normal)
    normal = normal / length if length > 0 else np.array([0.0, 0.0, 1.0])
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    return PlaneFrame(origin=vertices[loop].mean(axis=0), axes=np.stack([u, np.cross(normal, u), normal]))


def _signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _crosses_itself(xy: np.ndarray) -> bool:
    """Whether any two non-neighbouring edges of the closed polygon (n,2) meet (touching counts)."""
    n = len(xy)
    if n < 4:
        return False
    a, b = xy, np.roll(xy, -1, axis=0)
    i, j = np.triu_indices(n, 2)
    keep = ~((i == 0) & (j == n - 1))  # the first and last edges share a vertex
    i, j = i[keep], j[keep]

    def orient(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    d1, d2 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
    d3, d4 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
    return bool(np.any((d1 * d2 <= 0) & (d3 * d4 <= 0)))


def is_height_field(frame: PlaneFrame, vertices: np.ndarray, loop: np.ndarray, ring_faces: np.ndarray) -> bool:
    """The loop projects to a simple polygon running counter-clockwise (hole order) and every face
    around it faces the plane's side, not folded over in projection."""
    uv = frame.to_plane(vertices[loop])[:, :2]
    if len(np.unique(loop)) != len(loop) or _signed_area(uv) <= 0 or _crosses_itself(uv):
        return False
    n = topology.face_normals(vertices, ring_faces)
    return bool((n @ frame.axes[2] > MIN_RING_COS).all())


@dataclass(frozen=True)
class HeightProblem:
    """Everything the heights of a batch of planar patches depend on.

    plane (n_loop + r, 3): (u, v, height) of every hole's loop vertices (in patch order) followed
    by its outer ring vertices, each in its own hole's frame; ring_faces (k,3): the faces around
    the loops, indexing that array (ring vertices at n_loop + j)."""

    plane: np.ndarray
    ring_faces: np.ndarray
    n_loop: int


def height_problem(vertices: np.ndarray, faces: np.ndarray, loops: list[np.ndarray],
                   frames: list[PlaneFrame]) -> HeightProblem:
    """Copies of each hole's loop and surrounding one-ring in its own plane frame (a vertex near
    two holes gets one copy per hole, so the holes' systems stay apart)."""
    n = len(vertices)
    loop_part, ring_part, ring_faces = [], [], []
    n_loop = sum(len(l) for l in loops)
    loop_offset, ring_offset = 0, n_loop
    for loop, frame in zip(loops, frames):
        in_loop = np.zeros(n, bool)
        in_loop[loop] = True
        around = faces[in_loop[faces].any(axis=1)]
        others = np.setdiff1d(np.unique(around), loop)
        local = np.full(n, -1, np.int64)
        local[loop] = loop_offset + np.arange(len(loop))
        local[others] = ring_offset + np.arange(len(others))
        loop_part.append(frame.to_plane(vertices[loop]))
        ring_part.append(frame.to_plane(vertices[others]))
        ring_faces.append(local[around])
        loop_offset += len(loop)
        ring_offset += len(others)
    plane = np.vstack(loop_part + ring_part) if loops else np.zeros((0, 3))
    return HeightProblem(plane=plane, ring_faces=np.vstack(ring_faces) if ring_faces else np.zeros((0, 3), np.int64),
                         n_loop=n_loop)


def lift(problem: HeightProblem, points: np.ndarray, patch_faces: np.ndarray, order: int = 2
         ) -> tuple[np.ndarray, int]:
    """Heights for the new patch vertices (index >= n_loop of ``points``, (p,3) plane coordinates
    whose third column is ignored): the bi-Laplace (``order`` 2; 1: Laplace) solution with the
    loops' and rings' heights fixed, on the planar mesh of patch and ring faces. Returns (points
    with heights, iterations)."""
    n_loop, n_new = problem.n_loop, len(points) - problem.n_loop
    n_ring = len(problem.plane) - n_loop
    # one vertex array: loops, new vertices, rings
    uv = np.vstack([problem.plane[:n_loop, :2], points[n_loop:, :2], problem.plane[n_loop:, :2]])
    height = np.concatenate([problem.plane[:n_loop, 2], np.zeros(n_new), problem.plane[n_loop:, 2]])
    to_all = np.concatenate([np.arange(n_loop), n_loop + n_new + np.arange(n_ring)])
    faces = np.vstack([patch_faces, to_all[problem.ring_faces]])
    free = n_loop + np.arange(n_new)
    solved, iterations = fair_heights(uv, height, faces, free, order)
    out = np.array(points, dtype=np.float64)
    out[:n_loop, 2] = problem.plane[:n_loop, 2]
    out[n_loop:, 2] = solved[free]
    return out, iterations
