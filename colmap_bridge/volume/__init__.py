"""Volumes from silhouettes and colour: the visual hull and space carving.

- :mod:`.silhouettes`: per-image subject masks (backdrop threshold, a COLMAP mask folder, or none)
- :mod:`.hull`: the visual hull as a field, its watertight mesh, containment and per-pixel depth ranges
- :mod:`.carve`: space carving (multi-sweep photo hull) inside the hull
- :mod:`.marching`, :mod:`.raster`: marching tetrahedra and mesh rasterisation, shared by both

Everything takes plain inputs: :class:`PinholeCamera` (K, R, t, size) for the undistorted images,
images as arrays, silhouettes as boolean arrays.
"""
from .cameras import PinholeCamera
from .carve import CarveOptions, CarveResult, space_carve
from .hull import HullOptions, VisualHull, visual_hull
from .silhouettes import SilhouetteOptions, overlay, silhouettes, threshold_silhouette

__all__ = ["PinholeCamera", "SilhouetteOptions", "silhouettes", "threshold_silhouette", "overlay", "HullOptions",
           "VisualHull", "visual_hull", "CarveOptions", "CarveResult", "space_carve"]
