"""Install one platform's extension zip into a fresh user folder (BLENDER_USER_RESOURCES, set by the
caller) from the file alone, enable it, and report where its bundled packages were installed from.
Prints one JSON line.

    python tests/addon_scripts/install_platform_zip.py ZIP
"""
import importlib
import json
import sys
from pathlib import Path

import bpy

zip_path = Path(sys.argv[1])
package = "bl_ext.user_default.colmap_bridge"
bpy.ops.wm.read_factory_settings(use_empty=True)
installed = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default",
                                                     enable_on_install=True)
module = importlib.import_module(package)
site = Path(bpy.utils.user_resource('EXTENSIONS', path=".local")).resolve()
bundled = {}
for name in ("pycolmap", "xatlas", "OpenEXR"):
    found = sorted(str(p.relative_to(site)) for p in site.rglob(f"{name}*") if p.parent.name == "site-packages")
    bundled[name] = found
print(json.dumps({
    "installed": sorted(installed),
    "enabled": package in bpy.context.preferences.addons,
    "panel": hasattr(bpy.types, "VIEW3D_PT_colmap_bridge"),
    "addon_file": module.__file__,
    "bundled": bundled,
}))
