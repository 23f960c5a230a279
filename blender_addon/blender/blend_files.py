""".blend files for the headless commands: start empty, open, save atomically."""
from __future__ import annotations

from pathlib import Path

import bpy

from ..errors import UsageError
from ..export.atomic import write_atomically


def clear_scene() -> None:
    """Start from nothing (no default cube, camera, light) without reloading files or add-ons."""
    for name in ("objects", "meshes", "cameras", "lights", "materials", "images", "node_groups"):
        blocks = list(getattr(bpy.data, name))
        if blocks:
            bpy.data.batch_remove(blocks)
    scene = bpy.context.scene
    for child in list(scene.collection.children):
        scene.collection.children.unlink(child)
        if child.users == 0:
            bpy.data.collections.remove(child)


def open_blend(path: Path, field: str = "--into") -> None:
    """Open ``path``; UsageError naming ``field`` (the argument that gave it) when it is no .blend."""
    if not path.is_file():
        raise UsageError("expected an existing .blend file", file=path, field=field)
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    except RuntimeError as error:
        reason = str(error).strip().splitlines()[-1] if str(error).strip() else "unreadable"
        raise UsageError(f"not a readable .blend file ({reason})", file=path, field=field) from None


def save_blend(path: Path, field: str = "-o") -> Path:
    """Save atomically: a temporary .blend in the same folder, then renamed over ``path``."""
    path = Path(path).resolve()
    if path.suffix != ".blend":
        raise UsageError("expected a .blend file name", file=path, field=field)
    if not path.parent.is_dir():
        raise UsageError(f"the folder {path.parent} does not exist", file=path, field=field)
    return write_atomically(path, lambda temporary: bpy.ops.wm.save_as_mainfile(
        filepath=str(temporary), copy=True, check_existing=False, compress=False))
