"""The 3D view sidebar panel: the pipeline steps in order, for an artist."""
from __future__ import annotations

import bpy

from .io.bridge_process import bridge_command
from .preferences import bridge_settings

# Steps other parts of the add-on provide; a button appears when its operator is registered.
LATER_STEPS = (
    ("colmap_bridge.clean_mesh", "Clean Mesh"),
    ("colmap_bridge.fill_holes", "Fill Holes"),
    ("colmap_bridge.smooth", "Smooth"),
    ("colmap_bridge.bake_texture", "Bake Texture"),
    ("colmap_bridge.export", "Export"),
)


def operator_available(idname: str) -> bool:
    group, _, name = idname.partition(".")
    try:
        getattr(getattr(bpy.ops, group), name).get_rna_type()
    except (AttributeError, KeyError):
        return False
    return True


class VIEW3D_PT_colmap_bridge(bpy.types.Panel):
    bl_label = "COLMAP Bridge"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "COLMAP Bridge"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.colmap_bridge

        box = layout.box()
        box.label(text="1. Reconstruct", icon='CAMERA_DATA')
        box.prop(settings, "capture_dir")
        box.prop(settings, "output_dir")
        box.prop(settings, "use_batch")
        if settings.use_batch:
            box.prop(settings, "scheduler")
            if not settings.scheduler.strip():
                box.prop(settings, "workers")
        if settings.running:
            box.progress(factor=settings.progress, text=settings.status[:60] or "Running...")
            box.label(text="Esc cancels")
        else:
            found = bridge_command(*bridge_settings(context), "", "") is not None
            row = box.row()
            row.enabled = found
            row.operator("colmap_bridge.reconstruct", icon='PLAY')
            if not found:
                box.label(text="colmap-bridge not found: set it in the preferences", icon='ERROR')

        box = layout.box()
        box.label(text="2. Import", icon='IMPORT')
        op = box.operator("colmap_bridge.import_reconstruction", text="Import Output Folder")
        op.directory = bpy.path.abspath(settings.output_dir)
        box.operator("colmap_bridge.use_camera", icon='VIEW_CAMERA')

        box = layout.box()
        box.label(text="3. Finish", icon='MODIFIER')
        for idname, label in LATER_STEPS:
            if operator_available(idname):
                box.operator(idname, text=label)
            else:
                row = box.row()
                row.enabled = False
                row.label(text=f"{label} (not available yet)")

        box = layout.box()
        box.label(text="4. Batch", icon='FILE_FOLDER')
        box.prop(settings, "deliverable_dir")
        row = box.row()
        row.enabled = bool(settings.output_dir and settings.deliverable_dir)
        row.operator("colmap_bridge.process", icon='PLAY')


CLASSES = (VIEW3D_PT_colmap_bridge,)
