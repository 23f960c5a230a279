"""Bake and export for imported mesh objects, as the operators and the CLI run them.

Where the photos are: the importer records the source on the root empty (``colmap_source``,
``colmap_scale``) and the frame on the frame empty (``colmap_frame``); :func:`capture_of` walks up
from a mesh to find them, and :func:`..io.plan.photo_source` finds the texture cameras'
workspace. The bake works in the workspace's world units (the mesh's local coordinates taken
through the object's transform relative to the root), so a mesh moved or re-parented in Blender
still lines up with the photos. Bake and export take ``options.BakeSettings`` / ``ExportSettings``.

A baked object carries: the UV layer ``colmap_bridge_bake``, an unlit material with the texture
(packed into the .blend, PNG 8-bit sRGB or EXR float), the bake itself as a packed half-float EXR
(``<object>_albedo_linear``: what Export writes, so the deliverable's EXR is the blended bake and
its PNG the bake's 8-bit rendition, never one decoded from the other), the source map
(``<object>_source``, packed 8-bit PNG: the camera each texel came from, or none), and the
custom property ``colmap_bridge_bake`` (JSON: workspace, frame, options, quality report, image
names), which Export reads.
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from ..errors import SceneError
from ..io.plan import photo_source
from ..options import BakeSettings, ExportSettings
from ..progress import Progress, part
from ..texturing import load_cameras, texture_mesh
from ..texturing.atlas import Atlas, atlas_from_corner_uv
from ..texturing.image import srgb_to_linear
from ..texturing.threads import thread_map
from ..export.transform import facing_direction
from .export import export_deliverable
from .jobs import BackgroundJob
from .images import load_image
from .materials import unlit_material
from .mesh_arrays import arrays_from_mesh, corner_uv_from_mesh, set_corner_uv

BAKE_PROPERTY = "colmap_bridge_bake"
UV_LAYER = "colmap_bridge_bake"


@dataclass(frozen=True)
class Capture:
    """What a mesh was reconstructed from: the dense workspace with the texture photos, the frame
    (a bridge output folder has one workspace per frame, so its images are not filtered by frame),
    camera roles (None: the workspace's own), the world up (workspace coordinates), millimetres per
    workspace unit, and the (4,4) matrix from the object's local coordinates to workspace coordinates."""

    source: Path
    workspace: Path
    frame: str | None
    roles: dict[str, str] | None
    up: tuple[float, float, float]
    mm_per_unit: float
    model_from_local: np.ndarray
    camera_frame: str | None = None  # frame filter for the workspace's images (None: all of them)


def _imported_ancestors(obj: bpy.types.Object) -> tuple[bpy.types.Object | None, bpy.types.Object | None]:
    frame = root = None
    node = obj
    while node is not None:
        if frame is None and "colmap_frame" in node:
            frame = node
        if "colmap_source" in node:
            root = node
        node = node.parent
    return root, frame


def capture_of(obj: bpy.types.Object) -> Capture:
    """The capture an imported mesh came from; SceneError naming the object when there is none."""
    root, frame_empty = _imported_ancestors(obj)
    if root is None:
        raise SceneError(f"object {obj.name!r} was not imported by colmap-bridge (no 'colmap_source' on it or a "
                         "parent): import the reconstruction with File > Import > COLMAP Reconstruction")
    frame = str(frame_empty["colmap_frame"]) if frame_empty is not None else None
    photos = photo_source(root["colmap_source"], frame)
    scale = float(root.get("colmap_scale", 1.0))
    root_matrix = np.array(root.matrix_world, dtype=np.float64)
    model_from_local = np.diag([1 / scale] * 3 + [1.0]) @ np.linalg.inv(root_matrix) @ np.array(obj.matrix_world)
    up = photos.up
    if up is None:  # the importer turned the rig's up onto +Z (or kept the axes: then +Z it is)
        up = tuple(root_matrix[:3, :3].T @ np.array([0.0, 0.0, 1.0]))
    return Capture(source=photos.source, workspace=photos.workspace, frame=photos.frame, roles=photos.roles,
                   up=tuple(map(float, up)), mm_per_unit=photos.mm_per_unit, model_from_local=model_from_local,
                   camera_frame=photos.camera_frame)


def _triangulate(mesh: bpy.types.Mesh) -> None:
    """UVs are per corner; a chart seam through an n-gon cannot be stored, so bake triangles."""
    sizes = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    if (sizes != 3).any():
        import bmesh

        bm = bmesh.new()
        bm.from_mesh(mesh)
        bmesh.ops.triangulate(bm, faces=bm.faces[:])
        bm.to_mesh(mesh)
        bm.free()
        mesh.update()


def model_arrays(obj: bpy.types.Object, capture: Capture) -> tuple[np.ndarray, np.ndarray]:
    """(n,3) vertices in workspace coordinates and (m,3) triangles of a mesh object."""
    if obj.type != 'MESH' or not len(obj.data.polygons):
        raise SceneError(f"object {obj.name!r} is not a mesh with faces")
    if obj.mode == 'EDIT':
        raise SceneError(f"object {obj.name!r} is in Edit Mode; switch to Object Mode first")
    local, faces = arrays_from_mesh(obj.data)
    m = capture.model_from_local
    return local @ m[:3, :3].T + m[:3, 3], faces


class BakeJob(BackgroundJob):
    """Bake one object. Made in the main thread (mesh arrays, the capture and, for the "smart"
    method, the UV atlas, which needs Blender's operators); :meth:`run` bakes in plain numpy;
    :meth:`apply` puts UVs, texture and material on the object."""

    name = "bake"

    def __init__(self, obj: bpy.types.Object, settings: BakeSettings = BakeSettings()):
        super().__init__()
        self.object_name, self.settings = obj.name, settings
        self.capture = capture_of(obj)
        _triangulate(obj.data)
        self.vertices, self.faces = model_arrays(obj, self.capture)
        self.options = settings.texture_options(self.capture)
        self.atlas: Atlas | None = None
        clock = time.perf_counter()
        if settings.atlas == "smart":
            from .uv import smart_uv_atlas

            self.atlas = smart_uv_atlas(self.vertices, self.faces, self.options.atlas)
        self.atlas_seconds = time.perf_counter() - clock  # Smart UV Project runs here, before the job
        self.result = None
        self.baked: BakedTexture | None = None  # set by apply()

    def work(self, step) -> None:
        self.result = texture_mesh(self.capture.workspace, self.vertices, self.faces, self.options,
                                   roles=self.capture.roles, atlas=self.atlas, progress=step,
                                   atlas_seconds=self.atlas_seconds if self.atlas is not None else None)

    def apply(self) -> dict:
        """Write the bake onto the object; returns the report stored on it."""
        obj = bpy.data.objects[self.object_name]
        result = self.result
        set_corner_uv(obj.data, result.atlas.corner_uv, UV_LAYER)
        # The bake as the packed half-float EXR holds it: the 8-bit rendition is made from these
        # values, as Export makes the deliverable's PNG from the EXR it reads back.
        stored = result.bake.image.astype(np.float16).astype(np.float32)
        fmt = self.settings.texture_format
        files = [_texture_file(f"{obj.name}_albedo", stored, fmt), _source_file(f"{obj.name}_source", result.bake.source)]
        if fmt != "exr":
            files.append(_texture_file(f"{obj.name}_albedo_linear", stored, "exr"))
        packed = _packed(files)
        (image, image_bytes), (source, source_bytes) = packed[:2]
        linear, linear_bytes = packed[2] if fmt != "exr" else packed[0]
        obj.data.materials.clear()
        obj.data.materials.append(unlit_material(f"{obj.name}_baked", image))
        quality = {**result.quality, "source_map": {"legend": result.bake.source_legend(),
                                                    "dominant_texels": result.bake.stats.get("dominant_texels", {})}}
        report = {"workspace": str(self.capture.workspace), "frame": self.capture.frame,
                  "cameras": [c.name for c in result.cameras], "atlas_method": self.settings.atlas,
                  "texture_format": self.settings.texture_format, "options": self.options.to_dict(),
                  "images": {"texture": image.name, "linear": linear.name, "source": source.name},
                  "quality": quality}
        obj[BAKE_PROPERTY] = json.dumps(report, default=float)
        # what baked_texture(obj) reads back, kept from memory with the encoded files, so an export
        # right after the bake neither decodes the packed images nor encodes them again
        faces, corner_uv = arrays_from_mesh(obj.data)[1], corner_uv_from_mesh(obj.data, UV_LAYER)
        if self.atlas is not None and np.array_equal(faces, self.faces) and np.array_equal(corner_uv,
                                                                                          self.atlas.corner_uv):
            # the bake's atlas was made from these very triangles and corner UVs (Smart UV
            # Project, atlas_from_corner_uv): reading it back would give the same atlas again
            atlas = self.atlas
        else:
            atlas = atlas_from_corner_uv(faces, corner_uv, result.atlas.resolution)
        self.baked = BakedTexture(atlas=atlas, linear=stored, source=np.asarray(result.bake.source, np.uint8),
                                  encoded={fmt: image_bytes, "exr": linear_bytes, "source": source_bytes})
        return report


def bake_summary(name: str, report: dict) -> str:
    q = report["quality"]
    bake = q.get("bake", {})
    psnr = ", ".join(f"{k} {v:.1f} dB" for k, v in q.get("psnr_db", {}).items())
    seconds = bake.get("seconds", {}).get("total", 0.0)
    return (f"{name}: {bake.get('resolution')}² texture from {', '.join(report['cameras'])} "
            f"({report['atlas_method']} atlas), {100 * bake.get('textured_fraction', 0):.1f} % of chart texels seen"
            + (f", PSNR {psnr}" if psnr else "") + f", {seconds:.1f} s")


@dataclass(frozen=True)
class _ImageFile:
    """An image to pack: its datablock name, file suffix, ``write(path)``, and how Blender reads it."""

    name: str
    suffix: str
    write: Callable[[Path], object]
    linear: bool | None = None
    data: bool = False  # non-colour data (camera numbers, not colours)


def _packed(files: list[_ImageFile]) -> list[tuple[bpy.types.Image, bytes]]:
    """Images written as files once by their ``write(path)`` (all at once, in threads: the PNG's
    zlib and the EXR's encoder run without the GIL), loaded, packed and the files removed: the
    .blend then carries exactly those bytes (returned too, for an export to write as they are)."""
    for f in files:
        old = bpy.data.images.get(f.name)
        if old is not None:
            bpy.data.images.remove(old)
    folder = Path(tempfile.mkdtemp(prefix="colmap_bridge_bake-"))
    paths = [folder / f"{f.name}.{f.suffix}" for f in files]
    out = []
    try:
        thread_map(lambda f, path: f.write(path), files, paths)
        for f, path in zip(files, paths):  # Blender's data only from the main thread
            image = load_image(path, linear=f.linear)
            if f.data:
                image.colorspace_settings.name = "Non-Color"
            image.name = f.name
            image.pack()
            image.filepath_raw = f"//textures/{f.name}.{f.suffix}"  # where "unpack" would put it, beside the .blend
            out.append((image, path.read_bytes()))
    finally:
        for path in paths:
            path.unlink(missing_ok=True)
        os.rmdir(folder)
    return out


def _texture_file(name: str, linear: np.ndarray, fmt: str) -> _ImageFile:
    """The texture as a packed image: PNG 8-bit sRGB, or EXR half float (the bake as it is)."""
    from ..export.images import write_texture

    return _ImageFile(name, fmt, lambda path: write_texture(path, linear))


def _source_file(name: str, source: np.ndarray) -> _ImageFile:
    """The source map (R,R) uint8 as a packed 8-bit grey PNG (non-colour data)."""
    from ..export.images import write_png

    return _ImageFile(name, "png", lambda path: write_png(path, np.asarray(source, np.uint8)), linear=True, data=True)


def _pixels(image: bpy.types.Image) -> np.ndarray:
    """(H,W,4) float32 pixels of an image, row 0 at the top."""
    w, h = image.size
    pixels = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(pixels)
    return pixels.reshape(h, w, 4)[::-1]


@dataclass
class BakedTexture:
    """What Export needs of a baked object: the atlas of its bake UV layer, the bake in linear
    float (R,R,3), the source map (R,R) uint8 (None for bakes made before it existed); encoded:
    those images' files as the bake packed them ("png"/"exr" texture, "source"), where known."""

    atlas: Atlas
    linear: np.ndarray
    source: np.ndarray | None
    encoded: dict[str, bytes] = field(default_factory=dict)


def baked_texture(obj: bpy.types.Object) -> BakedTexture:
    """The bake of a baked object: its float image where the bake packed one, else its material's."""
    if BAKE_PROPERTY not in obj or obj.data.uv_layers.get(UV_LAYER) is None:
        raise SceneError(f"object {obj.name!r} has no baked texture: run Bake Texture first")
    names = json.loads(obj[BAKE_PROPERTY]).get("images", {})
    image = bpy.data.images.get(names.get("linear", ""))
    if image is None:
        image = next((n.image for m in obj.data.materials if m and m.node_tree
                      for n in m.node_tree.nodes if n.type == 'TEX_IMAGE' and n.image is not None), None)
    if image is None:
        raise SceneError(f"object {obj.name!r}: its material has lost the baked texture image; bake again")
    rgb = _pixels(image)[..., :3]
    linear = rgb if image.is_float else srgb_to_linear(rgb)
    source_image = bpy.data.images.get(names.get("source", ""))
    source = None
    if source_image is not None and tuple(source_image.size) == tuple(image.size):
        source = np.round(_pixels(source_image)[..., 0] * 255.0).astype(np.uint8)
    faces = arrays_from_mesh(obj.data)[1]
    atlas = atlas_from_corner_uv(faces, corner_uv_from_mesh(obj.data, UV_LAYER), image.size[0])
    return BakedTexture(atlas=atlas, linear=np.ascontiguousarray(linear, dtype=np.float32), source=source)


def export_object(obj: bpy.types.Object, out_dir: str | Path, settings: ExportSettings = ExportSettings(), *,
                  name: str | None = None, log: list[str] | None = None,
                  metadata: dict[str, dict] | None = None, started: float | None = None,
                  timings: dict[str, float] | None = None, baked: BakedTexture | None = None) -> dict[str, Path]:
    """Write the deliverable folder of a baked object (atomically, see :mod:`..export.deliverable`):
    models in ``settings.formats``, textures, metadata (calibration, parameters, quality), logs.
    ``started``: ``time.perf_counter()`` when the whole command began (quality.json's total time;
    default: now, the export alone); ``timings``: seconds of the steps before the bake (import,
    clean, fill holes) for quality.json; ``baked``: the object's bake as :meth:`BakeJob.apply` left it
    (``job.baked``; default: read back from the object's images)."""
    from ..export.deliverable import metadata_documents

    started = time.perf_counter() if started is None else started

    report = json.loads(obj[BAKE_PROPERTY]) if BAKE_PROPERTY in obj else None
    baked = baked_texture(obj) if baked is None else baked
    capture = capture_of(obj)
    vertices, faces = model_arrays(obj, capture)
    cameras = load_cameras(capture.workspace, role="texture", roles=capture.roles, frame=capture.camera_frame)
    transform = settings.transform(capture, facing_direction(vertices, [c.centre for c in cameras]))
    parameters = {**report["options"], "atlas_method": report["atlas_method"], "workspace": report["workspace"]}
    docs = metadata_documents(cameras, parameters, report["quality"], transform,
                              units="mm" if capture.mm_per_unit == 1.0 else "m")
    docs.update(metadata or {})
    name = name or bpy.path.clean_name(obj.name)
    lines = [*(log or []), f"export {obj.name!r} ({len(vertices)} vertices, {len(faces)} triangles) as "
             f"{', '.join(settings.formats)}; {settings.units}, up -> {settings.up_axis}"]
    return export_deliverable(out_dir, name, vertices, faces, baked.atlas, baked.linear, transform=transform,
                              formats=tuple(settings.formats), textures=settings.textures, metadata=docs, log=lines,
                              source=baked.source, started=started, timings=timings, encoded=baked.encoded)


@dataclass
class BakeRun:
    """Reports of one Bake on several objects, stored like the mesh steps' (text block, property)."""

    objects: dict[str, dict] = field(default_factory=dict)

    def lines(self) -> list[str]:
        return [bake_summary(name, report) for name, report in self.objects.items()]


def store_bake_reports(run: BakeRun) -> bpy.types.Text:
    title = f"{BAKE_PROPERTY}.json"
    text = bpy.data.texts.get(title) or bpy.data.texts.new(title)
    text.clear()
    text.write(json.dumps({"step": "bake", "objects": run.objects}, indent=1, default=float) + "\n")
    return text


def bake_objects(objects, settings: BakeSettings, progress: Progress | None = None) -> BakeRun:
    """Bake every object (blocking); the CLI's and scripts' entry point."""
    run = BakeRun()
    for i, obj in enumerate(objects):
        job = BakeJob(obj, settings).run(part(progress, i / len(objects), (i + 1) / len(objects), f"{obj.name}: "))
        run.objects[obj.name] = job.apply()
    return run


__all__ = ["BAKE_PROPERTY", "UV_LAYER", "Capture", "capture_of", "model_arrays", "BakeSettings", "BakeJob",
           "bake_objects", "BakeRun", "store_bake_reports", "baked_texture", "ExportSettings", "export_object"]
