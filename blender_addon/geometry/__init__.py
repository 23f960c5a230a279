"""Mesh geometry for scans, pure numpy (runs inside Blender, which ships no scipy).

Public API (lengths in mm, vertices (n, 3) float, faces (m, 3) int triangles; inputs are never
modified, results are new arrays):

``find_boundary_loops(faces, n_vertices=None) -> list[np.ndarray]``
    Ordered boundary loops (vertex indices, "hole order": a patch triangle (l[i], l[m], l[k]),
    i < m < k, is oriented like the surrounding faces).
``loop_stats(vertices, loop) -> LoopStats``
    edge_count, perimeter, area, diameter, mean_edge_length, max_edge_length.
``fill_holes(vertices, faces, options=HoleOptions(), progress=None, editable_faces=None) -> (vertices, faces, HoleReport)``
    Liepa hole filling; the largest loop (outer border) stays open. Holes whose surroundings are a
    height field over their plane are meshed in that plane and lifted by the thin-plate equation
    (``height_patch``), the others faired in 3D. The scan's vertices stay the first n rows,
    unmoved; its faces come first in order, except where the rims were edited (``rim``: merges
    drop a face, trims (``rim_trim``) drop the faces around a rim vertex for the fill to cover,
    merged and split faces are rewritten in place, pieces of split faces follow; merged-away and
    trimmed vertices are left unused; ``HoleReport.rim`` lists it all), then the holes' new
    vertices and faces, grouped per hole (HoleRecord.first_vertex / first_face ranges). Without rim edits (``HoleOptions(edit_rims=
    False)``, or none needed) the input's faces are an unchanged prefix. ``progress(fraction,
    message)`` is called between stages; returning False raises ``Cancelled``.
``clean_mesh(vertices, faces, options=CleanupOptions()) -> (vertices, faces, CleanupReport)``
    Merge duplicated vertices, drop degenerate, zero-area and duplicate faces, split
    non-manifold edges and bow-tie vertices, remove small islands. Vertices are renumbered.
``smooth(vertices, faces, preset=None, method=None, iterations=None, **options) -> (vertices, SmoothReport)``
    Laplacian, Taubin (volume preserving) or bilateral normal filtering, vertices moving along
    their normals; legacy ``ftype`` presets 0 (light) and 2 (aggressive), see ``smoothing``.
``punch_holes(vertices, faces, centres, diameters) -> faces``
    Remove the faces around points (fixtures, trimming).
"""
from .boundary import LoopStats, find_boundary_loops, loop_stats
from .cleanup import CleanupOptions, CleanupReport, clean_mesh
from ..errors import Cancelled
from .holes import HoleOptions, HoleRecord, HoleReport, OuterBorder, fill_holes
from .punch import punch_holes
from .smoothing import PRESETS, SmoothOptions, SmoothReport, smooth
from . import shapes, topology

__all__ = ["LoopStats", "find_boundary_loops", "loop_stats", "CleanupOptions", "CleanupReport", "clean_mesh",
           "Cancelled", "HoleOptions", "HoleRecord", "HoleReport", "OuterBorder", "fill_holes", "punch_holes", "PRESETS",
           "SmoothOptions", "SmoothReport", "smooth", "shapes", "topology"]
