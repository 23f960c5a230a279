"""The depth maps fusion takes, per matcher, and how two matchers' maps are combined.

Which files a matcher writes is the registry's (mvs/registry.py): PatchMatch's maps are
``<image>.geometric.bin``; seed-and-grow's are ``<image>.seedgrow.bin`` with a confidence map
beside them (0..1, 0 = none). Combining is per pixel and per camera: pixels of a matcher with
confidence below ``min_confidence`` are dropped, and where it is sure (``override_confidence``)
and a matcher without confidence (PatchMatch) disagrees by more than ``override_mm``, that
pixel is dropped (a wrong match that the geometric pass did not catch). What remains of both
goes to one ``stereo_fusion`` call, which then only fuses what the views agree on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkspaceError
from ..mvs.registry import matcher as registered
from ..validation import check_fields, positive, within
from ..workspace import DenseWorkspace
from ..workspace.maps import read_map


@dataclass(frozen=True, kw_only=True)
class CombineOptions:
    min_confidence: float = 0.2  # seed-and-grow pixels below this are not fused
    override_confidence: float = 0.6  # seed-and-grow this sure vetoes a disagreeing PatchMatch pixel
    override_mm: float = 1.0

    def validate(self) -> "CombineOptions":
        check_fields(self)
        within(self, "min_confidence", 0.0, 1.0)
        within(self, "override_confidence", 0.0, 1.0)
        positive(self, "override_mm")
        return self


@dataclass
class SourceMaps:
    depth: np.ndarray  # (H, W), 0 = none
    normal: np.ndarray  # (H, W, 3)
    confidence: np.ndarray | None = None  # (H, W) 0..1


def load_source(ws: DenseWorkspace, image: str, matcher: str) -> SourceMaps:
    m = registered(matcher)
    depth_file, normal_file = ws.map_path(image, m.map_kind), ws.map_path(image, m.map_kind, "normal")
    if not depth_file.is_file():
        raise WorkspaceError(f"no {matcher} depth map for {image} (run the {matcher} stage first)", file=depth_file)
    depth = read_map(depth_file)
    normal = read_map(normal_file)
    if depth.ndim != 2 or normal.shape != depth.shape + (3,):
        raise WorkspaceError(f"{matcher} normal map is {normal.shape}, expected {depth.shape + (3,)}",
                             file=normal_file, field="size")
    confidence = None
    if m.writes_confidence:
        conf_file = ws.map_path(image, m.map_kind, "confidence")
        confidence = read_map(conf_file) if conf_file.is_file() else np.where(depth > 0, 1.0, 0.0).astype(np.float32)
        if confidence.shape != depth.shape:
            raise WorkspaceError(f"confidence map is {confidence.shape}, the depth map {depth.shape}", file=conf_file,
                                 field="size")
    return SourceMaps(depth, normal, confidence)


def _yield_to_stereo(maps: dict[str, SourceMaps]) -> dict[str, int]:
    """A fallback matcher's pixels (space carving) go where another matcher gave that pixel a depth:
    stereo wins wherever it answers, the fallback fills only what it left empty. In place."""
    stats = {}
    answered = None
    for m, s in maps.items():
        if not registered(m).fallback:
            answered = (s.depth > 0) if answered is None else (answered | (s.depth > 0))
    for m, s in maps.items():
        if registered(m).fallback and answered is not None:
            if answered.shape != s.depth.shape:
                raise WorkspaceError(f"{m} maps are {s.depth.shape[::-1]} pixels, the stereo maps "
                                     f"{answered.shape[::-1]}; run all at the same image size", field="max_image_size")
            taken = answered & (s.depth > 0)
            s.depth[taken] = 0
            stats[f"{m}_left_to_stereo"] = int(taken.sum())
    return stats


def combine(maps: dict[str, SourceMaps], options: CombineOptions) -> tuple[dict[str, SourceMaps], dict[str, int]]:
    """One camera's maps per matcher -> the maps to fuse, and how many pixels each rule dropped."""
    out = {m: SourceMaps(s.depth.copy(), s.normal.copy(), s.confidence) for m, s in maps.items()}
    stats = _yield_to_stereo(out)
    rated = {m: s for m, s in out.items() if s.confidence is not None}
    for m, s in rated.items():
        low = (s.depth > 0) & (s.confidence < options.min_confidence)
        s.depth[low] = 0
        stats[f"{m}_low_confidence"] = int(low.sum())
    for r, sure_maps in ((r, s) for r, s in rated.items() if not registered(r).fallback):
        for m, s in out.items():
            if s.confidence is not None:
                continue
            if sure_maps.depth.shape != s.depth.shape:
                raise WorkspaceError(f"{r} maps are {sure_maps.depth.shape[::-1]} pixels but {m}'s are "
                                     f"{s.depth.shape[::-1]}; run both at the same image size", field="max_image_size")
            sure = (sure_maps.depth > 0) & (sure_maps.confidence >= options.override_confidence)
            veto = sure & (s.depth > 0) & (np.abs(s.depth - sure_maps.depth) > options.override_mm)
            s.depth[veto] = 0
            stats[f"{m}_vetoed"] = int(veto.sum())
    for m, s in out.items():
        s.normal[s.depth <= 0] = 0
        stats[f"{m}_pixels"] = int((s.depth > 0).sum())
    return out, stats
