"""Add-on preferences: how to run the bridge."""
from __future__ import annotations

import bpy

from .io.bridge_process import BATCH_ARGUMENTS, DEFAULT_ARGUMENTS, DEFAULT_EXECUTABLE

# The package is `blender_addon` from a checkout and `bl_ext.<repo>.colmap_bridge` when installed.
ADDON_ID = __package__


class COLMAPBridgePreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    bridge_executable: bpy.props.StringProperty(
        name="Bridge command",
        description=f"Program (with leading arguments) that runs the bridge; empty: '{DEFAULT_EXECUTABLE}' on PATH",
        default="")
    bridge_arguments: bpy.props.StringProperty(
        name="Reconstruct arguments",
        description="Arguments after the command; {capture} and {output} are replaced by the panel's folders",
        default=DEFAULT_ARGUMENTS)
    batch_arguments: bpy.props.StringProperty(
        name="Batch arguments",
        description="Arguments for a sequence on Dask (the panel's scheduler and workers are appended)",
        default=BATCH_ARGUMENTS)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "bridge_executable")
        layout.prop(self, "bridge_arguments")
        layout.prop(self, "batch_arguments")


def bridge_settings(context: bpy.types.Context, batch: bool = False) -> tuple[str, str]:
    """(executable, arguments) from the preferences, or the defaults when the add-on is not enabled as such."""
    addon = context.preferences.addons.get(ADDON_ID)
    if addon is None or addon.preferences is None:
        return "", BATCH_ARGUMENTS if batch else DEFAULT_ARGUMENTS
    prefs = addon.preferences
    return prefs.bridge_executable, prefs.batch_arguments if batch else prefs.bridge_arguments


class COLMAPBridgeSceneSettings(bpy.types.PropertyGroup):
    """The panel's state, saved with the .blend (folders) or transient (progress of a running job)."""

    capture_dir: bpy.props.StringProperty(name="Capture", subtype='DIR_PATH',
                                          description="Capture folder (calibration files and frame folders)")
    output_dir: bpy.props.StringProperty(name="Output", subtype='DIR_PATH',
                                         description="Bridge output folder (manifest.json), or any COLMAP workspace "
                                                     "or sparse model to import")
    deliverable_dir: bpy.props.StringProperty(name="Deliverable", subtype='DIR_PATH',
                                              description="Where Process writes the deliverable (models, textures, "
                                                          "metadata, logs)")
    use_batch: bpy.props.BoolProperty(name="Sequence on Dask",
                                      description="Run the frames as tasks through `colmap-bridge batch`: this "
                                                  "machine's cores, or the workers of a Dask scheduler")
    scheduler: bpy.props.StringProperty(name="Scheduler", description="Dask scheduler address (tcp://host:8786); "
                                                                      "empty: a local cluster on this machine")
    workers: bpy.props.IntProperty(name="Workers", min=0, description="Local workers; 0: from the cores")
    running: bpy.props.BoolProperty(options={'SKIP_SAVE'})
    progress: bpy.props.FloatProperty(min=0.0, max=1.0, subtype='FACTOR', options={'SKIP_SAVE'})
    status: bpy.props.StringProperty(options={'SKIP_SAVE'})


CLASSES = (COLMAPBridgePreferences, COLMAPBridgeSceneSettings)
