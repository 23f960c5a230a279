"""Headless use: `blender -b -c colmap_bridge SUBCOMMAND ...` and `python -m blender_addon SUBCOMMAND ...`.

Both call `main(argv)`. Subcommands live in one registry: a later step adds itself with

    @subcommand("fill-holes", "fill the mesh's holes", configure=lambda p: p.add_argument("blend"))
    def run_fill_holes(args) -> int: ...

Each subcommand is argparse over library calls: the options dataclasses (``options``,
``io.plan.ImportOptions``, ``geometry``) give the defaults, ``blender.*`` does the work
(``blender.process.process`` for ``process``). Exit codes: 0 done, 2 bad input (one line naming the
file and field: every :class:`~.errors.AddonError`, no traceback), 130 interrupted.
Blender requires the command id to be a Python identifier, hence `colmap_bridge`, not `colmap-bridge`.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .errors import AddonError, UsageError
from .export.atomic import atomic_dir, write_json
from .io.plan import ImportOptions
from .progress import console

COMMAND_ID = "colmap_bridge"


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


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        """One line (the standard usage block would make two or more), exit 2."""
        self.exit(2, f"{self.prog}: error: {message} (see --help for usage)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=COMMAND_ID, description="colmap-bridge inside Blender, without a window.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND", parser_class=_Parser)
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
    except AddonError as error:  # every bad input; the text names file and field on one line
        print(f"{COMMAND_ID}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{COMMAND_ID}: interrupted", file=sys.stderr)
        return 130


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

    from .blender.blend_files import clear_scene, open_blend, save_blend
    from .blender.scene import import_plan
    from .io.plan import plan_import

    if not args.scale > 0:
        raise UsageError(f"{args.scale}: expected a positive number", field="--scale")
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


# --- mesh steps: clean, fill-holes, smooth -----------------------------------------------------

MESH_SUFFIXES = (".blend", ".ply")


def _number(kind, check, expected: str):
    """An argparse type: the value converted by `kind` and passing `check`, else a one-line error."""
    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not check(value):
            raise argparse.ArgumentTypeError(f"{text!r}: expected {expected}")
        return value
    convert.__name__ = expected  # argparse names the type in its message
    return convert


_non_negative = _number(float, lambda v: v >= 0, "a number >= 0")
_positive = _number(float, lambda v: v > 0, "a number > 0")


def _configure_mesh_step(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help=".blend file, or mesh .ply in millimetres (bridge units)")
    parser.add_argument("-o", "--output", type=Path, required=True,
                        help=".blend, or .ply (one object, written in mm in the mesh's own axes)")
    parser.add_argument("--object", action="append", metavar="NAME",
                        help="mesh object to work on (repeat for several; default: every mesh object with faces)")
    parser.add_argument("--report", type=Path, metavar="REPORT.json", help="write the report here as JSON")


def _check_paths(args: argparse.Namespace) -> None:
    source, output = args.input.resolve(), args.output.resolve()
    if source.suffix.lower() not in MESH_SUFFIXES:
        raise UsageError("expected a .blend or .ply file", file=args.input, field="input")
    if not source.is_file():
        raise UsageError(f"missing, expected an existing {source.suffix} file", file=args.input, field="input")
    if output.suffix.lower() not in MESH_SUFFIXES:
        raise UsageError("expected a .blend or .ply file name", file=args.output, field="-o")
    for field, path in (("-o", output), ("--report", args.report and args.report.resolve())):
        if path is not None and not path.parent.is_dir():
            raise UsageError(f"the folder {path.parent} does not exist", file=path, field=field)
    if output == source or (args.report and args.report.resolve() == source):
        raise UsageError("is the input file; inputs are never overwritten, choose another name", file=args.output,
                         field="-o")
    if source.suffix.lower() == ".ply":
        from .io import ply

        ply.check_mesh(source)  # ReconstructionError names the file and what is wrong


def _load_targets(args: argparse.Namespace) -> list:
    """Open the input and pick the objects: --object names, else every mesh object with faces."""
    import bpy

    from .blender.blend_files import clear_scene, open_blend
    from .blender.mesh_files import load_ply_scene
    from .blender.mesh_steps import has_faces

    source = args.input
    if source.suffix.lower() == ".blend":
        open_blend(source, "input")
    else:
        clear_scene()
        load_ply_scene(bpy.context, source)
    meshes = sorted(o.name for o in bpy.data.objects if has_faces(o))
    if args.object:
        missing = [name for name in args.object if name not in meshes]
        if missing:
            raise UsageError(f"no mesh object with faces named {missing[0]!r}; expected one of {meshes}",
                             file=source, field="--object")
        names = list(dict.fromkeys(args.object))
    else:
        names = meshes
    if not names:
        raise UsageError("no mesh object with faces in it", file=source, field="input")
    if args.output.suffix.lower() == ".ply" and len(names) != 1:
        raise UsageError(f"a .ply holds one mesh, but {len(names)} were chosen ({names}); pick one with --object or "
                         "write a .blend", file=args.output, field="-o")
    return [bpy.data.objects[name] for name in names]


def _run_ply_step(args: argparse.Namespace, step: str, work) -> int:
    """A .ply to a .ply without Blender: ``work(vertices_mm, faces) -> (vertices, faces, source,
    moved, report[, between])`` (``between``: see io.ply_mesh.carry); the output keeps every
    vertex property of the input (see io.ply_mesh)."""
    from .blender.mesh_steps import StepRun
    from .export.atomic import write_bytes
    from .io.ply_mesh import carry, ply_mesh_bytes, read_ply_mesh

    mesh = read_ply_mesh(args.input)
    out_v, out_f, source, moved, report, *between = work(mesh.positions, mesh.faces)
    result = carry(mesh, out_v, out_f, source, moved=moved, between=between[0] if between else None)
    saved = write_bytes(args.output.resolve(), ply_mesh_bytes(result, (f"colmap-bridge {args.command}",)))
    run = StepRun(step)
    run.add(args.input.stem, 1.0, report)
    if args.report:
        write_json(args.report, run.document(input=str(args.input.resolve()), output=str(saved)))
    for line in run.lines():
        print(line)
    print(f"{args.command}: {args.input.name} ({len(mesh.vertex)} vertices) -> {saved} ({len(out_v)} vertices, "
          f"properties kept: {', '.join(mesh.vertex.dtype.names)})")
    return 0


def _run_mesh_step(args: argparse.Namespace, work, step: str | None = None, arrays=None) -> int:
    """Check everything, load, ``work(objects) -> StepRun``, then write the output and the report.
    A .ply to a .ply runs ``arrays`` on the file's own data instead (:func:`_run_ply_step`)."""
    import bpy

    from .blender.blend_files import save_blend
    from .blender.mesh_files import export_ply
    from .blender.mesh_steps import store_reports

    _check_paths(args)
    if arrays is not None and args.input.suffix.lower() == args.output.suffix.lower() == ".ply" and not args.object:
        from .io.ply_mesh import direct_step_possible

        if direct_step_possible(args.input):
            return _run_ply_step(args, step, arrays)
    objects = _load_targets(args)
    run = work(objects)  # SceneError for e.g. a non-uniform object scale
    store_reports(run)
    if args.output.suffix.lower() == ".ply":
        (name, entry), = run.objects.items()
        saved = export_ply(bpy.context, bpy.data.objects[name], args.output, entry["mm_per_unit"])
    else:
        saved = save_blend(args.output)
    if args.report:
        write_json(args.report, run.document(input=str(args.input.resolve()), output=str(saved)))
    for line in run.lines():
        print(line)
    print(f"{args.command}: {len(run.objects)} object(s) -> {saved}")
    return 0


def _configure_clean(parser: argparse.ArgumentParser) -> None:
    from .geometry import CleanupOptions

    defaults = CleanupOptions()
    _configure_mesh_step(parser)
    parser.add_argument("--merge-distance", type=_non_negative, default=defaults.merge_distance_mm, metavar="MM",
                        help="merge vertices closer than this (default %(default)s mm; 0: exact duplicates)")
    parser.add_argument("--min-island-faces", type=int, default=defaults.min_island_faces, metavar="N",
                        help="remove pieces with fewer faces (default %(default)s)")


@subcommand("clean", "repair a mesh's topology (duplicates, degenerate faces, non-manifold, islands)",
            _configure_clean)
def run_clean(args: argparse.Namespace) -> int:
    from .blender.mesh_steps import clean_objects
    from .geometry import CleanupOptions

    options = CleanupOptions(merge_distance_mm=args.merge_distance, min_island_faces=args.min_island_faces)

    def arrays(vertices, faces):
        from .geometry import clean_mesh
        from .geometry.cleanup import source_vertices

        out_v, out_f, report = clean_mesh(vertices, faces, options)
        return out_v, out_f, source_vertices(vertices, out_v), False, report

    return _run_mesh_step(args, lambda objects: clean_objects(objects, options, console), "clean", arrays)


def _configure_fill_holes(parser: argparse.ArgumentParser) -> None:
    from .geometry import HoleOptions, OuterBorder

    defaults = HoleOptions()
    _configure_mesh_step(parser)
    parser.add_argument("--max-diameter", type=_positive, default=defaults.max_diameter_mm, metavar="MM",
                        help="leave wider holes open (default %(default)s mm)")
    parser.add_argument("--max-edges", type=_number(int, lambda v: v >= 3, "a whole number >= 3"),
                        default=defaults.max_edges, metavar="N",
                        help="leave holes with more boundary edges open (default %(default)s)")
    parser.add_argument("--maxedgelen", type=_positive, default=None, metavar="MM",
                        help="legacy maxedgelen: skip holes with a longer boundary edge (default: off)")
    parser.add_argument("--outer-border", choices=[b.value for b in OuterBorder], default=defaults.outer_border.value,
                        help="which loops stay open (default %(default)s)")
    parser.add_argument("--fairing-order", type=int, choices=(0, 1, 2), default=defaults.fairing_order,
                        help="0 none, 1 membrane (C0), 2 curvature (C1, default)")


@subcommand("fill-holes", "fill a scan's holes (Liepa); the outer border stays open", _configure_fill_holes)
def run_fill_holes(args: argparse.Namespace) -> int:
    from .blender.mesh_steps import FillHolesJob
    from .geometry import HoleOptions

    options = HoleOptions(max_diameter_mm=args.max_diameter, max_edges=args.max_edges, maxedgelen=args.maxedgelen,
                          outer_border=args.outer_border, fairing_order=args.fairing_order)
    def arrays(vertices, faces):
        import numpy as np

        from .geometry import fill_holes
        from .geometry.topology import remove_unused_vertices

        out_v, out_f, report = fill_holes(vertices, faces, options, progress=console)
        source = np.concatenate([np.arange(len(vertices)), np.full(len(out_v) - len(vertices), -1)])
        split = len(vertices) + np.arange(len(report.rim.split_t))
        # vertices the rim merges left unused are dropped (the others keep their order)
        out_v, out_f, remap = remove_unused_vertices(out_v, out_f)
        between = (remap[split], report.rim.split_edges[:, 0], report.rim.split_edges[:, 1], report.rim.split_t)
        return out_v, out_f, source[remap >= 0], False, report, between

    return _run_mesh_step(args, lambda objects: FillHolesJob(objects, options).run(console).apply(), "fill_holes",
                          arrays)


def _configure_smooth(parser: argparse.ArgumentParser) -> None:
    from .geometry import PRESETS
    from .geometry.smoothing import Method
    from .options import SmoothSettings

    _configure_mesh_step(parser)
    parser.add_argument("--preset", type=int, choices=sorted(PRESETS), default=SmoothSettings().preset,
                        help="legacy ftype: 0 light (Taubin), 2 aggressive (bilateral + Taubin); default %(default)s")
    parser.add_argument("--method", choices=[m.value for m in Method], help="override the preset's method")
    parser.add_argument("--iterations", type=_number(int, lambda v: v >= 1, "a whole number >= 1"), metavar="N",
                        help="override the preset's iteration count")


@subcommand("smooth", "smooth a mesh (legacy ftype presets 0 light, 2 aggressive)", _configure_smooth)
def run_smooth(args: argparse.Namespace) -> int:
    from .blender.mesh_steps import smooth_objects
    from .options import SmoothSettings

    settings = SmoothSettings(preset=args.preset, method=args.method, iterations=args.iterations)

    def arrays(vertices, faces):
        import numpy as np

        from .geometry import smooth

        out_v, report = smooth(vertices, faces, preset=settings.preset, method=settings.method,
                               iterations=settings.iterations)
        return out_v, faces, np.arange(len(vertices)), True, report

    return _run_mesh_step(args, lambda objects: smooth_objects(objects, settings, console), "smooth", arrays)


# --- texture: bake, export, process ----------------------------------------------------------

def _configure_bake_options(parser: argparse.ArgumentParser) -> None:
    from .options import ATLAS_METHODS, RESOLUTIONS, BakeSettings

    defaults, (low, high) = BakeSettings(), RESOLUTIONS
    parser.add_argument("--resolution", type=_number(int, lambda v: low <= v <= high, f"a whole number {low}..{high}"),
                        default=defaults.resolution, metavar="TEXELS", help="texture size (square, default %(default)s)")
    parser.add_argument("--padding", type=_number(int, lambda v: v >= 0, "a whole number >= 0"), default=defaults.padding,
                        metavar="TEXELS", help="gutter between charts (default %(default)s)")
    parser.add_argument("--atlas", choices=ATLAS_METHODS, default=defaults.atlas,
                        help="UV atlas: Blender's Smart UV Project (smart, seconds) or xatlas (minutes); "
                             "default %(default)s")
    parser.add_argument("--no-quality", action="store_true", help="skip the PSNR re-rendering of the quality report")


def _bake_settings(args: argparse.Namespace, texture_format: str | None = None):
    from .options import BakeSettings

    return BakeSettings(resolution=args.resolution, padding=args.padding, atlas=args.atlas,
                        texture_format=texture_format or BakeSettings().texture_format, quality=not args.no_quality)


def _configure_export_options(parser: argparse.ArgumentParser) -> None:
    from .options import FILE_UNITS_MM, FORMATS, UP_AXES, ExportSettings

    defaults = ExportSettings()
    parser.add_argument("--formats", type=_formats, default=defaults.formats, metavar="LIST",
                        help=f"comma-separated: {','.join(FORMATS)} (default {','.join(defaults.formats)})")
    parser.add_argument("--units", choices=tuple(FILE_UNITS_MM), default=defaults.units,
                        help="file units (default %(default)s)")
    parser.add_argument("--up-axis", choices=UP_AXES, default=defaults.up_axis,
                        help="file axis the rig's up becomes in OBJ/PLY (default %(default)s; glTF is always +Y)")
    parser.add_argument("--no-exr", action="store_true", help="PNG texture only")


def _formats(text: str) -> tuple[str, ...]:
    from .options import FORMATS as known

    chosen = tuple(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    if not chosen or any(f not in known for f in chosen):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated list of {', '.join(known)}")
    return chosen


def _export_settings(args: argparse.Namespace):
    from .options import TEXTURE_FILES, ExportSettings

    return ExportSettings(formats=args.formats, units=args.units, up_axis=args.up_axis,
                          textures=("png",) if args.no_exr else TEXTURE_FILES)


def _blend_objects(args: argparse.Namespace, wanted) -> list:
    """Open IN.blend and pick --object names, else every mesh that ``wanted(obj)`` accepts."""
    import bpy

    from .blender.blend_files import open_blend
    from .blender.mesh_steps import has_faces

    open_blend(args.input, "input")
    candidates = sorted(o.name for o in bpy.data.objects if has_faces(o) and wanted(o))
    if args.object:
        missing = [name for name in args.object if name not in candidates]
        if missing:
            raise UsageError(f"no suitable mesh named {missing[0]!r}; expected one of {candidates}",
                             file=args.input, field="--object")
        candidates = list(dict.fromkeys(args.object))
    if not candidates:
        raise UsageError("no suitable mesh object in it", file=args.input, field="input")
    return [bpy.data.objects[name] for name in candidates]


def _configure_bake(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help=".blend with a mesh imported by colmap-bridge")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the .blend to write (baked)")
    parser.add_argument("--object", action="append", metavar="NAME",
                        help="mesh to bake (repeat for several; default: every imported mesh)")
    from .options import TEXTURE_FORMATS, BakeSettings

    _configure_bake_options(parser)
    parser.add_argument("--texture-format", choices=TEXTURE_FORMATS, default=BakeSettings().texture_format,
                        help="how the texture is packed into the .blend (default %(default)s)")
    parser.add_argument("--report", type=Path, metavar="REPORT.json", help="write the bake report here as JSON")


def _check_blend_input(args: argparse.Namespace) -> None:
    if args.input.suffix.lower() != ".blend" or not args.input.is_file():
        raise UsageError("expected an existing .blend file", file=args.input, field="input")


def _imported(obj) -> bool:
    from .blender.texture_steps import _imported_ancestors

    return _imported_ancestors(obj)[0] is not None


@subcommand("bake", "bake the texture cameras' photos onto imported meshes", _configure_bake)
def run_bake(args: argparse.Namespace) -> int:
    from .blender.blend_files import save_blend
    from .blender.texture_steps import bake_objects, store_bake_reports

    _check_blend_input(args)
    if args.output.resolve() == args.input.resolve():
        raise UsageError("is the input file; inputs are never overwritten, choose another name", file=args.output,
                         field="-o")
    settings = _bake_settings(args, args.texture_format)
    objects = _blend_objects(args, _imported)
    run = bake_objects(objects, settings, console)
    store_bake_reports(run)
    saved = save_blend(args.output)
    if args.report:
        write_json(args.report, {"step": "bake", "input": str(args.input.resolve()), "output": str(saved),
                                 "objects": run.objects})
    for line in run.lines():
        print(line)
    print(f"bake: {len(run.objects)} object(s) -> {saved}")
    return 0


def _configure_export(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help=".blend with a baked mesh")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DELIVERABLE_DIR",
                        help="deliverable folder (models/ textures/ metadata/ logs/), replaced as a whole")
    parser.add_argument("--object", action="append", metavar="NAME",
                        help="baked mesh to export (default: every baked mesh; several go to one subfolder each)")
    _configure_export_options(parser)


def _baked(obj) -> bool:
    from .blender.texture_steps import BAKE_PROPERTY

    return BAKE_PROPERTY in obj


@subcommand("export", "write the deliverable folder of baked meshes", _configure_export)
def run_export(args: argparse.Namespace) -> int:
    import bpy

    from .blender.texture_steps import export_object
    from .export.deliverable import check_deliverable_path

    _check_blend_input(args)
    out = check_deliverable_path(args.output, [args.input], "-o")
    settings = _export_settings(args)
    objects = _blend_objects(args, _baked)
    if len(objects) == 1:
        export_object(objects[0], out, settings)
    else:
        with atomic_dir(out) as tmp:
            for obj in objects:
                export_object(obj, tmp / bpy.path.clean_name(obj.name), settings)
    print(f"export: {', '.join(o.name for o in objects)} -> {out}")
    return 0


def _configure_process(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="output folder of `colmap-bridge reconstruct` (manifest.json)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DELIVERABLE_DIR",
                        help="deliverable folder, replaced as a whole (one subfolder per frame when several)")
    parser.add_argument("--frames", type=lambda t: [f.strip() for f in t.split(",") if f.strip()], metavar="LIST",
                        help="comma-separated frame names (default: every frame with a mesh)")
    parser.add_argument("--no-holes", action="store_true", help="skip cleaning and hole filling")
    _configure_bake_options(parser)
    _configure_export_options(parser)


@subcommand("process", "import -> clean + fill holes -> bake -> export, for each frame of a bridge output folder",
            _configure_process)
def run_process(args: argparse.Namespace) -> int:
    import bpy

    from .blender.blend_files import clear_scene
    from .blender.process import process
    from .options import ProcessOptions

    options = ProcessOptions(frames=None if args.frames is None else tuple(args.frames), holes=not args.no_holes,
                             bake=_bake_settings(args), export=_export_settings(args))
    clear_scene()  # the first frame starts from nothing, as each later one does (process removes what it made)
    result = process(bpy.context, args.source, args.output, options, progress=console,
                     fields={"frames": "--frames", "out": "-o"})
    for line in result.lines:
        print(line)
    print(f"process: {len(result.deliverables)} frame(s) -> {result.out}")
    return 0


def register() -> object:
    """Register `blender -c colmap_bridge`; returns the handle for unregister()."""
    import bpy

    return bpy.utils.register_cli_command(COMMAND_ID, main)


def unregister(handle) -> None:
    import bpy

    bpy.utils.unregister_cli_command(handle)
