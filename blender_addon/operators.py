"""Operators: each copies its properties into one options object and makes one call."""
from __future__ import annotations

import time
from pathlib import Path

import bpy

from .errors import AddonError, Cancelled, UsageError
from .geometry import CleanupOptions, HoleOptions, OuterBorder
from .io.bridge_process import SOME_FRAMES_FAILED, BridgeProcess, batch_arguments, bridge_command
from .io.plan import ImportOptions
from .options import (ATLAS_METHODS, FILE_UNITS_MM, FORMATS, RESOLUTIONS, TEXTURE_FILES, TEXTURE_FORMATS, UP_AXES,
                      BakeSettings, ExportSettings, ProcessOptions, SmoothSettings)
from .preferences import bridge_settings

# Property defaults come from the options dataclasses the CLI reads too (one place for each default).
_IMPORT, _CLEANUP, _HOLES, _SMOOTH = ImportOptions(), CleanupOptions(), HoleOptions(), SmoothSettings()
_BAKE, _EXPORT, _PROCESS = BakeSettings(), ExportSettings(), ProcessOptions()


def _options(op) -> ImportOptions:
    return ImportOptions(scale=op.scale, z_up=op.z_up, background_images=op.background_images,
                         image_planes=op.image_planes, points=op.points, mesh=op.mesh,
                         point_radius=op.point_radius)


def run_import(op, context, source: str) -> set[str]:
    """Import `source` for an operator: warnings and errors go to the operator's report."""
    from .blender.scene import import_reconstruction

    try:
        result = import_reconstruction(context, source, _options(op))
    except AddonError as error:
        op.report({'ERROR'}, str(error))
        return {'CANCELLED'}
    for warning in result.warnings:
        op.report({'WARNING'}, warning)
    op.report({'INFO'}, f"Imported {len(result.cameras)} cameras, {len(result.points)} point clouds, "
                        f"{len(result.meshes)} meshes from {result.plan.source}")
    return {'FINISHED'}


class ImportSettings:
    """Import options shared by the import operator and the reconstruct operator's import."""

    scale: bpy.props.FloatProperty(
        name="Scale", default=_IMPORT.scale, min=1e-9, soft_max=1.0, precision=4,
        description="Scene units per model unit: 0.001 turns the bridge's millimetres into metres")
    z_up: bpy.props.BoolProperty(
        name="Z up", default=_IMPORT.z_up,
        description="Turn the rig's up (manifest 'up', else the cameras' mean image up) to +Z")
    background_images: bpy.props.BoolProperty(name="Camera backgrounds", default=_IMPORT.background_images,
                                               description="Show each undistorted photo behind its camera view")
    image_planes: bpy.props.BoolProperty(name="Image planes", default=_IMPORT.image_planes,
                                         description="Add a textured plane filling each camera's view")
    points: bpy.props.BoolProperty(name="Point cloud", default=_IMPORT.points, description="Import fused.ply as points")
    mesh: bpy.props.BoolProperty(name="Mesh", default=_IMPORT.mesh, description="Import mesh.ply")
    point_radius: bpy.props.FloatProperty(name="Point radius (mm)", default=_IMPORT.point_radius, min=0.0,
                                          description="Radius of the rendered points, in model units")


class COLMAP_BRIDGE_OT_import(ImportSettings, bpy.types.Operator):
    """Import a colmap-bridge output folder, a COLMAP dense workspace or a sparse model"""

    bl_idname = "colmap_bridge.import_reconstruction"
    bl_label = "Import COLMAP Reconstruction"
    bl_options = {'REGISTER', 'UNDO'}

    directory: bpy.props.StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    filepath: bpy.props.StringProperty(subtype='FILE_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    filter_folder: bpy.props.BoolProperty(default=True, options={'HIDDEN'})
    filter_glob: bpy.props.StringProperty(default="manifest.json;*.bin;*.txt", options={'HIDDEN'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        chosen = self.filepath if self.filepath and Path(self.filepath).is_file() else self.directory
        if not chosen:
            self.report({'ERROR'}, "No folder chosen: pick an output folder, a dense workspace or a sparse model")
            return {'CANCELLED'}
        return run_import(self, context, chosen)


class COLMAP_BRIDGE_OT_use_camera(bpy.types.Operator):
    """Make the active camera the scene camera with its own render size and pixel aspect"""

    bl_idname = "colmap_bridge.use_camera"
    bl_label = "Look Through Camera"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == 'CAMERA'

    def execute(self, context):
        from .blender.cameras import apply_render_settings

        context.scene.camera = context.active_object
        apply_render_settings(context.scene, context.active_object)
        return {'FINISHED'}


class COLMAP_BRIDGE_OT_reconstruct(ImportSettings, bpy.types.Operator):
    """Run `colmap-bridge reconstruct` (or `batch`, for a sequence on Dask) on the capture folder (Esc cancels),
    then import the result"""

    bl_idname = "colmap_bridge.reconstruct"
    bl_label = "Reconstruct"

    capture: bpy.props.StringProperty(name="Capture", subtype='DIR_PATH')
    output: bpy.props.StringProperty(name="Output", subtype='DIR_PATH')
    import_result: bpy.props.BoolProperty(name="Import when done", default=True)
    # Empty: from the add-on preferences (scripts and tests may set them per call).
    bridge_executable: bpy.props.StringProperty(options={'HIDDEN', 'SKIP_SAVE'})
    bridge_arguments: bpy.props.StringProperty(options={'HIDDEN', 'SKIP_SAVE'})

    _process: BridgeProcess | None = None
    _timer = None

    def _start(self, context) -> bool:
        settings = context.scene.colmap_bridge
        self.capture = self.capture or bpy.path.abspath(settings.capture_dir)
        self.output = self.output or bpy.path.abspath(settings.output_dir)
        if not self.capture or not Path(self.capture).is_dir():
            self.report({'ERROR'}, f"Capture folder {self.capture!r} does not exist: choose the capture to reconstruct")
            return False
        if not self.output:
            self.report({'ERROR'}, "No output folder: choose where the reconstruction is written")
            return False
        executable, arguments = bridge_settings(context, batch=settings.use_batch)
        arguments = self.bridge_arguments or arguments
        if settings.use_batch:
            arguments = batch_arguments(arguments, settings.scheduler, settings.workers)
        command = bridge_command(self.bridge_executable or executable, arguments, self.capture, self.output)
        if command is None:
            self.report({'ERROR'}, "colmap-bridge not found: install it or set its command in the add-on preferences")
            return False
        self._process = BridgeProcess(command).start()
        context.window_manager.progress_begin(0, 1000)
        settings.running = True
        return True

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        if not self._start(context):
            return {'CANCELLED'}
        self._timer = context.window_manager.event_timer_add(0.25, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        """Blocking run (background mode, scripts): same process handling without a timer."""
        if not self._start(context):
            return {'CANCELLED'}
        while self._update(context).running:
            time.sleep(0.1)
        return self._finish(context)

    def modal(self, context, event):
        if event.type == 'ESC':
            self._process.cancel()
            self.report({'WARNING'}, "Reconstruction cancelled")
            return self._finish(context)
        if event.type == 'TIMER' and not self._update(context).running:
            return self._finish(context)
        return {'PASS_THROUGH'}

    def _update(self, context):
        state = self._process.poll()
        settings = context.scene.colmap_bridge
        if state.fraction is not None:
            context.window_manager.progress_update(int(state.fraction * 1000))
            settings.progress = state.fraction
        settings.status = state.last_line[:200]
        if context.workspace is not None:
            context.workspace.status_text_set(f"colmap-bridge: {state.last_line[:120]}  (Esc to cancel)")
        return state

    def _finish(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        settings = context.scene.colmap_bridge
        settings.running = False
        state = self._process.poll()
        if state.cancelled:
            return {'CANCELLED'}
        if state.returncode == SOME_FRAMES_FAILED and settings.use_batch:
            self.report({'WARNING'}, "Some frames failed (manifest.json lists why): " + " | ".join(self._process.tail(2)))
        elif state.returncode != 0:
            self.report({'ERROR'}, f"colmap-bridge exited with {state.returncode}: " + " | ".join(self._process.tail(3)))
            return {'CANCELLED'}
        settings.output_dir = self.output
        if self.import_result:
            return run_import(self, context, self.output)
        return {'FINISHED'}


# --- mesh steps: clean, fill holes, smooth ----------------------------------------------------

def _finish_step(op, run) -> set[str]:
    """Reports on the objects and in a text block; one INFO line per object."""
    from .blender.mesh_steps import store_reports

    text = store_reports(run)
    for line in run.lines():
        op.report({'INFO'}, line)
    op.report({'INFO'}, f"Report: Text Editor > {text.name}")
    return {'FINISHED'}


class ThreadedStep:
    """An operator over background jobs (:mod:`.blender.jobs`): ``_stages(context, progress)`` is a
    generator of :class:`~.blender.jobs.Stage` s that returns the operator's result set. ``execute``
    runs it blocking (scripts, background mode, Redo panel); ``invoke`` with a window runs each job
    in a thread while the modal handler shows progress and takes Esc, and the generator's Blender
    work between jobs in the main thread. Other events are swallowed so the data cannot change
    under a job. Bad input (AddonError) is reported and cancels; so does Esc, changing nothing."""

    job_label = "Working"
    _stages = None
    _stage = None
    _timer = None
    _progress = None

    def _stages_of(self, context, progress):
        raise NotImplementedError

    def execute(self, context):
        from .blender.jobs import run_stages
        from .blender.progress import ProgressDisplay

        try:
            with ProgressDisplay(context, 1000, self.job_label) as progress:
                return run_stages(self._stages_of(context, progress), progress)
        except Cancelled:
            self.report({'WARNING'}, f"{self.job_label} cancelled: nothing changed")
        except AddonError as error:
            self.report({'ERROR'}, str(error))
        return {'CANCELLED'}

    def invoke(self, context, event):
        from .blender.progress import ProgressDisplay

        if bpy.app.background or context.window is None:  # no event loop to drive a modal operator
            return self.execute(context)
        self._stage = None
        self._progress = ProgressDisplay(context, 1000, f"{self.job_label} (Esc cancels)").__enter__()
        self._stages = self._stages_of(context, self._progress)
        return self._next_stage(context)

    def _next_stage(self, context):
        """Main thread: the generator applies the finished job and goes on to the next one (or ends)."""
        try:
            self._stage = next(self._stages) if self._stage is None else self._stages.send(None)
        except StopIteration as done:
            self._stop(context)
            return done.value
        except Cancelled:
            self._stop(context)
            self.report({'WARNING'}, f"{self.job_label} cancelled: nothing changed")
            return {'CANCELLED'}
        except AddonError as error:
            self._stop(context)
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self._stage.job.start()
        if self._timer is None:
            self._timer = context.window_manager.event_timer_add(0.1, window=context.window)
            context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        job = self._stage.job
        if event.type == 'ESC':
            job.cancel()
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'}
        try:
            done = job.finished()
        except Exception as error:  # the worker's error, raised here in the main thread
            self._stop(context)
            self.report({'ERROR'}, f"{self.job_label} failed: {error}")
            return {'CANCELLED'}
        progress = self._stage.progress(self._progress)
        progress(job.fraction, job.message)
        if not done:
            return {'RUNNING_MODAL'}
        if job.cancelled:
            self._stop(context)
            self.report({'WARNING'}, f"{self.job_label} cancelled: nothing changed")
            return {'CANCELLED'}
        return self._next_stage(context)

    def _stop(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if self._stages is not None:
            self._stages.close()  # the generator's cleanup (temporary folders, scratch data) runs now
            self._stages = None
        if self._progress is not None:
            self._progress.__exit__(None, None, None)
            self._progress = None


class MeshStep:
    """Works on the active mesh object and the other selected ones (meshes with faces), in Object Mode."""

    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        from .blender.mesh_steps import mesh_targets

        if context.mode != 'OBJECT':
            cls.poll_message_set("Switch to Object Mode")
            return False
        if not mesh_targets(context):
            cls.poll_message_set("Select a mesh object with faces")
            return False
        return True


class COLMAP_BRIDGE_OT_clean_mesh(MeshStep, bpy.types.Operator):
    """Merge duplicated vertices, drop degenerate and repeated faces, split non-manifold edges and
    vertices, remove small islands"""

    bl_idname = "colmap_bridge.clean_mesh"
    bl_label = "Clean Mesh"

    merge_distance: bpy.props.FloatProperty(
        name="Merge distance (mm)", default=_CLEANUP.merge_distance_mm, min=0.0, precision=5,
        description="Vertices closer than this (same grid cell) are merged; 0 merges exact duplicates only")
    min_island_faces: bpy.props.IntProperty(
        name="Min island faces", default=_CLEANUP.min_island_faces, min=0,
        description="Pieces with fewer faces are removed")

    def execute(self, context):
        from .blender.mesh_steps import clean_objects, mesh_targets
        from .blender.progress import ProgressDisplay

        targets = mesh_targets(context)
        options = CleanupOptions(merge_distance_mm=self.merge_distance, min_island_faces=self.min_island_faces)
        try:
            with ProgressDisplay(context, 1000, "Cleaning mesh") as progress:
                run = clean_objects(targets, options, progress=progress)
        except AddonError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        return _finish_step(self, run)


class COLMAP_BRIDGE_OT_fill_holes(ThreadedStep, MeshStep, bpy.types.Operator):
    """Fill the holes of the scan smoothly (Liepa); the outer border stays open. Esc cancels"""

    bl_idname = "colmap_bridge.fill_holes"
    bl_label = "Fill Holes"

    max_diameter: bpy.props.FloatProperty(
        name="Max hole diameter (mm)", default=_HOLES.max_diameter_mm, min=0.0, soft_max=200.0,
        description="Holes wider than this are left open (and listed as skipped in the report)")
    max_edges: bpy.props.IntProperty(name="Max edges", default=_HOLES.max_edges, min=3,
                                     description="Holes with more boundary edges are left open")
    outer_border: bpy.props.EnumProperty(
        name="Outer border", default=OuterBorder(_HOLES.outer_border).value,
        items=((OuterBorder.LARGEST.value, "Largest loop",
                "The longest boundary loop of the mesh is the scan's border: kept open"),
               (OuterBorder.PER_ISLAND.value, "Largest per piece", "Each connected piece keeps its longest loop open"),
               (OuterBorder.NONE.value, "None", "Every loop is a hole (closed objects)")))
    fairing_order: bpy.props.EnumProperty(
        name="Fairing", default=str(_HOLES.fairing_order),
        items=(('2', "Curvature (C1)", "Bi-Laplacian: the patch continues the surrounding tangent planes"),
               ('1', "Membrane (C0)", "Laplacian: the patch meets the surroundings, tangents may kink"),
               ('0', "None", "Refined triangulation only")))

    job_label = "Filling holes"

    def _stages_of(self, context, progress):
        from .blender.jobs import Stage
        from .blender.mesh_steps import FillHolesJob, mesh_targets

        options = HoleOptions(max_diameter_mm=self.max_diameter, max_edges=self.max_edges,
                              outer_border=self.outer_border, fairing_order=int(self.fairing_order))
        job = FillHolesJob(mesh_targets(context), options)
        yield Stage(job)
        return _finish_step(self, job.apply())


class COLMAP_BRIDGE_OT_smooth(MeshStep, bpy.types.Operator):
    """Smooth the surface: light (Taubin, keeps volume) or aggressive (bilateral normal filtering,
    keeps creases), as the legacy ftype 0 and 2"""

    bl_idname = "colmap_bridge.smooth"
    bl_label = "Smooth"

    preset: bpy.props.EnumProperty(
        name="Preset", default=str(_SMOOTH.preset),
        items=(('0', "Light", "Legacy ftype 0: 5 Taubin iterations"),
               ('2', "Aggressive", "Legacy ftype 2: bilateral normal filtering, then 10 Taubin iterations")))
    method: bpy.props.EnumProperty(
        name="Method", default='PRESET',
        items=(('PRESET', "From preset", "The preset's method"),
               ('taubin', "Taubin", "Shrink and inflate steps: removes noise, keeps volume"),
               ('laplacian', "Laplacian", "Plain umbrella steps (shrinks)"),
               ('bilateral', "Bilateral", "Normal filtering that keeps creases")))
    iterations: bpy.props.IntProperty(name="Iterations", default=0, min=0, soft_max=100,
                                      description="0: the preset's")

    def execute(self, context):
        from .blender.mesh_steps import mesh_targets, smooth_objects
        from .blender.progress import ProgressDisplay

        try:
            settings = SmoothSettings(preset=int(self.preset), method=None if self.method == 'PRESET' else self.method,
                                      iterations=self.iterations or None)
            with ProgressDisplay(context, 1000, "Smoothing") as progress:
                run = smooth_objects(mesh_targets(context), settings, progress=progress)
        except AddonError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        return _finish_step(self, run)


# --- texture: bake, export, process ----------------------------------------------------------------------

def _baked_target(cls, context, need_bake: bool) -> bool:
    obj = context.active_object
    if context.mode != 'OBJECT':
        cls.poll_message_set("Switch to Object Mode")
        return False
    if obj is None or obj.type != 'MESH' or not len(obj.data.polygons):
        cls.poll_message_set("Make an imported mesh with faces the active object")
        return False
    if need_bake:
        from .blender.texture_steps import BAKE_PROPERTY

        if BAKE_PROPERTY not in obj:
            cls.poll_message_set("Bake Texture first")
            return False
    return True


class BakeProperties:
    """Bake settings shared by Bake Texture and Process; defaults from :class:`.options.BakeSettings`."""

    resolution: bpy.props.IntProperty(name="Resolution", default=_BAKE.resolution, min=RESOLUTIONS[0],
                                      max=RESOLUTIONS[1], soft_min=256,
                                      description="Texels per side of the square texture")
    padding: bpy.props.IntProperty(name="Padding", default=_BAKE.padding, min=0, soft_max=32,
                                   description="Texels of gutter between charts, filled by dilation")
    atlas: bpy.props.EnumProperty(
        name="UV atlas", default=_BAKE.atlas,
        items=tuple((method, label, text) for method, (label, text) in zip(ATLAS_METHODS, (
            ("Smart UV Project", "Blender's unwrapper: seconds for 200k triangles"),
            ("xatlas", "Fewer, tighter charts; minutes for 200k triangles")))))
    quality: bpy.props.BoolProperty(name="Quality report", default=_BAKE.quality,
                                    description="Re-render into each texture camera for the PSNR figures")

    def bake_settings(self, texture_format: str = _BAKE.texture_format) -> BakeSettings:
        return BakeSettings(resolution=self.resolution, padding=self.padding, atlas=self.atlas,
                            texture_format=texture_format, quality=self.quality)


class COLMAP_BRIDGE_OT_bake_texture(BakeProperties, ThreadedStep, bpy.types.Operator):
    """Bake the texture cameras' photos onto the active imported mesh: UV atlas, visibility,
    colour levelling, blending, filling (Esc cancels)"""

    bl_idname = "colmap_bridge.bake_texture"
    bl_label = "Bake Texture"
    bl_options = {'REGISTER', 'UNDO'}

    texture_format: bpy.props.EnumProperty(
        name="Texture", default=_BAKE.texture_format,
        items=tuple((fmt, fmt.upper(), text) for fmt, text in zip(TEXTURE_FORMATS, (
            "8-bit sRGB, packed into the .blend", "Linear float, packed into the .blend"))))

    job_label = "Baking texture"

    @classmethod
    def poll(cls, context):
        return _baked_target(cls, context, need_bake=False)

    def _stages_of(self, context, progress):
        from .blender.jobs import Stage
        from .blender.texture_steps import BakeJob, BakeRun, store_bake_reports

        job = BakeJob(context.active_object, self.bake_settings(self.texture_format))
        yield Stage(job)
        run = BakeRun({job.object_name: job.apply()})
        text = store_bake_reports(run)
        for line in run.lines():
            self.report({'INFO'}, line)
        self.report({'INFO'}, f"Report: Text Editor > {text.name}")
        return {'FINISHED'}


class ExportProperties:
    """Deliverable settings shared by Export and Process; defaults from :class:`.options.ExportSettings`."""

    obj_format: bpy.props.BoolProperty(name="OBJ + MTL", default="obj" in _EXPORT.formats)
    ply_format: bpy.props.BoolProperty(name="PLY", default="ply" in _EXPORT.formats,
                                       description="Vertex colours and normals")
    glb_format: bpy.props.BoolProperty(name="GLB", default="glb" in _EXPORT.formats,
                                       description="Binary glTF, texture embedded")
    gltf_format: bpy.props.BoolProperty(name="glTF", default="gltf" in _EXPORT.formats,
                                        description="glTF + .bin + texture file")
    units: bpy.props.EnumProperty(name="Units", default=_EXPORT.units,
                                  items=tuple((u, label, "") for u, label in zip(FILE_UNITS_MM, (
                                      "Metres", "Centimetres", "Millimetres"))))
    up_axis: bpy.props.EnumProperty(
        name="Up axis", default=_EXPORT.up_axis,
        description="File axis the rig's up becomes (OBJ, PLY; glTF is always +Y up)",
        items=tuple((a, a, "") for a in UP_AXES))
    exr: bpy.props.BoolProperty(name="EXR texture too", default="exr" in _EXPORT.textures,
                                description="Linear float beside the PNG")

    def export_settings(self) -> ExportSettings:
        """UsageError (field 'formats') when no format is ticked."""
        formats = tuple(f for f in FORMATS if getattr(self, f"{f}_format"))
        return ExportSettings(formats=formats, units=self.units, up_axis=self.up_axis,
                              textures=TEXTURE_FILES if self.exr else ("png",))


class COLMAP_BRIDGE_OT_export(ExportProperties, bpy.types.Operator):
    """Export the baked active mesh as the deliverable folder: models/ (OBJ+MTL, PLY, GLB, glTF),
    textures/, metadata/ (calibration, parameters, quality report), logs/"""

    bl_idname = "colmap_bridge.export"
    bl_label = "Export"
    bl_options = {'REGISTER'}

    directory: bpy.props.StringProperty(name="Folder", subtype='DIR_PATH',
                                        description="The deliverable folder (replaced as a whole)")
    filter_folder: bpy.props.BoolProperty(default=True, options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return _baked_target(cls, context, need_bake=True)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        from .blender.progress import ProgressDisplay
        from .blender.texture_steps import export_object

        if not self.directory:
            self.report({'ERROR'}, "No folder chosen for the deliverable")
            return {'CANCELLED'}
        out = Path(bpy.path.abspath(self.directory))
        try:
            settings = self.export_settings()
            with ProgressDisplay(context, 1, "Exporting") as progress:
                written = export_object(context.active_object, out, settings)
                progress.step("done")
        except (AddonError, OSError) as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Exported {', '.join(settings.formats)} to {out} ({len(written)} files)")
        return {'FINISHED'}


class COLMAP_BRIDGE_OT_process(BakeProperties, ExportProperties, ThreadedStep, bpy.types.Operator):
    """Process a bridge output folder frame by frame: import, clean, fill holes, bake, export one
    deliverable per frame (the batch path; the scene is left as it was). Esc cancels"""

    bl_idname = "colmap_bridge.process"
    bl_label = "Process Output Folder"
    bl_options = {'REGISTER'}

    # Empty: the panel's folders (scene settings).
    source: bpy.props.StringProperty(name="Output folder", subtype='DIR_PATH',
                                     description="The bridge's output folder (manifest.json)")
    directory: bpy.props.StringProperty(name="Deliverable", subtype='DIR_PATH',
                                        description="The deliverable folder, replaced as a whole (one subfolder "
                                                    "per frame when several)")
    frames: bpy.props.StringProperty(name="Frames", description="Comma-separated frame names; empty: every frame")
    holes: bpy.props.BoolProperty(name="Clean and fill holes", default=_PROCESS.holes)

    job_label = "Processing"

    def _stages_of(self, context, progress):
        from .blender.process import plan_process, process_stages

        settings = context.scene.colmap_bridge
        source = self.source or bpy.path.abspath(settings.output_dir)
        out = self.directory or bpy.path.abspath(settings.deliverable_dir)
        if not source or not out:
            raise UsageError("choose the bridge's output folder and the deliverable folder",
                             field="Output folder" if not source else "Deliverable")
        frames = tuple(f.strip() for f in self.frames.split(",") if f.strip()) or None
        options = ProcessOptions(frames=frames, holes=self.holes, bake=self.bake_settings(),
                                 export=self.export_settings())
        run = plan_process(source, out, options, fields={"source": "Output folder", "frames": "Frames",
                                                         "out": "Deliverable"})
        result = yield from process_stages(context, run, progress)
        for line in result.lines:
            self.report({'INFO'}, line)
        self.report({'INFO'}, f"Processed {len(result.deliverables)} frame(s) -> {result.out}")
        return {'FINISHED'}


def menu_import(self, context):
    self.layout.operator(COLMAP_BRIDGE_OT_import.bl_idname, text="COLMAP Reconstruction (colmap-bridge)")


CLASSES = (COLMAP_BRIDGE_OT_import, COLMAP_BRIDGE_OT_use_camera, COLMAP_BRIDGE_OT_reconstruct,
           COLMAP_BRIDGE_OT_clean_mesh, COLMAP_BRIDGE_OT_fill_holes, COLMAP_BRIDGE_OT_smooth,
           COLMAP_BRIDGE_OT_bake_texture, COLMAP_BRIDGE_OT_export, COLMAP_BRIDGE_OT_process)
