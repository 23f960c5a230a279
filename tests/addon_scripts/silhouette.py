"""Render the imported true mesh (and the fused points) from every imported camera with Cycles and
compare with the undistorted photos. Prints one JSON line.

    python tests/addon_scripts/silhouette.py OUTPUT_FOLDER RENDER_DIR [CAMERA ...]

Photo silhouette: the sample's background is black (grey levels 0-2), so the subject is the largest
connected region brighter than 10, with its holes filled (dark speckles of the stereo images). Edge
pixels the subject only partly covers count as subject, so this mask runs about half a pixel wide
of the true outline all round (a ~0.5 % IoU loss on this head). Render silhouette: alpha > 0.5 of a
transparent-film render. IoU = |both| / |either|.
"""
import json
import sys
import time
from pathlib import Path

import bpy
import cv2
import numpy as np

from blender_addon.blender.cameras import apply_render_settings
from blender_addon.blender.scene import import_reconstruction

BACKGROUND_LEVEL = 10


def photo_mask(path: Path) -> np.ndarray:
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    mask = (grey > BACKGROUND_LEVEL).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask)
    mask = (labels == 1 + np.argmax(stats[1:, cv2.CC_STAT_AREA])).astype(np.uint8)
    outside = mask.copy()
    cv2.floodFill(outside, None, (0, 0), 2)
    return outside != 2


def best_offset(rendered: np.ndarray, photo: np.ndarray, reach: int = 3) -> list[int]:
    """The whole-pixel shift (dx, dy) of the render that overlaps the photo best: (0, 0) when aligned."""
    scores = {}
    for dx in range(-reach, reach + 1):
        for dy in range(-reach, reach + 1):
            moved = np.roll(rendered, (dy, dx), (0, 1))
            scores[dx, dy] = (moved & photo).sum() / (moved | photo).sum()
    return list(max(scores, key=scores.get))


def render(scene, path: Path) -> np.ndarray:
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # BGRA


def main(output: Path, render_dir: Path, names: list[str]) -> dict:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = import_reconstruction(bpy.context, output)
    scene = bpy.context.scene
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False  # the denoiser alone takes ~30 s per frame here
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 0
    scene.cycles.pixel_filter_type = 'BOX'
    scene.render.film_transparent = True
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = 'Standard'  # emission colours come back as the photo's sRGB
    scene.render.image_settings.file_format = 'PNG'
    scene.render.image_settings.color_mode = 'RGBA'
    render_dir.mkdir(parents=True, exist_ok=True)
    workspace = output / "frame_000" / "workspace" / "images"
    cameras = {c.name: c for c in result.cameras}
    mesh, points = result.meshes[0], result.points[0]
    iou, best_shift, seconds = {}, {}, []
    points.hide_render = True
    for name in names or sorted(cameras):
        camera = cameras[name]
        scene.camera = camera
        apply_render_settings(scene, camera)
        start = time.perf_counter()
        rgba = render(scene, render_dir / f"mesh_{name}.png")
        seconds.append(time.perf_counter() - start)
        rendered = rgba[..., 3] > 127
        photo = photo_mask(workspace / camera["colmap_image"])
        assert rendered.shape == photo.shape, (rendered.shape, photo.shape)
        iou[name] = float((rendered & photo).sum() / (rendered | photo).sum())
        best_shift[name] = best_offset(rendered, photo)

    # The fused points (true vertices coloured from photo 1C) rendered by Cycles from 1C.
    points.hide_render, mesh.hide_render = False, True
    camera = cameras["1C"]
    scene.camera = camera
    apply_render_settings(scene, camera)
    rgba = render(scene, render_dir / "points_1C.png")
    covered = rgba[..., 3] == 255  # pixels fully inside a point disc
    photo_bgr = cv2.imread(str(workspace / camera["colmap_image"]), cv2.IMREAD_COLOR)
    inside = photo_mask(workspace / camera["colmap_image"])
    colour_error = np.abs(rgba[..., :3][covered].astype(float) - photo_bgr[covered].astype(float))
    return {
        "iou": iou,
        "best_shift_px": best_shift,
        "render_seconds_max": max(seconds),
        "points_pixels": int(covered.sum()),
        "points_inside_photo_silhouette": float(inside[covered].mean()),
        "points_median_colour_error": float(np.median(colour_error)),
        "points_coverage_of_silhouette": float(covered[inside].mean()),
    }


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:])))
