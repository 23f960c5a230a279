"""Inputs for the Blender add-on tests, shared with benchmarks/bench_addon.py.

Everything expensive is cached under build/addon_fixtures/ and keyed by the content it came from,
so a rerun costs nothing and a changed sample or bridge rebuilds it.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / "build" / "addon_fixtures"
SAMPLE = REPO / "samples" / "face_rig"
SCRIPTS = Path(__file__).resolve().parent / "addon_scripts"


def _digest(*roots: Path) -> str:
    h = hashlib.sha256()
    for root in roots:
        for p in [root] if root.is_file() else sorted(root.rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(REPO)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:12]


def _cached(name: str, make, *sources: Path) -> Path:
    """CACHE/<name>-<digest of sources>, made by make(tmp_dir) and renamed into place atomically."""
    target = CACHE / f"{name}-{_digest(*sources)}"
    if target.exists():
        return target
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=CACHE))
    try:
        make(tmp)
        os.replace(tmp, target)
    except OSError:
        if not target.exists():
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def registered_addon():
    """A module fixture body: factory settings, the add-on registered for the module's tests."""
    import bpy

    import blender_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    yield
    blender_addon.unregister()


def sample_workspace() -> Path:
    """The sample's COLMAP dense workspace (import_rig), undistorted images and pycolmap 4 binary model."""
    from colmap_bridge import import_rig

    def make(tmp: Path):
        import_rig(SAMPLE, tmp / "workspace")

    return _cached("face_rig_ws", make, SAMPLE, REPO / "colmap_bridge") / "workspace"


def ground_truth_mesh() -> Path:
    from samples.generator.ground_truth import ensure_ground_truth

    return Path(ensure_ground_truth(str(SAMPLE))) / "ground_truth" / "frame_000" / "mesh.ply"


def sample_output() -> Path:
    """A bridge output folder built from the sample: workspace (import_rig), the true mesh as mesh.ply,
    a fused cloud made of the true mesh's vertices coloured from the texture camera 1C, and the
    manifest.json the bridge's writer makes of them."""
    workspace, mesh = sample_workspace(), ground_truth_mesh()

    def make(tmp: Path):
        import pycolmap
        from colmap_bridge.meshio import read_mesh, write_ply
        import cv2

        frame = tmp / "out" / "frame_000"
        frame.mkdir(parents=True)
        shutil.copytree(workspace, frame / "workspace", ignore=shutil.ignore_patterns("distorted"))
        shutil.copy2(mesh, frame / "mesh.ply")
        vertices, faces = read_mesh(mesh)
        rec = pycolmap.Reconstruction(str(workspace / "sparse"))
        image = next(i for i in rec.images.values() if "1C" in i.name)
        camera = rec.cameras[image.camera_id]
        cam_points = np.asarray(image.cam_from_world() * vertices)  # (n,3)
        uv = camera.img_from_cam(cam_points)
        photo = cv2.imread(str(workspace / "images" / image.name), cv2.IMREAD_COLOR)[..., ::-1]
        col = np.clip(np.floor(uv).astype(int), 0, [photo.shape[1] - 1, photo.shape[0] - 1])
        rgb = photo[col[:, 1], col[:, 0]]
        normals = np.zeros_like(vertices)
        np.add.at(normals, faces[:, 0], np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                                 vertices[faces[:, 2]] - vertices[faces[:, 0]]))
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        props = {"nx": normals[:, 0].astype("f4"), "ny": normals[:, 1].astype("f4"), "nz": normals[:, 2].astype("f4"),
                 "red": rgb[:, 0].copy(), "green": rgb[:, 1].copy(), "blue": rgb[:, 2].copy()}
        write_ply(frame / "fused.ply", vertices.astype("f4"), vertex_props=props)
        # the manifest as the bridge writes it (its writer, not a copy of the format)
        from colmap_bridge.pipeline.frame import FrameResult
        from colmap_bridge.rig.capture import load_capture
        from colmap_bridge.pipeline.run import write_manifest

        out = tmp / "out"
        result = FrameResult(key="000", folder=frame, workspace=frame / "workspace", fused=frame / "fused.ply",
                             mesh=frame / "mesh.ply", report=frame / "report.json")
        write_manifest(out, load_capture(SAMPLE), [result], matchers=("patchmatch",))

    return _cached("face_rig_out", make, SAMPLE, REPO / "colmap_bridge", Path(__file__)) / "out"


def synthetic_model(root: Path) -> dict[str, Path]:
    """A small posed model with awkward cameras, written as pycolmap 4 binary (rigs, frames) and as
    COLMAP 3.x-style text (cameras.txt, images.txt, points3D.txt only). Returns {"bin": dir, "txt": dir}."""
    import pycolmap

    cameras = [
        pycolmap.Camera(camera_id=1, model="PINHOLE", width=1000, height=800, params=[1500.0, 1800.0, 420.5, 555.25]),
        pycolmap.Camera(camera_id=2, model="PINHOLE", width=640, height=960, params=[1210.0, 990.0, 300.0, 500.0]),
        pycolmap.Camera(camera_id=3, model="SIMPLE_PINHOLE", width=1280, height=720, params=[1000.0, 700.0, 300.0]),
    ]
    rec = pycolmap.Reconstruction()
    rig = pycolmap.Rig(rig_id=1)
    rng = np.random.default_rng(7)
    for camera in cameras:
        rec.add_camera(camera)
    rig.add_ref_sensor(cameras[0].sensor_id)
    rig_poses = {}
    for camera in cameras[1:]:
        angle = rng.uniform(-0.4, 0.4)
        rotation = pycolmap.Rotation3d(np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0],
                                                 [-np.sin(angle), 0, np.cos(angle)]]))
        rig_poses[camera.camera_id] = pycolmap.Rigid3d(rotation, rng.uniform(-150, 150, 3))
        rig.add_sensor(camera.sensor_id, rig_poses[camera.camera_id])
    rec.add_rig(rig)
    frame = pycolmap.Frame(frame_id=1)
    frame.rig_id = 1
    tilt = 0.3
    frame.rig_from_world = pycolmap.Rigid3d(
        pycolmap.Rotation3d(np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])),
        np.array([20.0, -35.0, 900.0]))
    images = []
    for camera, name in zip(cameras, ("cam_a.png", "cam_b.png", "cam_c.png")):
        image = pycolmap.Image(image_id=camera.camera_id, camera_id=camera.camera_id, name=name)
        image.frame_id = 1
        frame.add_data_id(image.data_id)
        images.append(image)
    rec.add_frame(frame)
    for image in images:
        rec.add_image(image)
    for i, xyz in enumerate(rng.uniform(-120, 120, (20, 3))):
        rec.add_point3D(xyz, pycolmap.Track(), np.array([200, 100, 50], np.uint8))
    out = {"bin": root / "model_bin", "txt": root / "model_txt"}
    for path in out.values():
        path.mkdir(parents=True, exist_ok=True)
    rec.write(str(out["bin"]))
    rec.write_text(str(out["txt"]))
    for name in ("rigs.txt", "frames.txt"):
        (out["txt"] / name).unlink(missing_ok=True)
    return out


def projection_errors(result, model_dir: Path, points: np.ndarray) -> dict[str, float]:
    """Max |Blender pixel - pycolmap pixel| per imported camera for world points (model units)."""
    import pycolmap
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    import bpy

    from blender_addon.blender import cameras as bl_cameras

    rec = pycolmap.Reconstruction(str(model_dir))
    scene = bpy.context.scene
    scene.render.resolution_percentage = 100
    to_blender = np.array(result.root.matrix_world)[:3, :3] * result.plan.scale
    errors = {}
    for camera in result.cameras:
        image = next(i for i in rec.images.values() if i.name == camera["colmap_image"])
        reference = rec.cameras[image.camera_id].img_from_cam(np.asarray(image.cam_from_world() * points))
        scene.camera = camera
        bl_cameras.apply_render_settings(scene, camera)
        w, h = scene.render.resolution_x, scene.render.resolution_y
        ndc = np.array([world_to_camera_view(scene, camera, Vector(p)) for p in (points @ to_blender.T).tolist()])
        blender = np.stack([ndc[:, 0] * w, (1.0 - ndc[:, 1]) * h], axis=1)
        errors[camera.name] = float(np.abs(blender - reference).max())
    return errors


def run_script(script: str, *args: str, env: dict | None = None, timeout: float = 300) -> dict:
    """Run tests/addon_scripts/<script> in a fresh Python (bpy is once per process); the last stdout
    line is JSON."""
    done = subprocess.run([sys.executable, str(SCRIPTS / script), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})})
    if done.returncode != 0:
        raise AssertionError(f"{script} exited {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def punched_scan():
    """The hole-filling scenario of samples/holes.py (benchmarks/bench_holes.py measures it): the ground-truth face
    scan with 12 round holes 2-15 mm across. Returns (truth vertices, truth faces, punched
    vertices, punched faces) in mm; the punched mesh has no unreferenced vertices."""
    from samples.holes import punched_face_scan
    from blender_addon.geometry import topology

    v0, f0, punched, _, _ = punched_face_scan()
    v, f, _ = topology.remove_unused_vertices(v0, punched)
    return v0, f0, v, f


def add_scan_scene(vertices_mm: np.ndarray, faces: np.ndarray):
    """Build in the current (bpy) scene what an import leaves: a rotated root empty, under it the scan
    as mm data with object scale 0.001 and a face-less point cloud mesh, and a camera.
    Returns {"scan", "points", "camera"} objects."""
    import bpy

    from blender_addon.blender.mesh_arrays import mesh_from_arrays

    scene = bpy.context.scene
    root = bpy.data.objects.new("root", None)
    root.rotation_euler = (1.5707963, 0.0, 0.0)  # the importer's Z-up turn
    scan = bpy.data.objects.new("scan", mesh_from_arrays("scan", vertices_mm, faces))
    points = bpy.data.objects.new("points", mesh_from_arrays("points", vertices_mm[::7]))
    camera = bpy.data.objects.new("1A", bpy.data.cameras.new("1A"))
    camera.location = (0.1, -0.8, 0.05)
    for obj in (root, scan, points, camera):
        scene.collection.objects.link(obj)
    for obj in (scan, points):
        obj.parent = root
        obj.scale = (0.001, 0.001, 0.001)
    bpy.context.view_layer.update()
    return {"scan": scan, "points": points, "camera": camera}
