"""The depth maps fusion takes, per matcher, and how two matchers' maps are combined.

PatchMatch's maps are ``<image>.geometric.bin``; seed-and-grow's are ``<image>.seedgrow.bin``
with a confidence map beside them (0..1, 0 = none). Combining is per pixel and per camera:
seed-and-grow pixels below ``min_confidence`` are dropped, and where seed-and-grow is sure
(``override_confidence``) and PatchMatch disagrees by more than ``override_mm``, the PatchMatch
pixel is dropped (a wrong match that the geometric pass did not catch). What remains of both
goes to one ``stereo_fusion`` call, which then only fuses what the views agree on.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..colmap_model.maps import map_path, read_map
from ..errors import WorkspaceError

PATCHMATCH = "patchmatch"
SEEDGROW = "seedgrow"
MATCHERS = (PATCHMATCH, SEEDGROW)
MAP_KIND = {PATCHMATCH: "geometric", SEEDGROW: "seedgrow"}


@dataclass(frozen=True, kw_only=True)
class CombineOptions:
    min_confidence: float = 0.2  # seed-and-grow pixels below this are not fused
    override_confidence: float = 0.6  # seed-and-grow this sure vetoes a disagreeing PatchMatch pixel
    override_mm: float = 1.0


@dataclass
class SourceMaps:
    depth: np.ndarray  # (H, W), 0 = none
    normal: np.ndarray  # (H, W, 3)
    confidence: np.ndarray | None = None  # (H, W) 0..1


def load_source(workspace: Path, image: str, matcher: str) -> SourceMaps:
    kind = MAP_KIND[matcher]
    depth_file = map_path(workspace, image, kind)
    if not depth_file.is_file():
        raise WorkspaceError(f"no {matcher} depth map for {image} (run the {matcher} stage first)", file=depth_file)
    depth = read_map(depth_file)
    normal = read_map(map_path(workspace, image, kind, "normal"))
    if depth.ndim != 2 or normal.shape != depth.shape + (3,):
        raise WorkspaceError(f"{matcher} normal map is {normal.shape}, expected {depth.shape + (3,)}",
                             file=map_path(workspace, image, kind, "normal"), field="size")
    confidence = None
    if matcher == SEEDGROW:
        conf_file = map_path(workspace, image, kind, "confidence")
        confidence = read_map(conf_file) if conf_file.is_file() else np.where(depth > 0, 1.0, 0.0).astype(np.float32)
        if confidence.shape != depth.shape:
            raise WorkspaceError(f"confidence map is {confidence.shape}, the depth map {depth.shape}", file=conf_file,
                                 field="size")
    return SourceMaps(depth, normal, confidence)


def combine(maps: dict[str, SourceMaps], options: CombineOptions) -> tuple[dict[str, SourceMaps], dict[str, int]]:
    """One camera's maps per matcher -> the maps to fuse, and how many pixels each rule dropped."""
    out = {m: SourceMaps(s.depth.copy(), s.normal.copy(), s.confidence) for m, s in maps.items()}
    stats = {}
    sg = out.get(SEEDGROW)
    if sg is not None:
        low = (sg.depth > 0) & (sg.confidence < options.min_confidence)
        sg.depth[low] = 0
        stats["seedgrow_low_confidence"] = int(low.sum())
    pm = out.get(PATCHMATCH)
    if sg is not None and pm is not None:
        if sg.depth.shape != pm.depth.shape:
            raise WorkspaceError(f"seed-and-grow maps are {sg.depth.shape[::-1]} pixels but PatchMatch's are "
                                 f"{pm.depth.shape[::-1]}; run both at the same image size", field="max_image_size")
        sure = (sg.depth > 0) & (sg.confidence >= options.override_confidence)
        veto = sure & (pm.depth > 0) & (np.abs(pm.depth - sg.depth) > options.override_mm)
        pm.depth[veto] = 0
        stats["patchmatch_vetoed"] = int(veto.sum())
    for m, s in out.items():
        s.normal[s.depth <= 0] = 0
        stats[f"{m}_pixels"] = int((s.depth > 0).sum())
    return out, stats
