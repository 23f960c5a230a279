"""Import a reconstruction into the current Blender scene: the one call operators and the CLI make.

Layout: a collection and a root empty named after the source; the root carries the Z-up rotation.
Under it one empty per frame, under that one empty per rig, under that the cameras named by camera
("1A", or "1A_000" when several frames are imported). A frame's points and mesh hang under the
frame's empty. Model data stays in its units (mm): cameras have unit scale and scaled positions,
points and meshes have the object scale `plan.scale` (0.001 by default, mm -> m).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..io import ply
from ..io.plan import ImportOptions, ImportPlan, plan_import
from . import cameras, images, meshes, points
from .progress import ProgressDisplay

# ID collections an import (and the steps after it) may add to; anything new there is removed
# again if the import fails.
TRACKED = ("objects", "cameras", "meshes", "materials", "images", "node_groups", "collections")


@dataclass
class ImportResult:
    plan: ImportPlan
    root: bpy.types.Object
    collection: bpy.types.Collection
    cameras: list[bpy.types.Object] = field(default_factory=list)
    points: list[bpy.types.Object] = field(default_factory=list)
    meshes: list[bpy.types.Object] = field(default_factory=list)

    @property
    def warnings(self) -> list[str]:
        return self.plan.warnings


def import_reconstruction(context: bpy.types.Context, source: str | Path,
                          options: ImportOptions | None = None) -> ImportResult:
    """Check `source` completely (raises ReconstructionError, scene untouched), then build it."""
    options = options or ImportOptions()
    return import_plan(context, plan_import(source, options), options)


def import_plan(context: bpy.types.Context, plan: ImportPlan, options: ImportOptions) -> ImportResult:
    """Build a checked plan; anything created is removed again if building fails midway."""
    before = data_blocks()
    try:
        return _build(context, plan, options)
    except BaseException:
        remove_new(before)
        raise


def data_blocks() -> dict[str, set]:
    """The data-blocks there are now (of the kinds in TRACKED), for :func:`remove_new`."""
    return {name: set(getattr(bpy.data, name)) for name in TRACKED}


def remove_new(before: dict[str, set]) -> None:
    """Remove every data-block made since ``before = data_blocks()``."""
    for name in TRACKED:
        new = [block for block in getattr(bpy.data, name) if block not in before[name]]
        if new:
            bpy.data.batch_remove(new)


def _empty(name: str, parent: bpy.types.Object | None, collection: bpy.types.Collection,
           size: float) -> bpy.types.Object:
    obj = bpy.data.objects.new(name, None)
    obj.empty_display_type = 'PLAIN_AXES'
    obj.empty_display_size = size
    obj.parent = parent
    collection.objects.link(obj)
    return obj


def _build(context: bpy.types.Context, plan: ImportPlan, options: ImportOptions) -> ImportResult:
    scene = context.scene
    collection = bpy.data.collections.new(plan.name)
    scene.collection.children.link(collection)
    views = plan.views
    centres = np.stack([-v.rotation.T @ v.translation for v in views]) * plan.scale
    clip = cameras.clip_range(centres)
    size = clip[0] * 10.0  # empties drawn at a tenth of the rig's spread
    root = _empty(plan.name, None, collection, size)
    rotation = np.eye(4)
    rotation[:3, :3] = plan.world_rotation
    root.matrix_basis = Matrix(rotation.tolist())
    root["colmap_source"] = str(plan.source)
    root["colmap_scale"] = plan.scale
    result = ImportResult(plan=plan, root=root, collection=collection)
    several = len(plan.frames) > 1
    steps = len(views) + sum(bool(f.fused) + bool(f.mesh) for f in plan.frames)

    with ProgressDisplay(context, steps, "Importing reconstruction") as progress:
        for frame in plan.frames:
            frame_empty = _empty(f"{plan.name} frame {frame.name}" if frame.name else f"{plan.name} frame",
                                 root, collection, size)
            frame_empty["colmap_frame"] = frame.name
            if frame.report:
                frame_empty["colmap_report"] = str(frame.report)
            rig_empties = {}
            for view in frame.views:
                if view.rig not in rig_empties:
                    label = f"rig {view.rig}" if view.rig else "cameras"
                    rig_empties[view.rig] = _empty(f"{frame_empty.name} {label}", frame_empty, collection, size)
                name = f"{view.camera_name}_{frame.name}" if several and frame.name else view.camera_name
                if options.cameras:
                    camera = cameras.make_camera(view, name, plan.scale, clip, collection)
                    camera.parent = rig_empties[view.rig]
                    camera["colmap_role"] = plan.roles.get(view.camera_name, view.role)
                    _add_photo(camera, view, plan, options, collection)
                    result.cameras.append(camera)
                progress.step(f"camera {name}")
            if frame.fused:
                xyz, rgb = ply.read_points(frame.fused)
                obj = points.make_points(f"{frame_empty.name} points", xyz, rgb, options.point_radius,
                                         plan.scale, collection)
                obj.parent = frame_empty
                result.points.append(obj)
                progress.step("points")
            if frame.mesh:
                obj = meshes.import_ply_mesh(context, frame.mesh, f"{frame_empty.name} mesh", plan.scale, collection)
                obj.parent = frame_empty
                result.meshes.append(obj)
                progress.step("mesh")

    context.view_layer.update()  # world matrices of the new hierarchy, for callers that read them at once
    if result.cameras:
        scene.camera = result.cameras[0]
        cameras.apply_render_settings(scene, scene.camera)
        sizes = {tuple(c.data[cameras.RESOLUTION_KEY]) for c in result.cameras}
        if len(sizes) > 1:
            plan.warnings.append(f"cameras have {len(sizes)} different image sizes: the render size follows the "
                                 "active camera (set when it becomes the scene camera)")
    return result


def _add_photo(camera, view, plan, options, collection) -> None:
    if view.image_path is None or not view.image_path.is_file():
        return
    if not (options.background_images or options.image_planes):
        return
    image = images.load_image(view.image_path, reuse=True)
    if options.background_images:
        images.add_background(camera, image)
    if options.image_planes:
        images.make_image_plane(view, camera, image, options.image_plane_depth, plan.scale, collection)
