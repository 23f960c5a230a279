"""Memory a frame needs at the chosen settings, estimated before the run and refused if it cannot fit.

The figures per pixel come from what the matchers allocate (read from the code, not measured on a
sample), so they scale with any rig: image count, size, sources per image, pairs.

- PatchMatch (mvs/patchmatch.py) keeps every view of the frame it has loaded as float64 (8 B/px),
  and per reference image holds per source: the padded source image and source depth (float32,
  4 + 4), the per-view costs and the filter's photometric and geometric errors (float64, 8 + 8 + 8),
  the filter's empty depths (4) and two boolean masks (2): 38 B/px per source. Per reference besides:
  depth, normal (3), cost, the seeds' copies (1 + 3) and the window statistics (4), float64, plus
  the temporaries of np.where over them: about 20 float64 planes, 160 B/px.
- Seed-and-grow (mvs/seedgrow/matcher.py) grows one pair at a time in rectified images about the
  size of the originals: two 6-plane float64 fits (96), a dozen float64 maps (depth, refined, chi2s,
  gradients, confidence, disparity; ~100), the rectification maps and images (~40), and the same again
  for the pair's other direction, which the cross check reads: about 480 B/px; it keeps every pair's
  depth, chi2 and confidence (float64, 24 B/px) for the cross-pair check.
- Fusion reads every matcher's depth, normal and confidence maps of the frame (float32, 20 B/px).
- Carving (volume/carve.py, volume/matcher.py) holds a dense voxel grid over the visual hull's box:
  the bool grid the hull's octree fills (padded up to its coarsest cells), the uint8 copy carved in
  place and the bool result: about 4 B per voxel. How many voxels is known only once the hull is,
  so the estimate takes the most a hull can span: one that fills the largest matched image (each
  silhouette camera bounds it to its view) and is as deep as that image is long (the other cameras,
  seeing it from other sides, bound its depth the same way), at the default voxel of 1.5 pixel
  footprints; a voxel_mm given instead is turned into footprints at the rig's working volume. Per
  image besides: the matched image as float32 channels (up to 3), its marks and the decoded image
  (20 B/px), and for the largest the rasteriser's near, far and face maps and the written maps
  (float64, float64, int64; normal, depth, confidence float32: 44 B/px). On the sample's hull at
  640 px the grid holds 12.9 M voxels where the bound says 62 M (bench_volume's hull box).
"""
from __future__ import annotations

import os

from ..errors import OptionsError
from ..mvs.registry import CARVE, PATCHMATCH, SEEDGROW
from ..colmap_model.workspace import source_views
from ..workspace.images import matching_size

PATCHMATCH_VIEW_B = 8
PATCHMATCH_PER_SOURCE_B = 38
PATCHMATCH_REFERENCE_B = 160
SEEDGROW_PAIR_WORK_B = 480
SEEDGROW_PAIR_KEPT_B = 24
FUSION_MAP_B = 20
CARVE_VOXEL_B = 4
CARVE_IMAGE_B = 20
CARVE_RASTER_B = 44
CARVE_DEFAULT_VOXEL_PX = 1.5  # volume.carve's default voxel, in pixel footprints
# Python, numba, OpenCV and COLMAP themselves, and the decoded capture images
BASE_B = 600 * 2**20


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB"


def frame_memory(cap, options, matchers: tuple[str, ...]) -> dict[str, float]:
    """Estimated peak bytes of one frame, per stage (stages run one after another)."""
    rig = cap.rig
    stereo = rig.stereo_cameras
    size = options.max_image_size
    px = {}
    for cam in stereo:
        w, h = matching_size(cam.width, cam.height, size)
        px[cam.name] = w * h
    total_px = sum(px.values())
    largest = max(px.values(), default=0)
    need = {}
    if PATCHMATCH in matchers:
        n_src = max((len(v) for v in source_views(cap).values()), default=0)
        # the coarse level's views are a quarter of the pixels, cached beside the full ones
        need[PATCHMATCH] = (PATCHMATCH_VIEW_B * total_px * 1.25
                            + largest * (PATCHMATCH_PER_SOURCE_B * n_src + PATCHMATCH_REFERENCE_B))
    if SEEDGROW in matchers and rig.pairs:
        pair_px = [max(px.get(p.reference, 0), px.get(p.source, 0)) for p in rig.pairs]
        need[SEEDGROW] = SEEDGROW_PAIR_WORK_B * max(pair_px) + SEEDGROW_PAIR_KEPT_B * sum(pair_px)
    if CARVE in matchers and stereo:
        need[CARVE] = carve_memory(stereo, options)
    need["fusion"] = FUSION_MAP_B * total_px * max(len(matchers), 1)
    return {k: v + BASE_B for k, v in need.items()}


def carve_voxels(stereo, options) -> float:
    """The most voxels the carving grid can hold (see the module's docstring)."""
    sizes = [matching_size(c.width, c.height, options.max_image_size) for c in stereo]
    w, h = max(sizes, key=lambda s: s[0] * s[1])
    voxel_px = CARVE_DEFAULT_VOXEL_PX
    if options.carve.voxel_mm is not None:
        voxel_px = options.carve.voxel_mm / _footprint_mm(stereo, options.max_image_size)
    return (w / voxel_px) * (h / voxel_px) * (max(w, h) / voxel_px)


def _footprint_mm(stereo, max_image_size) -> float:
    """Median size (mm) of a matched pixel at the centre of the rig's working volume."""
    import numpy as np

    from ..rig.volume import frustum_volume

    volume = frustum_volume(stereo)
    if volume is None:
        raise OptionsError("the stereo cameras see no common volume, so carving's voxel size cannot be turned into "
                           "pixels; check the rig with validate-rig", field="carve.voxel_mm")
    sizes = []
    for c in stereo:
        z = float((c.rotation @ volume.centre + c.translation)[2])
        w, _ = matching_size(c.width, c.height, max_image_size)
        if z > 0:
            sizes.append(z / (c.fx * w / c.width))
    return float(np.median(sizes))


def carve_memory(stereo, options) -> float:
    """Estimated peak bytes of the carving matcher (without the base)."""
    px = [w * h for w, h in (matching_size(c.width, c.height, options.max_image_size) for c in stereo)]
    return (CARVE_VOXEL_B * carve_voxels(stereo, options) + CARVE_IMAGE_B * sum(px) + CARVE_RASTER_B * max(px))


def available_memory() -> int | None:
    """Bytes this machine can still give (None where it cannot tell)."""
    try:
        import psutil

        return int(psutil.virtual_memory().available)
    except ImportError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(cap, options, matchers: tuple[str, ...], *, workers: int, available: int | None = None) -> dict:
    """Raise an OptionsError, with the estimate, when ``workers`` frames at once cannot fit in memory."""
    need = frame_memory(cap, options, matchers)
    stage, per_frame = max(need.items(), key=lambda kv: kv[1])
    available = available_memory() if available is None else available
    total = per_frame * workers
    if available is not None and total > available:
        stereo = cap.rig.stereo_cameras
        w, h = matching_size(stereo[0].width, stereo[0].height, options.max_image_size)
        fix = "a smaller --max-image-size" + (" or fewer --workers" if workers > 1 else "")
        raise OptionsError(f"a frame needs about {_gib(per_frame)} ({stage}, {len(stereo)} stereo images of {w}x{h}) "
                           f"x {workers} worker(s) = {_gib(total)}, and this machine has {_gib(available)} free; "
                           f"give {fix}", field="max_image_size")
    return {"per_frame_bytes": per_frame, "stage": stage, "workers": workers, "available_bytes": available}
