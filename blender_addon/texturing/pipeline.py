"""One call from a workspace and a mesh to a baked atlas with its quality report."""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import TexturingError
from ..progress import Progress, checked, part
from .atlas import Atlas, AtlasOptions, TexelSurface, make_atlas, rasterize_atlas
from .bake import BakeOptions, BakeResult, bake
from .cameras import PinholeCamera, load_cameras, read_photo
from .image import erode_distance, linear_to_srgb
from .quality import psnr, render_atlas, seam_scores
from .threads import thread_map


@dataclass(frozen=True, kw_only=True)
class TextureOptions:
    atlas: AtlasOptions = field(default_factory=AtlasOptions)
    bake: BakeOptions = field(default_factory=BakeOptions)
    role: str = "texture"  # cameras of this role are baked
    frame: str | None = None  # "000"; None: every frame's images (one frame per workspace is usual)
    quality: bool = True  # re-render into each camera for the PSNR figures (a few seconds)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class TextureResult:
    cameras: list[PinholeCamera]
    atlas: Atlas
    surface: TexelSurface
    bake: BakeResult
    quality: dict


def quality_report(cameras: list[PinholeCamera], photos: list[np.ndarray], vertices: np.ndarray, faces: np.ndarray,
                   atlas: Atlas, result: BakeResult, *, outline_px: int = 3) -> dict:
    """Coverage and levelling figures of the bake, PSNR (sRGB, dB) of the baked model re-rendered
    into each camera against its photo (inside the subject, ``outline_px`` away from its outline),
    and seam scores."""
    report = {"bake": result.stats, "psnr_db": {}, "seams": seam_scores(atlas, linear_to_srgb(result.image))}

    fronts = result.fronts or [None] * len(cameras)

    def score(cam: PinholeCamera, photo: np.ndarray, front: np.ndarray | None) -> float:
        render, covered = render_atlas(cam, vertices, faces, atlas, result.image, front)
        mask = erode_distance(covered, outline_px) >= outline_px
        scale = 255.0 if photo.dtype == np.uint8 else 1.0
        return round(psnr(linear_to_srgb(render), photo[..., :3] / scale, mask), 3)

    for cam, value in zip(cameras, thread_map(score, cameras, photos, fronts)):  # one camera per core
        report["psnr_db"][cam.name] = value
    return report


def texture_mesh(workspace: str | Path, vertices: np.ndarray, faces: np.ndarray,
                 options: TextureOptions = TextureOptions(), *, roles: dict[str, str] | None = None,
                 atlas: Atlas | None = None, progress: Progress | None = None,
                 atlas_seconds: float | None = None) -> TextureResult:
    """Bake the workspace's texture cameras onto the mesh (vertices (n,3) in the workspace's world
    units, faces (m,3)); an existing ``atlas`` (e.g. from Blender UVs) skips xatlas, and
    ``atlas_seconds`` says how long making it took (the timings then include it).

    ``progress(fraction, stage)`` returning False cancels (raises :class:`~..errors.Cancelled`).
    Timings (wall and CPU seconds) of every stage, the atlas and the quality re-render included,
    are in ``bake.stats["seconds"]`` / ``["cpu_seconds"]``, their sums under "total".
    """
    report = checked(progress)

    cameras = load_cameras(workspace, role=options.role, roles=roles, frame=options.frame)
    if not cameras:
        raise TexturingError(f"no camera with role {options.role!r}", file=Path(workspace), field="roles")
    report(0.0, "read photos")
    photos = [read_photo(c) for c in cameras]
    clock = [(time.perf_counter(), time.process_time())]

    def lap() -> tuple[float, float]:
        clock.append((time.perf_counter(), time.process_time()))
        return tuple(round(b - a, 3) for a, b in zip(clock[-2], clock[-1]))

    if atlas is None:
        report(0.05, "UV atlas (xatlas)")
        atlas = make_atlas(vertices, faces, options.atlas)
    atlas_times = lap()
    if atlas_seconds is not None:  # made by the caller (Blender's Smart UV Project), before this clock
        atlas_times = (round(atlas_times[0] + atlas_seconds, 3), round(atlas_times[1] + atlas_seconds, 3))
    report(0.4, "atlas texels")
    surface = rasterize_atlas(atlas, vertices, faces)
    texel_times = lap()
    result = bake(vertices, faces, surface, cameras, photos, options.bake,
                  progress=part(progress, 0.45, 0.9))
    for key, index in (("seconds", 0), ("cpu_seconds", 1)):
        result.stats[key] = {"atlas": atlas_times[index], "atlas texels": texel_times[index], **result.stats[key]}
    quality = {}
    if options.quality:
        report(0.9, "quality report")
        lap()
        quality = quality_report(cameras, photos, vertices, faces, atlas, result)
        for key, value in zip(("seconds", "cpu_seconds"), lap()):
            result.stats[key]["quality re-render"] = value
    for key in ("seconds", "cpu_seconds"):
        result.stats[key]["total"] = round(sum(result.stats[key].values()), 3)
    report(1.0, "done")
    return TextureResult(cameras=cameras, atlas=atlas, surface=surface, bake=result, quality=quality)
