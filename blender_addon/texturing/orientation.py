"""Which side of the surface faces out: a consistent winding per piece, its sign from the cameras.

A reconstruction's mesh need not wind its triangles consistently, nor outwards (the generator's
ground truth winds them inwards). Front-facing tests need both, so the winding is first made
consistent across every edge two triangles share (a parity union-find over the faces' two
orientations), and each connected piece is then turned so that the triangles the cameras see
first, pixel by pixel, face those cameras: a camera can only see the outside.
"""
from __future__ import annotations

import numpy as np

from ..geometry import topology
from .visibility import DepthMap


def consistent_winding(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """((m,) bool: reverse this face for a consistent winding, (m,) label of its piece).

    Two faces sharing a manifold edge agree when they run it in opposite directions. Node 2f + s
    stands for face f turned (s = 1) or not; an agreeing pair joins (f,s) with (g,s), a disagreeing
    one (f,s) with (g,1-s), and each piece's two sheets get two labels: faces in the sheet with the
    larger label are reversed. A non-orientable piece (one sheet) is left as it is."""
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    if m == 0:
        return np.zeros(0, bool), np.zeros(0, np.int64)
    a, _ = topology.half_edges(faces)
    h1, h2 = topology.edge_groups(faces, n_vertices).pairs()
    f1, f2 = h1 // 3, h2 // 3
    disagree = (a[h1] == a[h2]).astype(np.int64)
    pairs = np.concatenate([np.stack([2 * f1, 2 * f2 + disagree], 1), np.stack([2 * f1 + 1, 2 * f2 + 1 - disagree], 1)])
    label = topology.connected_components(2 * m, pairs)
    straight, turned = label[0::2], label[1::2]
    piece = np.minimum(straight, turned)
    return straight > turned, piece


def oriented_faces(vertices: np.ndarray, faces: np.ndarray, depth_maps: list[DepthMap]) -> tuple[np.ndarray, dict]:
    """The faces (m,3) wound consistently and outwards (towards the cameras), and what was done:
    {"reversed_for_consistency", "pieces", "pieces_turned", "pieces_unseen"}.

    Each piece's sign is a vote over the pixels of every depth map: a pixel whose front triangle
    faces its camera votes for the winding, one facing away votes against it."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    flip, piece = consistent_winding(faces, len(vertices))
    out = np.where(flip[:, None], faces[:, ::-1], faces)
    normal = topology.face_normals(vertices, out, unit=False)
    centroid = vertices[out].mean(axis=1)
    _, piece_index = np.unique(piece, return_inverse=True)
    n_pieces = int(piece_index.max()) + 1 if len(piece_index) else 0
    vote = np.zeros(n_pieces)
    for dm in depth_maps:
        tri = dm.triangle.ravel()
        tri = tri[tri >= 0]
        facing = np.einsum("ij,ij->i", normal[tri], dm.camera.centre - centroid[tri])
        vote += np.bincount(piece_index[tri], weights=np.sign(facing), minlength=n_pieces)
    turn = vote < 0
    out = np.where(turn[piece_index][:, None], out[:, ::-1], out)
    return out, {"reversed_for_consistency": int(flip.sum()), "pieces": n_pieces, "pieces_turned": int(turn.sum()),
                 "pieces_unseen": int((vote == 0).sum())}
