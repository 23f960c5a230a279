"""``process``: a bridge output folder -> one deliverable per frame (import, clean + fill holes, bake,
export), the batch path the CLI's ``process`` subcommand and the Process operator share.

:func:`process` is the plain blocking call. :func:`process_stages` is the same work as a
generator of :class:`.jobs.Stage` s: it hands out hole filling and the bake as background jobs
and does everything that touches Blender itself, in the main thread, between them, so a modal
operator can run the jobs in a thread (progress, Esc) while :func:`.jobs.run_stages` runs them
in line. Each frame is built in the current scene and its data-blocks are removed once its
deliverable is written: the scene is left as it was. Several frames go to one subfolder each
(``frame_<name>``), the deliverable folder appears whole or not at all.
"""
from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import bpy

from ..errors import UsageError
from ..export.atomic import atomic_dir
from ..export.deliverable import check_deliverable_path
from ..io.plan import FramePlan, ImportOptions, ImportPlan, plan_import
from ..options import ProcessOptions
from ..progress import Progress, checked
from .jobs import Stage, Stages, run_stages
from .mesh_steps import FillHolesJob, clean_objects
from .scene import data_blocks, import_plan, remove_new
from .texture_steps import BakeJob, BakeRun, export_object

IMPORT = ImportOptions(points=False, background_images=False)  # the mesh and its cameras are all a bake needs
# Shares of a frame's progress: import, clean, fill holes, bake, export.
SHARES = {"import": 0.0, "clean": 0.05, "fill holes": 0.1, "bake": 0.3, "export": 0.9, "done": 1.0}


@dataclass
class ProcessPlan:
    """A checked ``process`` run: the bridge output folder, the frames to do, where the deliverable goes."""

    plan: ImportPlan
    frames: list[FramePlan]
    out: Path
    options: ProcessOptions


@dataclass
class ProcessResult:
    out: Path
    deliverables: dict[str, Path] = field(default_factory=dict)  # frame -> its deliverable folder
    lines: list[str] = field(default_factory=list)  # one summary line per frame


def plan_process(source: str | Path, out: str | Path, options: ProcessOptions = ProcessOptions(), *,
                 fields: Mapping[str, str] | None = None) -> ProcessPlan:
    """Check everything before anything is touched: ``source`` is a bridge output folder, the chosen
    frames exist and have a mesh, ``out`` is a folder name outside the input. ``fields`` names the
    arguments as the caller shows them (``{"source": ..., "frames": ..., "out": ...}``, e.g. the
    CLI's ``-o``) in the AddonError raised otherwise."""
    name = {"source": "source", "frames": "frames", "out": "out", **(fields or {})}
    plan = plan_import(source, IMPORT)
    if plan.kind != "output":
        raise UsageError(f"expected the bridge's output folder with manifest.json, found a {plan.kind}",
                         file=source, field=name["source"])
    frames, names = plan.frames, [f.name for f in plan.frames]
    if options.frames is not None:
        unknown = [w for w in options.frames if w not in names]
        if unknown or not options.frames:
            raise UsageError(f"no frame {unknown[0] if unknown else '(none)'!r}; expected some of {names}",
                             file=plan.source, field=name["frames"])
        frames = [f for f in frames if f.name in options.frames]
    for frame in frames:
        if frame.mesh is None:
            raise UsageError(f"null for frame {frame.name!r}; process needs a mesh to texture (choose other "
                             f"{name['frames']})", file=plan.source, field=f"frames[{names.index(frame.name)}].mesh")
    out = check_deliverable_path(out, [plan.source.parent], name["out"])
    return ProcessPlan(plan=plan, frames=frames, out=out, options=options)


def process_stages(context: bpy.types.Context, run: ProcessPlan,
                   progress: Progress | None = None) -> Stages[ProcessResult]:
    """The work of a planned run as stages (see the module's text); ``progress`` gets the main-thread
    steps, a driver (:func:`.jobs.run_stages`, an operator's modal handler) reports the jobs'."""
    result = ProcessResult(out=run.out)
    started = time.perf_counter()  # quality.json's total: the command from here to each frame's export
    n = len(run.frames)
    if n == 1:
        yield from _frame_stages(context, run, run.frames[0], run.out, (0.0, 1.0), progress, result, started)
    else:
        with atomic_dir(run.out) as tmp:
            for i, frame in enumerate(run.frames):
                yield from _frame_stages(context, run, frame, tmp / f"frame_{frame.name}", (i / n, (i + 1) / n),
                                         progress, result, started)
        result.deliverables = {k: run.out / v.relative_to(tmp) for k, v in result.deliverables.items()}
    return result


def process(context: bpy.types.Context, source: str | Path, out: str | Path,
            options: ProcessOptions = ProcessOptions(), *, progress: Progress | None = None,
            fields: Mapping[str, str] | None = None) -> ProcessResult:
    """Every chosen frame of the bridge output folder ``source`` to a deliverable in ``out``, blocking.
    Raises AddonError (nothing written) for bad input, Cancelled when ``progress`` returned False."""
    return run_stages(process_stages(context, plan_process(source, out, options, fields=fields), progress), progress)


def _frame_stages(context, run: ProcessPlan, frame: FramePlan, out: Path, share: tuple[float, float],
                  progress: Progress | None, result: ProcessResult, started: float) -> Iterator[Stage]:
    start, stop = share

    def at(stage: str) -> float:
        return start + (stop - start) * SHARES[stage]

    step = checked(progress)
    label = f"frame {frame.name}: "
    options = run.options
    clock = [time.perf_counter()]
    timings: dict[str, float] = {}

    def lap(name: str) -> None:
        now = time.perf_counter()
        timings[name] = round(now - clock[0], 3)
        clock[0] = now

    with _scratch(context):
        step(at("import"), f"{label}import")
        imported = import_plan(context, replace(run.plan, frames=[frame]), IMPORT)
        obj = imported.meshes[0]
        log = [f"process {run.plan.source} frame {frame.name!r}",
               f"import: {len(obj.data.vertices)} vertices, {len(obj.data.polygons)} faces, "
               f"{len(imported.cameras)} cameras"]
        lap("import")
        steps = {}
        if options.holes:
            step(at("clean"), f"{label}clean")
            cleaned = clean_objects([obj], options.cleanup)
            lap("clean")
            job = FillHolesJob([obj], options.fill)
            yield Stage(job, at("fill holes"), at("bake"), f"{label}fill holes: ")
            for done in (cleaned, job.apply()):
                steps[done.step] = done.objects[obj.name]
                log.extend(f"{done.step}: {line}" for line in done.lines())
            lap("fill holes")
        clock[0] = time.perf_counter()  # the bake times itself, its atlas included
        job = BakeJob(obj, options.bake)
        yield Stage(job, at("bake"), at("export"), f"{label}bake: ")
        baked = BakeRun({job.object_name: job.apply()})
        log.extend(f"bake: {line}" for line in baked.lines())
        step(at("export"), f"{label}export")
        metadata = {"mesh_steps.json": {"frame": frame.name, "steps": steps}} if steps else {}
        export_object(obj, out, options.export, name=f"frame_{frame.name}" if frame.name else "model", log=log,
                      metadata=metadata, started=started, timings=timings, baked=job.baked)
        step(at("done"), f"{label}done")
    result.deliverables[frame.name] = out
    result.lines.append(f"frame {frame.name}: " + baked.lines()[0])


@contextlib.contextmanager
def _scratch(context: bpy.types.Context) -> Iterator[None]:
    """Data-blocks made inside are removed at the end (also on an error or a cancel); the scene
    camera and render size an import sets are restored."""
    scene, render = context.scene, context.scene.render
    camera = scene.camera
    size = (render.resolution_x, render.resolution_y, render.pixel_aspect_x, render.pixel_aspect_y)
    before = data_blocks()
    try:
        yield
    finally:
        remove_new(before)
        scene.camera = camera
        render.resolution_x, render.resolution_y, render.pixel_aspect_x, render.pixel_aspect_y = size
