"""The mesh steps (clean, fill holes, smooth) as the operators and the CLI run them: which objects,
where the reports go, and hole filling as a job that can run beside Blender's event loop.

Reports: each processed object gets a custom property ``colmap_bridge_<step>`` holding its report
as JSON, and the text block ``colmap_bridge_<step>.json`` (Text Editor) holds the last run's
document: ``{"step", "objects": {name: {"mm_per_unit", "summary", "report"}}}``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..geometry import CleanupOptions, HoleOptions, HoleReport, fill_holes
from ..options import SmoothSettings
from ..progress import Progress, part
from .jobs import BackgroundJob
from .mesh_ops import apply_filled, clean_object, editable_faces, mm_arrays, mm_per_unit_of, smooth_object

REPORT_PROPERTY = "colmap_bridge_{step}"
REPORT_TEXT = "colmap_bridge_{step}.json"


def has_faces(obj) -> bool:
    return obj is not None and obj.type == 'MESH' and len(obj.data.polygons) > 0


def mesh_targets(context: bpy.types.Context) -> list[bpy.types.Object]:
    """The selected mesh objects with faces, the active one first; point clouds (meshes without
    faces) are left out."""
    active = context.active_object
    chosen = [active] if has_faces(active) else []
    chosen += [o for o in context.selected_objects if has_faces(o) and o is not active]
    return chosen


@dataclass
class StepRun:
    """Per-object results of one step, in the order processed."""

    step: str
    objects: dict[str, dict] = field(default_factory=dict)

    def add(self, name: str, scale: float, report) -> None:
        self.objects[name] = {"mm_per_unit": scale, "summary": report.summary(), "report": report.to_dict()}

    def document(self, **extra) -> dict:
        return {"step": self.step, **extra, "objects": self.objects}

    def lines(self) -> list[str]:
        """One line per object for an operator report or the console."""
        return [f"{name}: " + entry["summary"].replace("\n  ", "; ") for name, entry in self.objects.items()]


def store_reports(run: StepRun) -> bpy.types.Text:
    """Put each object's report on the object and the whole run into a text block."""
    for name, entry in run.objects.items():
        bpy.data.objects[name][REPORT_PROPERTY.format(step=run.step)] = json.dumps(entry["report"])
    title = REPORT_TEXT.format(step=run.step)
    text = bpy.data.texts.get(title) or bpy.data.texts.new(title)
    text.clear()
    text.write(json.dumps(run.document(), indent=1) + "\n")
    return text


def _each(step: str, objects, work, progress: Progress | None) -> StepRun:
    """``work(obj, mm_per_unit)`` -> report for every object (each scale checked first, so a bad one
    stops the run before anything changed)."""
    scales = [mm_per_unit_of(obj) for obj in objects]
    run = StepRun(step)
    for i, (obj, scale) in enumerate(zip(objects, scales)):
        if progress is not None:
            progress(i / len(objects), obj.name)
        run.add(obj.name, scale, work(obj, scale))
    return run


def clean_objects(objects, options: CleanupOptions | None = None, progress: Progress | None = None) -> StepRun:
    return _each("clean", objects, lambda obj, scale: clean_object(obj, options, scale), progress)


def smooth_objects(objects, settings: SmoothSettings = SmoothSettings(), progress: Progress | None = None) -> StepRun:
    return _each("smooth", objects, lambda obj, scale: smooth_object(obj, settings.preset, settings.method,
                                                                     settings.iterations, scale), progress)


class FillHolesJob(BackgroundJob):
    """Hole filling for several objects as a :class:`.jobs.BackgroundJob`: the meshes are read when
    the job is made, :meth:`apply` writes the results back."""

    name = "fill holes"

    def __init__(self, objects: list[bpy.types.Object], options: HoleOptions):
        super().__init__()
        self.options = options
        self.inputs = [(obj.name, *mm_arrays(obj), editable_faces(obj)) for obj in objects]
        self.results: list[tuple[str, float, int, np.ndarray, np.ndarray, HoleReport]] = []

    def work(self, step) -> None:
        count = len(self.inputs)
        for i, (name, vertices, faces, scale, editable) in enumerate(self.inputs):
            per_object = part(step, i / count, (i + 1) / count, f"{name}: ")
            out_v, out_f, report = fill_holes(vertices, faces, self.options, progress=per_object,
                                              editable_faces=editable)
            self.results.append((name, scale, len(faces), out_v, out_f, report))

    def apply(self) -> StepRun:
        run = StepRun("fill_holes")
        for name, scale, n_faces, out_v, out_f, report in self.results:
            apply_filled(bpy.data.objects[name], n_faces, out_v, out_f, scale, report.rim)
            run.add(name, scale, report)
        return run
