"""Blender Cycles renders of a subject through an exact calibrated camera (lens distortion included).

Cycles renders an ideal pinhole image, oversampled and large enough to cover the camera's
field of view; it is then warped through the camera's exact distortion model into the
camera's own pixels, averaging 2x2 sub-pixel samples (a box filter over each pixel).
Shading is emission only (diffuse shading and the speckle projector are computed in the
shader), so a few anti-aliasing samples give noise-free images.
"""
from __future__ import annotations

import os
import tempfile

import cv2
import numpy as np

from colmap_bridge.calibration.camera import CalibratedCamera
from colmap_bridge.calibration.to_colmap import image_grid

OVERSAMPLE = 1.5  # render focal length / camera focal length
SUBPIXELS = 2  # per axis, in the warp


def _bpy():
    import bpy  # noqa: I001 (addon_utils exists only once bpy is imported)
    import addon_utils

    return bpy, addon_utils


def new_scene(samples: int = 16, seed: int = 0):
    bpy, addon_utils = _bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("cycles", default_set=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.use_denoising = False
    sc.cycles.seed = seed
    sc.cycles.max_bounces = 0
    sc.cycles.use_adaptive_sampling = False
    sc.render.resolution_percentage = 100
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_depth = "32"
    sc.render.image_settings.color_mode = "RGB"
    sc.view_settings.view_transform = "Standard"
    sc.world = None  # no environment light: the background is black, the subject lights itself
    return sc


def add_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray | None = None):
    bpy, _ = _bpy()
    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(vertices, dtype=np.float64).tolist(), [], np.asarray(faces).tolist())
    me.update()
    me.shade_smooth()
    if colours is not None:
        attr = me.color_attributes.new("albedo", "FLOAT_COLOR", "POINT")
        rgba = np.hstack([colours, np.ones((len(colours), 1))]).astype(np.float32)
        attr.data.foreach_set("color", rgba.ravel())
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _node(nodes, kind, **inputs):
    n = nodes.new(kind)
    for key, value in inputs.items():
        if key == "operation":
            n.operation = value
        else:
            n.inputs[key].default_value = value
    return n


def _shade(nodes, links, light_dir):
    """0.35 + 0.65 max(0, N . L): a soft key light, computed per shading point."""
    geo = nodes.new("ShaderNodeNewGeometry")
    dot = _node(nodes, "ShaderNodeVectorMath", operation="DOT_PRODUCT")
    dot.inputs[1].default_value = tuple(light_dir)
    links.new(geo.outputs["Normal"], dot.inputs[0])
    clamp = _node(nodes, "ShaderNodeMath", operation="MAXIMUM")
    clamp.inputs[1].default_value = 0.0
    links.new(dot.outputs["Value"], clamp.inputs[0])
    lit = _node(nodes, "ShaderNodeMath", operation="MULTIPLY_ADD")
    lit.inputs[1].default_value, lit.inputs[2].default_value = 0.65, 0.35
    links.new(clamp.outputs[0], lit.inputs[0])
    return geo, lit


def _speckle_image(name: str, speckle: np.ndarray):
    bpy, _ = _bpy()
    h, w = speckle.shape
    img = bpy.data.images.new(name, w, h, float_buffer=True, is_data=True)
    rgba = np.repeat(speckle[::-1, :, None].astype(np.float32), 4, axis=2)  # Blender rows run bottom-up
    rgba[..., 3] = 1.0
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def _projector_light(nodes, links, geo, projector: dict, image, contrast: float = 0.85, falloff: float = 0.0):
    """Speckle brightness one projector casts on the shading point: pattern x Lambert falloff
    (x (projector distance to the origin / distance) ** falloff when falloff is not 0)."""
    rel = _node(nodes, "ShaderNodeVectorMath", operation="SUBTRACT")
    rel.inputs[1].default_value = tuple(projector["centre"])
    links.new(geo.outputs["Position"], rel.inputs[0])
    comps = []
    for row in np.asarray(projector["rotation"]):
        d = _node(nodes, "ShaderNodeVectorMath", operation="DOT_PRODUCT")
        d.inputs[1].default_value = tuple(row)
        links.new(rel.outputs[0], d.inputs[0])
        comps.append(d.outputs["Value"])
    uv = []
    for comp, sign in ((comps[0], 1.0), (comps[1], -1.0)):
        div = _node(nodes, "ShaderNodeMath", operation="DIVIDE")
        links.new(comp, div.inputs[0])
        links.new(comps[2], div.inputs[1])
        scale = _node(nodes, "ShaderNodeMath", operation="MULTIPLY_ADD")
        scale.inputs[1].default_value, scale.inputs[2].default_value = sign * projector["focal"], 0.5
        links.new(div.outputs[0], scale.inputs[0])
        uv.append(scale.outputs[0])
    combine = nodes.new("ShaderNodeCombineXYZ")
    links.new(uv[0], combine.inputs["X"])
    links.new(uv[1], combine.inputs["Y"])
    tex = nodes.new("ShaderNodeTexImage")
    tex.interpolation = "Linear"
    tex.extension = "CLIP"
    tex.image = image
    links.new(combine.outputs[0], tex.inputs["Vector"])
    # Lambert: N . (projector - P) / |projector - P|
    to_proj = _node(nodes, "ShaderNodeVectorMath", operation="SCALE")
    to_proj.inputs["Scale"].default_value = -1.0
    links.new(rel.outputs[0], to_proj.inputs[0])
    unit = _node(nodes, "ShaderNodeVectorMath", operation="NORMALIZE")
    links.new(to_proj.outputs[0], unit.inputs[0])
    lam = _node(nodes, "ShaderNodeVectorMath", operation="DOT_PRODUCT")
    links.new(geo.outputs["Normal"], lam.inputs[0])
    links.new(unit.outputs[0], lam.inputs[1])
    lam_pos = _node(nodes, "ShaderNodeMath", operation="MAXIMUM")
    lam_pos.inputs[1].default_value = 0.0
    links.new(lam.outputs["Value"], lam_pos.inputs[0])
    level = _node(nodes, "ShaderNodeMath", operation="MULTIPLY_ADD")  # dark speckle is not black
    level.inputs[1].default_value, level.inputs[2].default_value = contrast, 1.0 - contrast
    links.new(tex.outputs["Color"], level.inputs[0])
    lit = _node(nodes, "ShaderNodeMath", operation="MULTIPLY")
    links.new(level.outputs[0], lit.inputs[0])
    links.new(lam_pos.outputs[0], lit.inputs[1])
    if not falloff:
        return lit.outputs[0]
    dist = _node(nodes, "ShaderNodeVectorMath", operation="LENGTH")
    links.new(rel.outputs[0], dist.inputs[0])
    ratio = _node(nodes, "ShaderNodeMath", operation="DIVIDE")
    ratio.inputs[0].default_value = float(np.linalg.norm(projector["centre"]))
    links.new(dist.outputs["Value"], ratio.inputs[1])
    power = _node(nodes, "ShaderNodeMath", operation="POWER")
    power.inputs[1].default_value = falloff
    links.new(ratio.outputs[0], power.inputs[0])
    fall = _node(nodes, "ShaderNodeMath", operation="MULTIPLY")
    links.new(lit.outputs[0], fall.inputs[0])
    links.new(power.outputs[0], fall.inputs[1])
    return fall.outputs[0]


def emission_material(name: str, *, light_dir=None, projectors: list[dict] | None = None,
                      patterns: list[np.ndarray] | None = None, grey: float = 0.8, ambient: float = 0.04,
                      contrast: float = 0.85, falloff: float = 0.0):
    """Albedo (vertex colour) lit by a soft key light, or grey skin lit only by speckle projectors.

    A projector is {"rotation": (3, 3) proj_from_world, "centre": (3,), "focal": f} with image
    coordinates u = f x/z + 0.5, v = 0.5 - f y/z over its speckle pattern.
    """
    bpy, _ = _bpy()
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5 creates materials without nodes
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    links.new(emit.outputs[0], out.inputs["Surface"])
    if not projectors:
        geo, lit = _shade(nodes, links, light_dir)
        mix = _node(nodes, "ShaderNodeVectorMath", operation="SCALE")
        links.new(lit.outputs[0], mix.inputs["Scale"])
        attr = nodes.new("ShaderNodeAttribute")
        attr.attribute_name = "albedo"
        links.new(attr.outputs["Color"], mix.inputs[0])
        links.new(mix.outputs[0], emit.inputs["Color"])
        return mat
    geo = nodes.new("ShaderNodeNewGeometry")
    total = None
    for i, (proj, pattern) in enumerate(zip(projectors, patterns)):
        light = _projector_light(nodes, links, geo, proj, _speckle_image(f"{name}-{i}", pattern), contrast, falloff)
        if total is None:
            total = light
        else:
            add = _node(nodes, "ShaderNodeMath", operation="ADD")
            links.new(total, add.inputs[0])
            links.new(light, add.inputs[1])
            total = add.outputs[0]
    value = _node(nodes, "ShaderNodeMath", operation="MULTIPLY_ADD")
    value.inputs[1].default_value, value.inputs[2].default_value = grey, ambient
    links.new(total, value.inputs[0])
    grey_rgb = nodes.new("ShaderNodeCombineXYZ")
    for axis in "XYZ":
        links.new(value.outputs[0], grey_rgb.inputs[axis])
    links.new(grey_rgb.outputs[0], emit.inputs["Color"])
    return mat


def speckle_pattern(size: int, seed: int, dot_px: float = 1.6) -> np.ndarray:
    """Random speckle in [0, 1]: blurred white noise, contrast-stretched."""
    rng = np.random.default_rng(seed)
    noise = rng.random((size, size)).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), dot_px)
    lo, hi = np.percentile(blurred, [2, 98])
    return np.clip((blurred - lo) / (hi - lo), 0, 1)


def _pinhole_cover(camera: CalibratedCamera) -> tuple[float, float, float, int, int]:
    """(focal, cx, cy, width, height) of a square-pixel pinhole image covering the camera's view."""
    border = image_grid(camera.width, camera.height, 4.0)
    xu = camera.pixels_to_normalized(border)
    lo, hi = xu.min(axis=0), xu.max(axis=0)
    f = OVERSAMPLE * max(camera.fx, camera.fy)
    margin = 4.0
    w = int(np.ceil((hi[0] - lo[0]) * f + 2 * margin))
    h = int(np.ceil((hi[1] - lo[1]) * f + 2 * margin))
    return f, -lo[0] * f + margin, -lo[1] * f + margin, w, h


def place_camera(camera: CalibratedCamera, focal: float, cx: float, cy: float, width: int, height: int):
    """A Blender camera equal to the pinhole (focal, cx, cy) with the calibrated pose."""
    bpy, _ = _bpy()
    from mathutils import Matrix

    sc = bpy.context.scene
    data = bpy.data.cameras.new(camera.name)
    data.sensor_fit = "HORIZONTAL" if width >= height else "VERTICAL"
    data.sensor_width = data.sensor_height = 36.0
    data.lens = focal / max(width, height) * 36.0
    data.shift_x = (width / 2 - cx) / max(width, height)
    data.shift_y = -(height / 2 - cy) / max(width, height)
    data.clip_start, data.clip_end = 10.0, 10000.0
    obj = bpy.data.objects.new(camera.name, data)
    sc.collection.objects.link(obj)
    world_from_cv = np.eye(4)
    world_from_cv[:3, :3] = camera.rotation.T
    world_from_cv[:3, 3] = camera.center
    # computer-vision camera (y down, z forward) -> Blender camera (y up, looking down -z)
    obj.matrix_world = Matrix((world_from_cv @ np.diag([1.0, -1.0, -1.0, 1.0])).tolist())
    sc.camera = obj
    sc.render.resolution_x, sc.render.resolution_y = width, height
    sc.render.pixel_aspect_x = sc.render.pixel_aspect_y = 1.0
    return obj


def render_linear(camera: CalibratedCamera) -> np.ndarray:
    """Render the current scene through ``camera``: linear RGB (H, W, 3) float32 in its distorted pixels."""
    import OpenEXR

    bpy, _ = _bpy()
    focal, cx, cy, w, h = _pinhole_cover(camera)
    place_camera(camera, focal, cx, cy, w, h)
    fd, path = tempfile.mkstemp(suffix=".exr")
    os.close(fd)
    try:
        bpy.context.scene.render.filepath = path
        bpy.ops.render.render(write_still=True)
        with OpenEXR.File(path) as f:
            ch = f.channels()
            if "RGB" in ch:
                pinhole = np.array(ch["RGB"].pixels, dtype=np.float32)
            else:
                pinhole = np.stack([np.array(ch[c].pixels, dtype=np.float32) for c in "RGB"], axis=-1)
    finally:
        os.unlink(path)
    return warp_from_pinhole(camera, pinhole, focal, cx, cy)


def warp_from_pinhole(camera: CalibratedCamera, pinhole: np.ndarray, focal: float, cx: float, cy: float) -> np.ndarray:
    """Resample a pinhole image (focal, cx, cy; COLMAP pixel convention) into the camera's distorted pixels."""
    acc = np.zeros((camera.height, camera.width, pinhole.shape[2]), dtype=np.float64)
    rows, cols = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)
    for sy in range(SUBPIXELS):
        for sx in range(SUBPIXELS):
            uv = np.stack([cols + (sx + 0.5) / SUBPIXELS, rows + (sy + 0.5) / SUBPIXELS], axis=-1).reshape(-1, 2)
            xu = camera.pixels_to_normalized(uv)
            # cv2.remap addresses pixel centres at integers: COLMAP coordinate minus 0.5
            mx = (xu[:, 0] * focal + cx - 0.5).reshape(camera.height, camera.width).astype(np.float32)
            my = (xu[:, 1] * focal + cy - 0.5).reshape(camera.height, camera.width).astype(np.float32)
            acc += cv2.remap(pinhole, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return (acc / SUBPIXELS**2).astype(np.float32)
