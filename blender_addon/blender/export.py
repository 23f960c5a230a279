"""Blender's own exporters (glTF/GLB, OBJ, PLY) for one object, with axis and unit options.

Lengths: the object is exported with its world transform times ``scale`` (0.001 turns a
millimetre scene into metres); glTF is always metres and +Y up, so its scale is applied to
the object temporarily.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import bpy
from mathutils import Matrix

from ..export import atomic
from ..export.deliverable import open_deliverable, with_timings, write_json, write_textured_model
from ..export.obj import mtl_text
from ..export.transform import ExportTransform
from ..options import FORMATS, TEXTURE_FILES
from ..errors import TexturingError
from .images import load_image
from .meshes import textured_object

@contextlib.contextmanager
def _only_selected(obj: bpy.types.Object) -> Iterator[None]:
    """Select just ``obj`` (and make it active) for an exporter's use_selection / export_selected_objects."""
    view_layer = bpy.context.view_layer
    before = [o for o in view_layer.objects if o.select_get()]
    active = view_layer.objects.active
    for o in before:
        o.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj
    try:
        yield
    finally:
        obj.select_set(False)
        for o in before:
            o.select_set(True)
        view_layer.objects.active = active


@contextlib.contextmanager
def _scaled(obj: bpy.types.Object, scale: float) -> Iterator[None]:
    saved = obj.matrix_world.copy()
    obj.matrix_world = Matrix.Scale(scale, 4) @ saved
    bpy.context.view_layer.update()  # exporters read the evaluated depsgraph
    try:
        yield
    finally:
        obj.matrix_world = saved
        bpy.context.view_layer.update()


def _check(result: set, path: Path, what: str) -> Path:
    if "FINISHED" not in result or not path.is_file():
        raise TexturingError(f"Blender's {what} exporter did not write the file ({result})", file=path)
    return path


def export_gltf(obj: bpy.types.Object, path: str | Path, *, binary: bool = True, scale: float = 1.0) -> Path:
    """GLB (``binary``, texture embedded) or glTF + .bin + texture files beside it.

    Written into a temporary folder first and moved into place, so the target folder never holds
    a partial export.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{path.stem}-", dir=path.parent))
    try:
        target = tmp / path.name
        with _only_selected(obj), _scaled(obj, scale):
            result = bpy.ops.export_scene.gltf(
                filepath=str(target), export_format="GLB" if binary else "GLTF_SEPARATE", use_selection=True,
                export_yup=True, export_apply=False, export_texcoords=True, export_normals=True,
                export_materials="EXPORT", export_image_format="AUTO", export_cameras=False, export_lights=False,
                export_animations=False)
        _check(result, target, "glTF")
        # Resources (.bin, images) first, the file that names them last.
        for produced in sorted(tmp.iterdir(), key=lambda p: p.name == path.name):
            os.replace(produced, path.parent / produced.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def export_obj(obj: bpy.types.Object, path: str | Path, *, scale: float = 1.0, forward_axis: str = "NEGATIVE_Z",
               up_axis: str = "Y") -> Path:
    """OBJ + MTL (Blender's wm.obj_export) with the object's texture copied beside them.

    Blender's MTL writer only knows Principled BSDF inputs; for the unlit material it is told
    the texture here (map_Kd, white Kd, illum 1).
    """
    path = Path(path)
    with atomic.temp_file(path, suffix=".obj") as tmp, _only_selected(obj):
        result = bpy.ops.wm.obj_export(filepath=str(tmp), export_selected_objects=True, global_scale=scale,
                                       forward_axis=forward_axis, up_axis=up_axis, export_uv=True,
                                       export_normals=True, export_materials=True, path_mode="COPY",
                                       apply_modifiers=True)
        _check(result, tmp, "OBJ")
        mtl = tmp.with_suffix(".mtl")
        text = mtl.read_text() if mtl.is_file() else ""
        mtl.unlink(missing_ok=True)
        image = _texture_image(obj)
        if image is not None and "map_Kd" not in text:
            name = Path(bpy.path.abspath(image.filepath)).name or f"{image.name}.png"
            if not (path.parent / name).is_file():
                image.save(filepath=str(path.parent / name)) if not image.filepath else \
                    shutil.copyfile(bpy.path.abspath(image.filepath), path.parent / name)
            text = mtl_text(obj.active_material.name if obj.active_material else "texture", name)
        atomic.write_text(path.with_suffix(".mtl"), text)
        tmp.write_text(tmp.read_text().replace(f"mtllib {mtl.name}", f"mtllib {path.with_suffix('.mtl').name}"))
    return path


def _texture_image(obj: bpy.types.Object) -> bpy.types.Image | None:
    mat = obj.active_material
    if mat is None or mat.node_tree is None:
        return None
    return next((n.image for n in mat.node_tree.nodes if n.type == "TEX_IMAGE" and n.image is not None), None)


def export_ply(obj: bpy.types.Object, path: str | Path, *, scale: float = 1.0, forward_axis: str = "Y",
               up_axis: str = "Z", ascii: bool = False) -> Path:
    """PLY with UVs and normals (and colour attributes, if the mesh has them) via wm.ply_export."""
    path = Path(path)
    with atomic.temp_file(path, suffix=".ply") as tmp, _only_selected(obj):
        result = bpy.ops.wm.ply_export(filepath=str(tmp), export_selected_objects=True, global_scale=scale,
                                       forward_axis=forward_axis, up_axis=up_axis, export_uv=True,
                                       export_normals=True, export_colors="SRGB", ascii_format=ascii,
                                       apply_modifiers=True)
        _check(result, tmp, "PLY")
    return path


def export_deliverable(out_dir: str | Path, name: str, vertices, faces, atlas, image, *,
                       transform: ExportTransform = ExportTransform(), formats: tuple[str, ...] = FORMATS,
                       textures: tuple[str, ...] = TEXTURE_FILES, metadata: dict[str, dict] | None = None,
                       log: list[str] | None = None, source=None, started: float | None = None,
                       timings: dict[str, float] | None = None,
                       encoded: dict[str, bytes] | None = None) -> dict[str, Path]:
    """Write the whole deliverable folder (see :mod:`..export.deliverable`) for a baked mesh.

    vertices (n,3) world units (mm) and faces (m,3) of the mesh, its ``atlas`` and baked linear
    ``image`` (R,R,3). OBJ and PLY come from the add-on's own writers; GLB and glTF from Blender's
    exporter through a temporary unlit object placed so that the exporter's Z-up to Y-up turn
    ends at ``transform``'s file coordinates: every model file holds the same coordinates. ``metadata``: file name -> JSON document for metadata/ (e.g.
    calibration.json, parameters.json, quality.json); ``log``: lines to start logs/process.log with;
    ``source``: the bake's source map (R,R) uint8. quality.json gets a "seconds" section: the bake's
    stages (atlas and quality re-render included), ``timings`` (steps before the bake), this export,
    and the whole command since ``started`` (``time.perf_counter()``; default: this call).
    ``encoded``: texture files already encoded from ``image`` / ``source`` (see
    :func:`..export.deliverable.write_textured_model`).
    """
    clock = time.perf_counter()
    started = clock if started is None else started
    unknown = set(formats) - set(FORMATS)
    if unknown:
        raise TexturingError(f"unknown formats {sorted(unknown)}, expected some of {', '.join(FORMATS)}",
                             field="formats")
    textures = tuple(textures) if "png" in textures or not {"glb", "gltf"} & set(formats) else ("png", *textures)
    with open_deliverable(out_dir) as d:
        d.log_lines.extend(log or [])
        written = write_textured_model(d, name, vertices, faces, atlas, image, transform=transform,
                                       formats=tuple(f for f in formats if f in ("obj", "ply")), textures=textures,
                                       source=source, encoded=encoded)
        gltf_formats = [f for f in formats if f in ("glb", "gltf")]
        if gltf_formats:
            img = load_image(written["texture_png"])
            # placed so that the exporter's own Z-up -> Y-up turn ends at the transform's file axes
            obj = textured_object(f"{name}", transform.blender_points_for_gltf(vertices)[atlas.vertex_map],
                                  atlas.faces, atlas.corner_uv, img)
            try:
                for fmt in gltf_formats:
                    folder = d.folder("models") / ("gltf" if fmt == "gltf" else "")
                    written[fmt] = export_gltf(obj, folder / f"{name}.{fmt}", binary=fmt == "glb")
                    d.log(f"model {written[fmt].relative_to(d.root)} (Blender glTF exporter, KHR_materials_unlit)")
            finally:
                _remove(obj, img)
        metadata = dict(metadata or {})
        if "quality.json" in metadata:
            metadata["quality.json"] = with_timings(metadata["quality.json"], timings or {},
                                                    time.perf_counter() - clock, time.perf_counter() - started)
        for file_name, doc in metadata.items():
            written[file_name] = write_json(d, file_name, doc)
    return {k: Path(out_dir) / p.relative_to(d.root) for k, p in written.items()}


def _remove(obj: bpy.types.Object, image: bpy.types.Image) -> None:
    mesh, materials = obj.data, [m for m in obj.data.materials if m is not None]
    bpy.data.objects.remove(obj)
    bpy.data.meshes.remove(mesh)
    for m in materials:
        bpy.data.materials.remove(m)
    bpy.data.images.remove(image)
