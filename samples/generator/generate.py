"""Write a sample rig capture in the legacy face system's layout, with its ground truth.

    OUT/calib/calib_1A.tka ...             3dMD-style calibration (read by colmap-bridge)
    OUT/tsai/calib_1A.cal ...              the same cameras as Willson-style Tsai files
    OUT/frame_000/STEREO_1A_000.bmp ...    grey speckle images (1A/1B, 2A/2B), colour TEXTURE_1C/2C
    OUT/ground_truth/frame_000/mesh.ply    subject mesh, world mm; face property stereo_views
    OUT/ground_truth/frame_000/depth_1A.exr  camera z (mm) per raw pixel (centre sampled), 0 = background
    OUT/ground_truth/frame_000/mask_1A.png   255 where the surface is seen by >= 2 stereo cameras
    OUT/ground_truth/texture.json          with albedo "detailed": the colour cameras' albedo and light
                                           (samples/generator/albedo.py; texture_truth reads it back)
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
from samples.synthetic import face_rig, look_at, rig_layout

from .subjects import SUBJECTS, moved, vertex_albedo

PIXEL_SIZE_MM = 0.0048
MARKER_RADIUS_MM = 0.8
PROJECTOR_BEHIND_MM = 20.0  # each projector sits in its stereo pod, this much farther than the cameras
PROJECTOR_FOCAL = 1.25  # pattern half-width is 0.4 of the distance
SPECKLE_SIZE = 2048  # pattern pixels per side
LEGACY_SPECKLE_BLUR = 1.6  # pattern pixels (about 1.6 camera pixels at the sample's distance and focal length)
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
    renderer: str = "cycles"  # or "raster": same shading without Blender, seconds instead of minutes
    # rig geometry (the defaults are the sample's rig)
    distance_mm: float = 800.0  # cameras from the subject
    azimuth_deg: float = 34.0  # stereo pods at -/+ this
    texture_azimuth_deg: float = 20.0
    pair_baseline_mm: float = 200.0  # between a pod's A and B cameras (vertical)
    pair_tilt_deg: float = 0.0  # elevation of the pods' midpoints
    focal_px: float | None = None  # None: 2600 px at 1280 px width, scaled with the width
    principal_offset_px: tuple[float, float] = (0.0, 0.0)  # every principal point's offset from the centre
    principal_spread_px: float = 8.0  # plus a random offset per camera (standard deviation)
    # speckle and skin
    speckle_px: float | None = None  # speckle blur in camera pixels on the subject; None: 1.6 pattern pixels
    speckle_contrast: float = 0.85  # dark speckle is 1 - contrast of the bright
    projector_falloff: float = 0.0  # light x (projector distance / distance) ** falloff
    skin_grey: float = 0.8  # albedo under the projectors
    skin_tone: float = 1.0  # texture albedo scale (< 1: darker skin)
    # the colour cameras' albedo: "vertex" (a smooth tint per mesh vertex: the committed sample's) or
    # "detailed" (albedo.skin_albedo: pores, freckles, brows, hair-line, lip edge, finer than the
    # triangles; its model is written to ground_truth/texture.json), features albedo_detail x their size
    albedo: str = "vertex"
    albedo_detail: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "principal_offset_px", tuple(float(x) for x in self.principal_offset_px))

    @property
    def focal(self) -> float:
        return self.focal_px if self.focal_px is not None else 2600.0 * self.width / 1280

    @property
    def projector_distance_mm(self) -> float:
        return self.distance_mm + PROJECTOR_BEHIND_MM

    def _pattern_px_per_camera_px(self) -> float:
        pattern_mm = self.projector_distance_mm / (PROJECTOR_FOCAL * SPECKLE_SIZE)  # one pattern pixel at the subject
        camera_mm = self.distance_mm / self.focal
        return camera_mm / pattern_mm

    def speckle_blur(self) -> float:
        """Blur of the speckle pattern in pattern pixels that gives ``speckle_px`` camera pixels on the subject."""
        if self.speckle_px is None:
            return LEGACY_SPECKLE_BLUR
        return self.speckle_px * self._pattern_px_per_camera_px()

    def speckle_camera_px(self) -> float:
        """The speckle blur in camera pixels on the subject (what ``speckle_px`` sets)."""
        return self.speckle_blur() / self._pattern_px_per_camera_px()


def is_texture(camera: CalibratedCamera) -> bool:
    return camera.name.endswith("C")


def rig_cameras(s: SampleSettings) -> list[CalibratedCamera]:
    layout = rig_layout(azimuth_deg=s.azimuth_deg, texture_azimuth_deg=s.texture_azimuth_deg,
                        pair_baseline_mm=s.pair_baseline_mm, pair_tilt_deg=s.pair_tilt_deg, distance_mm=s.distance_mm)
    return face_rig(width=s.width, height=s.height, fx=s.focal, distance_mm=s.distance_mm,
                    corner_distortion_px=s.corner_distortion_px, seed=s.seed, layout=layout,
                    principal_offset_px=s.principal_offset_px, principal_spread_px=s.principal_spread_px)


def write_calibration(out: Path, cameras: list[CalibratedCamera]) -> None:
    for cam in cameras:
        write_tka(out / "calib" / f"calib_{cam.name}.tka", cam, pixel_size_mm=PIXEL_SIZE_MM)
        write_tsai(out / "tsai" / f"calib_{cam.name}.cal", TsaiParameters.from_camera(cam, pixel_size_mm=PIXEL_SIZE_MM))


VISIBILITY_PX_PER_EDGE = 3.0  # a triangle must span this many pixels for the z-buffer to find it surely


def visibility_supersampling(camera: CalibratedCamera, vertices: np.ndarray, faces: np.ndarray) -> int:
    """How much finer than the camera to rasterise so that triangles span several pixels.

    A face counts as seen when it owns a pixel; triangles smaller than a pixel (a fine subject in a
    reduced-size capture) would own none at random. 1 for the sample (1.6 mm triangles, 0.3 mm pixels).
    """
    edge = float(np.median(np.linalg.norm(vertices[faces[:, 1]] - vertices[faces[:, 0]], axis=1)))
    depth = float(np.linalg.norm(camera.world_to_camera(vertices.mean(axis=0, keepdims=True))))
    footprint = depth / camera.fx
    return max(1, int(np.ceil(VISIBILITY_PX_PER_EDGE * footprint / edge)))


def _seen_faces(camera: CalibratedCamera, vertices: np.ndarray, faces: np.ndarray, ids: np.ndarray) -> np.ndarray:
    s = visibility_supersampling(camera, vertices, faces)
    if s > 1:
        fine = camera.replace(width=camera.width * s, height=camera.height * s, fx=camera.fx * s, fy=camera.fy * s,
                              cx=camera.cx * s, cy=camera.cy * s)
        ids = rasterize(fine, vertices, faces)[1]
    seen = np.zeros(len(faces), dtype=bool)
    seen[ids[ids >= 0]] = True
    return seen


def write_ground_truth(folder: Path, cameras: list[CalibratedCamera], vertices: np.ndarray, faces: np.ndarray) -> None:
    renders = {cam.name: rasterize(cam, vertices, faces) for cam in cameras}
    views = np.zeros(len(faces), dtype=np.uint8)
    for cam in cameras:
        if not is_texture(cam):
            views += _seen_faces(cam, vertices, faces, renders[cam.name][1])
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
    if count <= 0:
        return np.zeros((0, 3))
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


def projectors_of(s: SampleSettings) -> list[dict]:
    """One projector in each stereo pod, between its A and B cameras, aimed at the subject."""
    out = []
    mid = s.projector_distance_mm * np.tan(np.radians(s.pair_tilt_deg))
    for azimuth in (-s.azimuth_deg, s.azimuth_deg):
        a = np.radians(azimuth)
        r, t = look_at(np.array([s.projector_distance_mm * np.sin(a), mid, s.projector_distance_mm * np.cos(a)]),
                       np.zeros(3))
        out.append({"rotation": r, "centre": -r.T @ t, "focal": PROJECTOR_FOCAL})
    return out


def render_frame(out: Path, key: str, cameras, vertices, faces, s: SampleSettings, frame: int,
                 rest: np.ndarray | None = None) -> None:
    projectors = projectors_of(s)
    if s.textureless:  # a flat pattern: the projector is a lamp with the same falloff and reach
        patterns = [np.ones((16, 16), np.float32) for _ in projectors]
    else:
        patterns = [speckle_pattern(SPECKLE_SIZE, s.seed * 100 + frame * 10 + k, s.speckle_blur())
                    for k in range(len(projectors))]
    albedo = vertex_albedo(vertices, s.seed, s.skin_tone)
    if s.textureless:
        albedo = np.broadcast_to(albedo.mean(axis=0), albedo.shape).copy()
    detailed = None
    if s.albedo == "detailed" and not s.textureless:
        from .albedo import at_points, skin_albedo
        from .rasterized import Scene, render_linear

        rest = vertices if rest is None else rest

        def surface_albedo(triangles, bary):  # the rest pose's albedo at the same surface point
            return skin_albedo(at_points(rest, faces, triangles, bary), s.albedo_detail, s.seed, s.skin_tone)

        # Cycles has no per-point procedural albedo here; the colour cameras' shading is emission of
        # a function of the surface point, which the raster renderer computes directly
        detailed = Scene(vertices, faces, surface_albedo=surface_albedo, light_dir=LIGHT_DIR)
    if s.renderer == "raster":
        from .rasterized import Scene, render_linear

        scene = Scene(vertices, faces, albedo=albedo, light_dir=LIGHT_DIR, projectors=projectors, patterns=patterns,
                      grey=s.skin_grey, contrast=s.speckle_contrast, falloff=s.projector_falloff)
        render = lambda cam: render_linear(cam, scene, colour=is_texture(cam))  # noqa: E731
    else:
        from . import cycles

        cycles.new_scene(samples=s.samples, seed=s.seed)
        obj = cycles.add_mesh("subject", vertices, faces, colours=albedo)
        speckle = cycles.emission_material("speckle", projectors=projectors, patterns=patterns, grey=s.skin_grey,
                                           contrast=s.speckle_contrast, falloff=s.projector_falloff)
        albedo_mat = cycles.emission_material("albedo", light_dir=LIGHT_DIR)

        def render(cam):
            obj.data.materials.clear()
            obj.data.materials.append(albedo_mat if is_texture(cam) else speckle)
            return cycles.render_linear(cam)
    for i, cam in enumerate(cameras):
        linear = render_linear(cam, detailed, colour=True) if detailed is not None and is_texture(cam) else render(cam)
        prefix = "TEXTURE" if is_texture(cam) else "STEREO"
        data = _encode(cam, linear, s.noise_dn, s.seed * 1000 + frame * 10 + i, s.image_format)
        atomic.write_bytes(out / f"frame_{key}" / f"{prefix}_{cam.name}_{key}.{s.image_format}", data)


def speckle_pattern(size: int, seed: int, dot_px: float) -> np.ndarray:
    from .cycles import speckle_pattern as pattern  # numpy and OpenCV only; no Blender needed

    return pattern(size, seed, dot_px)


def render_markers(out: Path, cameras, points: np.ndarray, s: SampleSettings) -> None:
    from .subjects import sphere_grid

    d, f = sphere_grid(12, 24)
    verts = np.concatenate([p + d * MARKER_RADIUS_MM for p in points])
    faces = np.concatenate([f + k * len(d) for k in range(len(points))])
    if s.renderer == "raster":
        from .rasterized import Scene, render_linear

        # white emission: the speckle shading with no projector, grey 0 and ambient 1
        scene = Scene(verts, faces, grey=0.0, ambient=1.0)
        for cam in cameras:
            _write_marker_image(out, cam, render_linear(cam, scene, colour=False)[..., 0])
        return
    from . import cycles

    cycles.new_scene(samples=max(s.samples, 64), seed=s.seed)
    import bpy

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
        _write_marker_image(out, cam, cycles.render_linear(cam)[..., 0])


def _write_marker_image(out: Path, cam: CalibratedCamera, linear: np.ndarray) -> None:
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
    if s.renderer not in ("cycles", "raster"):
        raise ValueError(f"unknown renderer {s.renderer!r}, expected cycles or raster")
    if s.albedo not in ("vertex", "detailed"):
        raise ValueError(f"unknown albedo {s.albedo!r}, expected vertex or detailed")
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
            render_frame(out, key, cameras, vertices, faces, s, frame, rest=rest)
    if s.albedo == "detailed" and not s.textureless:
        from .albedo import texture_record

        record = texture_record(detail=s.albedo_detail, seed=s.seed, tone=s.skin_tone, light_dir=LIGHT_DIR)
        atomic.write_text(gt_root / "texture.json", json.dumps(record, indent=2) + "\n")
    if render and s.markers > 0:
        render_markers(out, cameras, points, s)
    atomic.write_text(out / "sample.json", json.dumps({"generator": "samples.generator", **asdict(s)}, indent=2) + "\n")
    return out
