"""Space carving as a dense matcher (``carve``, mvs/registry.py): the photo hull of the workspace's
images inside its visual hull, written as depth, normal and confidence maps of every stereo image.

Carving answers where stereo cannot (no texture: matte skin, a plaster dino), but only to about a
voxel; so its maps carry a low confidence and fusion keeps a carved pixel only where no stereo
matcher gave that camera's pixel a depth (fusion/sources.py).

The hull is the ``hull`` stage's (volume/stage.py) when the workspace has one, else one built here
from the workspace's silhouettes (a dark backdrop's threshold, or workspace.json's masks).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import WorkspaceError
from ..validation import at_least, check_fields, image_size, positive, require, within
from ..workspace import DenseWorkspace
from .carve import CarveOptions, space_carve
from .stage import HULL_DIR, HullStageOptions, frame_silhouettes, load_workspace_hull, saved_silhouette
from .uses import carve_depth_maps
from .workspace import pinhole, read_image, working_box
from .hull import visual_hull

KIND = "carve"


@dataclass(frozen=True, kw_only=True)
class CarveMatcherOptions:
    voxel_mm: float | None = None  # None: 1.5 pixel footprints at the matching size (volume.carve)
    threshold: float | None = None  # colour spread 0..1 always allowed; None: from the images' noise
    kappa: float = 1.0
    patch_px: float = 0.5  # the shading test's patch half-size (volume.carve); 0.5: off (footprint test only)
    noise_sigmas: float = 3.0
    min_views: int = 2
    max_passes: int = 6
    # below fusion's override_confidence (a carved pixel never vetoes stereo) and above its
    # min_confidence (it is fused where stereo has nothing)
    confidence: float = 0.3
    max_image_size: int | None = None  # must match the other matchers' and fusion's

    def validate(self) -> "CarveMatcherOptions":
        check_fields(self)
        positive(self, "voxel_mm", "threshold", "max_passes")
        at_least(self, 0, "kappa", "noise_sigmas")
        at_least(self, 0.5, "patch_px")
        at_least(self, 2, "min_views")
        within(self, "confidence", 0.0, 1.0)
        require(self.confidence > 0, "confidence", "above 0 (0 is 'no depth')", self.confidence)
        image_size(self)
        return self

    def carve_options(self) -> CarveOptions:
        return CarveOptions(voxel_mm=self.voxel_mm, threshold=self.threshold, kappa=self.kappa,
                            patch_px=self.patch_px, noise_sigmas=self.noise_sigmas, min_views=self.min_views,
                            max_passes=self.max_passes)


def _hull(ws: DenseWorkspace):
    hull = load_workspace_hull(ws)
    if hull is not None:
        return hull, {n: saved_silhouette(ws, n) for n in ws.stereo_images}
    names = list(ws.stereo_images)
    sils, _ = frame_silhouettes(ws, names, HullStageOptions())
    if sum(s is not None for s in sils.values()) < 2:
        raise WorkspaceError("carving needs a visual hull: fewer than two images have a silhouette (give masks, or "
                             "shoot against a dark backdrop)", file=ws.path / HULL_DIR)
    lo, hi = working_box(ws)
    return visual_hull([pinhole(ws.view(n)) for n in names], [sils[n] for n in names], lo, hi), sils


def _matching_image(ws: DenseWorkspace, name: str, view) -> np.ndarray:
    img = read_image(ws, name)
    if img.shape[:2] != (view.height, view.width):
        img = cv2.resize(img, (view.width, view.height), interpolation=cv2.INTER_AREA)
    return img


def run_carve(workspace: str | Path, options: CarveMatcherOptions = CarveMatcherOptions(), *, resume: bool = False,
              progress=None, cancel=None) -> dict:
    """Carve and write ``stereo/{depth,normal,confidence}_maps/<image>.carve.bin`` for every stereo image."""
    options.validate()
    ws = DenseWorkspace(workspace)
    hull, sils = _hull(ws)
    names = list(ws.stereo_images)
    views = [ws.matching_view(n, options.max_image_size) for n in names]
    cams = [pinhole(v) for v in views]
    images = [_matching_image(ws, n, v) for n, v in zip(names, views)]
    small = [None if sils.get(n) is None else
             cv2.resize(sils[n].astype(np.uint8), (v.width, v.height), interpolation=cv2.INTER_NEAREST) > 0
             for n, v in zip(names, views)]
    try:
        result = space_carve(cams, images, hull, options.carve_options(), silhouettes=small,
                             cancel=(lambda: cancel.cancelled) if cancel is not None else None)
    except KeyboardInterrupt:  # how space_carve stops when asked to
        if cancel is not None:
            cancel.check()
        raise
    pixels = 0
    for name, (depth, normal) in zip(names, carve_depth_maps(result, cams, pixel_offset=0.0)):
        conf = np.where(depth > 0, np.float32(options.confidence), np.float32(0.0))
        ws.write_map(name, KIND, normal, "normal")
        ws.write_map(name, KIND, conf, "confidence")
        ws.write_map(name, KIND, depth)  # last: its presence marks the maps complete
        pixels += int((depth > 0).sum())
    return {"voxel_mm": result.voxel_mm, "threshold": result.threshold, "noise": result.noise,
            "removed_per_pass": list(map(int, result.passes)),
            "voxels": int(result.occupancy.sum()), "carve_s": result.seconds, "pixels": pixels}
