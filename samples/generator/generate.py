"""Write a sample rig capture in the legacy face system's layout, with its ground truth.

    OUT/calib/calib_1A.tka ...             3dMD-style calibration (read by colmap-bridge)
    OUT/tsai/calib_1A.cal ...              the same cameras as Willson-style Tsai files
    OUT/frame_000/STEREO_1A_000.bmp ...    grey speckle images (1A/1B, 2A/2B), colour TEXTURE_1C/2C
    OUT/ground_truth/frame_000/mesh.ply    subject mesh, world mm; face property stereo_views
    OUT/ground_truth/frame_000/depth_1A.exr  camera z (mm) per raw pixel (centre sampled), 0 = background
    OUT/ground_truth/frame_000/mask_1A.png   255 where the surface is seen by >= 2 stereo cameras
    OUT/markers/markers.txt, MARKERS_1A.png  marker spheres at mesh vertices, for checking the calibration
    OUT/sample.json                        the settings; the same settings give byte-identical
                                           calibration and ground truth (see ground_truth.py)
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from colmap_bridge import atomic
from colmap_bridge.calibration import TsaiParameters, write_tka, write_tsai
from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.evaluate.raster import rasterize
from colmap_bridge.exr import write_exr
from colmap_bridge.meshio import write_ply
from samples.synthetic import face_rig, look_at

from .subjects import SUBJECTS, moved, vertex_albedo

PIXEL_SIZE_MM = 0.0048
MARKER_RADIUS_MM = 0.8
PROJECTOR_AZIMUTHS_DEG = (-34.0, 34.0)
LIGHT_DIR = np.array([0.2, 0.35, 1.0]) / np.linalg.norm([0.2, 0.35, 1.0])


@dataclass(frozen=True, kw_only=True)
class SampleSettings:
    subject: str = "face"
    frames: int = 1
    seed: int = 0
    width: int = 1280
    height: int = 1024
    corner_distortion_px: float = 6.0
    image_format: str = "bmp"
    samples: int = 16
    noise_dn: float = 1.0
    markers: int = 24
    # no texture at all (issue 19's textureless variant): uniform albedo on every camera, and the
    # projectors cast plain light instead of speckle, so only shading tells the shape
    textureless: bool = False


def is_texture(camera: CalibratedCamera) -> bool:
    return camera.name.endswith("C")


def rig_cameras(s: SampleSettings) -> list[CalibratedCamera]:
    return face_rig(width=s.width, height=s.height, fx=2600.0 * s.width / 1280,
                    corner_distortion_px=s.corner_distortion_px, seed=s.seed)


def write_calibration(out: Path, cameras: list[CalibratedCamera]) -> None:
    for cam in cameras:
        write_tka(out / "calib" / f"calib_{cam.name}.tka", cam, pixel_size_mm=PIXEL_SIZE_MM)
        write_tsai(out / "tsai" / f"calib_{cam.name}.cal", TsaiParameters.from_camera(cam, pixel_size_mm=PIXEL_SIZE_MM))


def write_ground_truth(folder: Path, cameras: list[CalibratedCamera], vertices: np.ndarray, faces: np.ndarray) -> None:
    renders = {cam.name: rasterize(cam, vertices, faces) for cam in cameras}
    views = np.zeros(len(faces), dtype=np.uint8)
    for cam in cameras:
        if not is_texture(cam):
            ids = renders[cam.name][1]
            seen = np.zeros(len(faces), dtype=bool)
            seen[ids[ids >= 0]] = True
            views += seen
    write_ply(folder / "mesh.ply", vertices, faces, face_props={"stereo_views": views},
              comments=("colmap-bridge sample ground truth, world millimetres",
                        "stereo_views: number of stereo cameras that see the face"))
    for cam in cameras:
        depth, ids = renders[cam.name]
        write_exr(folder / f"depth_{cam.name}.exr", depth)
        mask = np.where((ids >= 0) & (views[np.maximum(ids, 0)] >= 2), 255, 0).astype(np.uint8)
        atomic.write_bytes(folder / f"mask_{cam.name}.png", cv2.imencode(".png", mask)[1].tobytes())


MARKER_SEPARATION_MM = 15.0


def marker_points(vertices: np.ndarray, count: int, seed: int) -> np.ndarray:
    """Mesh vertices on the front of the subject, at least MARKER_SEPARATION_MM apart."""
    front = np.nonzero(vertices[:, 2] > 0.5 * vertices[:, 2].max())[0]
    rng = np.random.default_rng(seed + 17)
    chosen: list[int] = []
    for i in rng.permutation(front):
        if all(np.linalg.norm(vertices[i] - vertices[j]) >= MARKER_SEPARATION_MM for j in chosen):
            chosen.append(int(i))
            if len(chosen) == count:
                break
    return vertices[np.sort(chosen)]


def _encode(camera: CalibratedCamera, linear: np.ndarray, noise: float, seed: int, fmt: str) -> bytes:
    rng = np.random.default_rng(seed)
    if is_texture(camera):
        # sRGB-encoded colour, as a colour camera's JPEG/BMP would be
        srgb = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(np.maximum(linear, 0), 1 / 2.4) - 0.055)
        img = np.clip(srgb * 255 + rng.normal(0, noise, srgb.shape), 0, 255).round().astype(np.uint8)[..., ::-1]
    else:
        # machine-vision grey camera: linear response
        img = np.clip(linear[..., 0] * 255 + rng.normal(0, noise, linear.shape[:2]), 0, 255).round().astype(np.uint8)
    return cv2.imencode(f".{fmt}", img)[1].tobytes()


def render_frame(out: Path, key: str, cameras, vertices, faces, s: SampleSettings, frame: int) -> None:
    from . import cycles

    cycles.new_scene(samples=s.samples, seed=s.seed)
    colours = vertex_albedo(vertices, s.seed)
    if s.textureless:
        colours = np.broadcast_to(colours.mean(axis=0), colours.shape).copy()
    obj = cycles.add_mesh("subject", vertices, faces, colours=colours)
    projectors = []
    for azimuth in PROJECTOR_AZIMUTHS_DEG:  # one projector in each stereo pod, between its A and B cameras
        a = np.radians(azimuth)
        r, t = look_at(np.array([820 * np.sin(a), 0.0, 820 * np.cos(a)]), np.zeros(3))
        projectors.append({"rotation": r, "centre": -r.T @ t, "focal": 1.25})
    if s.textureless:  # a flat pattern: the projector is a lamp with the same falloff and reach
        patterns = [np.ones((16, 16), np.float32) for _ in projectors]
    else:
        patterns = [cycles.speckle_pattern(2048, s.seed * 100 + frame * 10 + k) for k in range(len(projectors))]
    speckle = cycles.emission_material("speckle", projectors=projectors, patterns=patterns)
    albedo = cycles.emission_material("albedo", light_dir=LIGHT_DIR)
    for i, cam in enumerate(cameras):
        obj.data.materials.clear()
        obj.data.materials.append(albedo if is_texture(cam) else speckle)
        linear = cycles.render_linear(cam)
        prefix = "TEXTURE" if is_texture(cam) else "STEREO"
        data = _encode(cam, linear, s.noise_dn, s.seed * 1000 + frame * 10 + i, s.image_format)
        atomic.write_bytes(out / f"frame_{key}" / f"{prefix}_{cam.name}_{key}.{s.image_format}", data)


def render_markers(out: Path, cameras, points: np.ndarray, s: SampleSettings) -> None:
    from . import cycles

    cycles.new_scene(samples=max(s.samples, 64), seed=s.seed)
    import bpy

    from .subjects import sphere_grid

    d, f = sphere_grid(12, 24)
    verts = np.concatenate([p + d * MARKER_RADIUS_MM for p in points])
    faces = np.concatenate([f + k * len(d) for k in range(len(points))])
    obj = cycles.add_mesh("markers", verts, faces)
    mat = bpy.data.materials.new("white")
    if mat.node_tree is None:  # Blender < 5 creates materials without nodes
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    emit = nodes.new("ShaderNodeEmission")
    emit.inputs["Color"].default_value = (1, 1, 1, 1)
    mat.node_tree.links.new(emit.outputs[0], nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    obj.data.materials.append(mat)
    for cam in cameras:
        linear = cycles.render_linear(cam)[..., 0]
        img = np.clip(linear * 65535, 0, 65535).round().astype(np.uint16)
        atomic.write_bytes(out / "markers" / f"MARKERS_{cam.name}.png", cv2.imencode(".png", img)[1].tobytes())


def generate(out: str | Path, settings: SampleSettings = SampleSettings(), *, render: bool = True,
             ground_truth_dir: str | Path | None = None) -> Path:
    """Write the sample capture; with ``render=False`` only calibration and ground truth (fast).

    Ground truth goes to ``ground_truth_dir`` (default ``out/ground_truth``), one folder per frame.
    """
    out = Path(out)
    gt_root = Path(ground_truth_dir) if ground_truth_dir is not None else out / "ground_truth"
    s = settings
    if s.subject not in SUBJECTS:
        raise ValueError(f"unknown subject {s.subject!r}, expected one of {', '.join(SUBJECTS)}")
    cameras = rig_cameras(s)
    write_calibration(out, cameras)
    rest, faces = SUBJECTS[s.subject]()
    points = marker_points(rest, s.markers, s.seed)
    atomic.write_text(out / "markers" / "markers.txt", "".join(f"{p[0]:.17g} {p[1]:.17g} {p[2]:.17g}\n" for p in points))
    for frame in range(s.frames):
        key = f"{frame:03d}"
        vertices = moved(rest, frame, s.seed)
        write_ground_truth(gt_root / f"frame_{key}", cameras, vertices, faces)
        if render:
            render_frame(out, key, cameras, vertices, faces, s, frame)
    if render:
        render_markers(out, cameras, points, s)
    atomic.write_text(out / "sample.json", json.dumps({"generator": "samples.generator", **asdict(s)}, indent=2) + "\n")
    return out
