"""Multi-view texture baking in plain numpy (+ xatlas, pycolmap): runs inside Blender, no bpy.

Public API (arrays documented with shapes; world units are the workspace's, millimetres):

Cameras (:mod:`.cameras`)
    ``PinholeCamera(name, K, R, t, width, height, image_path)``: x_cam = R x + t, COLMAP pixels
    (top-left pixel centre at (0.5, 0.5)); ``.project(points) -> (uv (n,2), z (n,))``, ``.centre``.
    ``load_cameras(workspace, role="texture", roles=None, frame=None)``: PINHOLE cameras of an
    undistorted workspace (ws/sparse, images in ws/images); roles from ``roles`` (e.g. the
    manifest's), else workspace.json, else the image name's prefix.
    ``read_photo(camera) -> (H,W,3) uint8`` (pycolmap reader).
Orientation (:mod:`.orientation`)
    ``oriented_faces(vertices, faces, depth_maps) -> (faces wound consistently and outwards, report)``.
Visibility (:mod:`.visibility`)
    ``render_depth(camera, vertices, faces) -> DepthMap`` (vectorised z-buffer at image resolution,
    with the triangles' planes); ``project_points(depth_map, points, normals, VisibilityOptions,
    face_normals) -> Projection(uv, z, cos, visible)``: seen from the front, not behind the surface
    in front (its plane along the point's own ray).
Atlas (:mod:`.atlas`)
    ``make_atlas(vertices, faces, AtlasOptions(resolution=4096, padding=4)) -> Atlas`` (xatlas);
    ``atlas_from_corner_uv(faces, corner_uv, resolution)`` for existing UVs;
    ``Atlas.corner_uv`` (m*3,2) for Blender; ``rasterize_atlas(atlas, vertices, faces) -> TexelSurface``
    (per texel: triangle, barycentrics, position, normal).
Bake (:mod:`.bake`)
    ``bake(vertices, faces, surface, cameras, photos, BakeOptions(), progress=None) -> BakeResult``:
    ``image`` (R,R,3) float32 linear (row 0 = top, uv v up), ``textured``/``chart`` masks,
    ``source`` (R,R) uint8 (1 + camera index of the texel's heaviest camera, SOURCE_FILLED where
    none saw it, SOURCE_NONE outside charts; ``source_legend()``), ``stats`` (coverage per camera,
    gains/offsets, camera disagreement before/after levelling, orientation, wall and CPU seconds
    per stage). Photos are looked up with the Catmull-Rom cubic (``interpolation="cubic"``), their
    pixels' box blur undone where detail stands above the noise (``pixel_aperture``); angle and
    distance weights act in proportion to that detail (``adaptive_weights``: noise averages).
    ``progress(fraction, stage)`` returning False raises ``Cancelled``.
Quality (:mod:`.quality`)
    ``render_atlas(camera, vertices, faces, atlas, image)`` (numpy re-projection), ``psnr``,
    ``seam_scores(atlas, image)``.
All in one (:mod:`.pipeline`)
    ``texture_mesh(workspace, vertices, faces, TextureOptions(), roles=None, atlas=None,
    progress=None) -> TextureResult(cameras, atlas, surface, bake, quality)``.
Errors: ``TexturingError`` (an :class:`~..errors.AddonError` naming file and field) for bad input;
``Cancelled`` when a progress callback returned False (both from :mod:`..errors`).

Writing files lives in :mod:`blender_addon.export` (PNG/EXR, OBJ/MTL, PLY, the deliverable
folder); Blender objects, materials and Blender's exporters in :mod:`blender_addon.blender`.
"""
from .atlas import Atlas, AtlasOptions, TexelSurface, atlas_from_corner_uv, make_atlas, rasterize_atlas
from ..errors import Cancelled, TexturingError
from .bake import BakeOptions, BakeResult, bake
from .cameras import PinholeCamera, load_cameras, read_photo
from .pipeline import TextureOptions, TextureResult, quality_report, texture_mesh
from .quality import psnr, render_atlas, seam_scores
from .visibility import VisibilityOptions, project_points, render_depth

__all__ = [
    "Atlas", "AtlasOptions", "TexelSurface", "atlas_from_corner_uv", "make_atlas", "rasterize_atlas",
    "Cancelled", "BakeOptions", "BakeResult", "bake", "PinholeCamera", "load_cameras", "read_photo",
    "TexturingError", "TextureOptions", "TextureResult", "quality_report", "texture_mesh", "psnr",
    "render_atlas", "seam_scores", "VisibilityOptions", "project_points", "render_depth",
]
