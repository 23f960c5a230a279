"""Headless use: `blender -b -c colmap_bridge SUBCOMMAND ...` and `python -m blender_addon SUBCOMMAND ...`.

Both call `main(argv)`. Subcommands live in one registry: a later step adds itself with

    @subcommand("fill-holes", "fill the mesh's holes", configure=lambda p: p.add_argument("blend"))
    def run_fill_holes(args) -> int: ...

Exit codes: 0 done, 2 bad input (one line naming the file, no traceback), 130 interrupted.
Blender requires the command id to be a Python identifier, hence `colmap_bridge`, not `colmap-bridge`.
"""
from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .io.errors import ReconstructionError
from .io.plan import ImportOptions

COMMAND_ID = "colmap_bridge"


class UsageError(Exception):
    """Bad command-line input other than the reconstruction itself (exit 2)."""


@dataclass(frozen=True)
class Subcommand:
    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


SUBCOMMANDS: dict[str, Subcommand] = {}


def subcommand(name: str, help: str, configure: Callable[[argparse.ArgumentParser], None]):
    def add(run: Callable[[argparse.Namespace], int]):
        SUBCOMMANDS[name] = Subcommand(name, help, configure, run)
        return run
    return add


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=COMMAND_ID, description="colmap-bridge inside Blender, without a window.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for entry in SUBCOMMANDS.values():
        sub = commands.add_parser(entry.name, help=entry.help, description=entry.help)
        entry.configure(sub)
        sub.set_defaults(run=entry.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exit_:  # argparse: --help (0) or a usage error (2); never end Blender's process
        return int(exit_.code or 0)
    try:
        return int(args.run(args))
    except (ReconstructionError, UsageError) as error:
        print(f"{COMMAND_ID}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{COMMAND_ID}: interrupted", file=sys.stderr)
        return 130


# --- blend files ------------------------------------------------------------------------------

def clear_scene() -> None:
    """Start from nothing (no default cube, camera, light) without reloading files or add-ons."""
    import bpy

    for name in ("objects", "meshes", "cameras", "lights", "materials", "images", "node_groups"):
        blocks = list(getattr(bpy.data, name))
        if blocks:
            bpy.data.batch_remove(blocks)
    scene = bpy.context.scene
    for child in list(scene.collection.children):
        scene.collection.children.unlink(child)
        if child.users == 0:
            bpy.data.collections.remove(child)


def open_blend(path: Path) -> None:
    import bpy

    if not path.is_file():
        raise UsageError(f"{path}: --into: expected an existing .blend file")
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)


def save_blend(path: Path) -> Path:
    """Save atomically: a temporary .blend in the same folder, then renamed over `path`."""
    import bpy

    path = Path(path).resolve()
    if path.suffix != ".blend":
        raise UsageError(f"{path}: -o: expected a .blend file name")
    if not path.parent.is_dir():
        raise UsageError(f"{path}: -o: the folder {path.parent} does not exist")
    temporary = path.with_name(f".{path.stem}.{os.getpid()}.partial.blend")
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(temporary), copy=True, check_existing=False, compress=False)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


# --- import -----------------------------------------------------------------------------------

def _configure_import(parser: argparse.ArgumentParser) -> None:
    defaults = ImportOptions()
    parser.add_argument("source", type=Path, help="bridge output folder (manifest.json), COLMAP dense workspace "
                                                  "or sparse model folder (.bin or .txt)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the .blend file to write")
    parser.add_argument("--into", type=Path, help="add to this .blend instead of an empty scene")
    parser.add_argument("--scale", type=float, default=defaults.scale,
                        help="scene units per model unit (default %(default)s: millimetres to metres)")
    parser.add_argument("--no-z-up", action="store_true", help="keep the model's axes (no Z-up rotation)")
    parser.add_argument("--no-backgrounds", action="store_true", help="no photos behind the cameras")
    parser.add_argument("--image-planes", action="store_true", help="add a textured plane in front of each camera")
    parser.add_argument("--no-points", action="store_true", help="skip fused.ply")
    parser.add_argument("--no-mesh", action="store_true", help="skip mesh.ply")
    parser.add_argument("--point-radius", type=float, default=defaults.point_radius,
                        help="rendered point radius in model units (default %(default)s mm)")


@subcommand("import", "import a reconstruction and save it as a .blend file", _configure_import)
def run_import(args: argparse.Namespace) -> int:
    import bpy

    from .blender.scene import import_plan
    from .io.plan import plan_import

    if not args.scale > 0:
        raise UsageError(f"--scale {args.scale}: expected a positive number")
    options = ImportOptions(scale=args.scale, z_up=not args.no_z_up, background_images=not args.no_backgrounds,
                            image_planes=args.image_planes, points=not args.no_points, mesh=not args.no_mesh,
                            point_radius=args.point_radius)
    plan = plan_import(args.source, options)  # every check before a file is opened or a scene cleared
    if args.into:
        open_blend(args.into)
    else:
        clear_scene()
    result = import_plan(bpy.context, plan, options)
    for warning in result.warnings:
        print(f"{COMMAND_ID}: warning: {warning}", file=sys.stderr)
    saved = save_blend(args.output)
    print(f"{len(result.cameras)} cameras, {len(result.points)} point clouds, {len(result.meshes)} meshes -> {saved}")
    return 0


def register() -> object:
    """Register `blender -c colmap_bridge`; returns the handle for unregister()."""
    import bpy

    return bpy.utils.register_cli_command(COMMAND_ID, main)


def unregister(handle) -> None:
    import bpy

    bpy.utils.unregister_cli_command(handle)
