"""Install the built extension zip into a fresh user folder (BLENDER_USER_RESOURCES, set by the caller)
and use it: import a workspace, run the reconstruct operator through the preferences, run the CLI.
Prints one JSON line.

    python tests/addon_scripts/install_extension.py ZIP WORKSPACE FAKE_BRIDGE.py BLEND_OUT
"""
import importlib
import json
import sys
from pathlib import Path

import bpy

zip_path, workspace, fake, blend = map(Path, sys.argv[1:5])
package = "bl_ext.user_default.colmap_bridge"

bpy.ops.wm.read_factory_settings(use_empty=True)
installed = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default",
                                                     enable_on_install=True)
module = importlib.import_module(package)
enabled = {"enabled": package in bpy.context.preferences.addons,
           "panel": hasattr(bpy.types, "VIEW3D_PT_colmap_bridge"),
           "cli_registered": module.registration._cli_handle is not None}
prefs = bpy.context.preferences.addons[package].preferences
prefs.bridge_executable = f"{sys.executable} {fake}"

imported = bpy.ops.colmap_bridge.import_reconstruction(directory=str(workspace))
cameras = sorted(o.name for o in bpy.data.objects if o.type == 'CAMERA')

for obj in list(bpy.data.objects):
    bpy.data.objects.remove(obj)
reconstructed = bpy.ops.colmap_bridge.reconstruct(capture=str(workspace), output=str(workspace))

status = bpy.context.scene.colmap_bridge.status
after = sorted(o.name for o in bpy.data.objects if o.type == 'CAMERA')
cli_code = module.cli.main(["import", str(workspace), "-o", str(blend)])
bpy.ops.preferences.addon_disable(module=package)
unregistered = not (hasattr(bpy.types.Scene, "colmap_bridge") or hasattr(bpy.types, "VIEW3D_PT_colmap_bridge")
                    or package in bpy.context.preferences.addons or module.registration._cli_handle is not None)

print(json.dumps({
    "installed": sorted(installed),
    **enabled,
    "import": sorted(imported),
    "cameras": cameras,
    "reconstruct": sorted(reconstructed),
    "status": status,
    "cameras_after_reconstruct": after,
    "cli": cli_code,
    "unregistered": unregistered,
    "addon_file": module.__file__,
}))
