"""Cut round holes into a mesh (test fixtures, benchmarks, and trimming a region by hand)."""
from __future__ import annotations

import numpy as np

from . import topology


def punch_holes(vertices, faces, centres, diameters) -> np.ndarray:
    """Faces kept after removing every face whose centroid lies within diameter / 2 of a centre.

    vertices : (n, 3) mm; faces : (m, 3); centres : (h, 3) mm; diameters : (h,) mm.
    Returns (k, 3) faces (vertices are left as they are; unused ones stay unreferenced).
    """
    vertices, faces = topology.as_mesh(vertices, faces)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    radius = 0.5 * np.broadcast_to(np.asarray(diameters, dtype=np.float64), (len(centres),))
    centroid = vertices[faces].mean(axis=1)
    keep = np.ones(len(faces), bool)
    for c, r in zip(centres, radius):  # one pass per hole
        keep &= np.einsum("ij,ij->i", centroid - c, centroid - c) > r * r
    return faces[keep]
