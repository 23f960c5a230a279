"""Bake the texture cameras' photos into the atlas: weights, levelling, blending, filling.

The mesh is first wound consistently and outwards (:mod:`.orientation`). For every atlas texel
and camera that sees it from the front and unoccluded (:mod:`.visibility`): a weight from the
viewing angle and the distance (acting in proportion to the photo's local detail above its noise:
where the photos hold only noise, the cameras that see a point weigh alike and average it), the
distance to the image border and to silhouettes and occlusion edges, and the photo's local
sharpness; the photo, its pixels' box blur undone to second order where detail stands above the
noise (:func:`.image.aperture_correct`), is sampled (Catmull-Rom cubic) in linear light. Cameras
are levelled against each other where they overlap (global gain/offset, then a smooth
per-vertex correction), blended by weight, and texels no camera saw are filled by push-pull
diffusion over the surface and marked in the source map (which camera weighed most at each
texel, or none); the charts are then dilated into the gutter so bilinear and mip-mapped lookups
at chart borders stay clean.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import Cancelled, TexturingError
from ..progress import Progress
from .atlas import TexelSurface
from .cameras import PinholeCamera
from .fill import dilate, push_pull, push_pull_points
from .image import aperture_correct, bicubic, bilinear, detail_gain, erode_distance, laplacian_energy, photo_to_linear
from .levelling import Gains, MeshLaplacian, fit_gains, scatter_to_vertices, smooth_field
from .orientation import oriented_faces
from .surface import face_normals, interpolate, vertex_normals
from .threads import pool, thread_map
from .visibility import DepthMap, VisibilityOptions, project_points, render_depth

SOURCE_NONE = 0  # source map: texel outside every chart (gutter, background)
SOURCE_FILLED = 255  # ... inside a chart, seen by no camera: filled from the surface around it

BACKGROUND_SKIP_LEVELS = 2  # the atlas background beyond the padding is filled at 1/4 resolution
FIT_TEXELS = 2_000_000  # texels used by the levelling fits, the fill's data and the disagreement figures


@dataclass(frozen=True, kw_only=True)
class BakeOptions:
    angle_power: float = 3.0  # weight ~ cos(viewing angle)^p
    border_fraction: float = 0.04  # weight falls to zero over this fraction of min(w, h) at the image border
    edge_px: int = 4  # ... and over this many pixels at silhouettes and occlusion edges
    silhouette_px: int = 2  # photo pixels this close to the background take their inner neighbours' colour
    sharpness_radius_px: int = 6  # window of the local Laplacian energy
    sharpness_power: float = 0.5  # weight ~ (energy / median energy)^p, clipped to [1/4, 4]^p
    weight_floor: float = 1e-3  # soft terms never reach zero: a grazing or edge view still textures
    level_global: bool = True
    level_local: bool = True
    local_smoothness: float = 20.0  # per-vertex correction: smoothing strength (edges^2)
    local_decay_edges: float = 30.0  # ... fading to no correction over this many edges away from overlaps
    padding: int = 4  # texels of dilation beyond chart borders
    fill_cell_texels: float = 4.0  # voxel of the 3D push-pull that fills unseen texels, in texel sizes
    interpolation: str = "cubic"  # photo look-up: "cubic" (Catmull-Rom, keeps detail) or "linear"
    # width of the area each photo pixel integrates light over, in pixels: its box blur is undone to
    # second order where the detail stands above the noise (image.aperture_correct); 0: off
    pixel_aperture: float = 1.0
    # the angle and distance terms weigh in proportion to the local detail above the noise (equal
    # weights where the photos hold only noise: it averages); False: always cos^p (ref / z)^2
    adaptive_weights: bool = True
    visibility: VisibilityOptions = field(default_factory=VisibilityOptions)


@dataclass
class CameraSamples:
    """One camera's view of the texels: texel (k,) index into the surface arrays, weight (k,),
    colour (k,3) linear as sampled, levelled (k,3) after colour levelling."""

    name: str
    texel: np.ndarray
    weight: np.ndarray
    colour: np.ndarray
    levelled: np.ndarray
    sharpness: np.ndarray


@dataclass
class BakeResult:
    """image (R,R,3) float32 linear light (row 0 = top); textured (R,R): texels some camera saw;
    chart (R,R): texels inside charts; source (R,R) uint8: 1 + index of the camera that weighed
    most at each texel, SOURCE_FILLED where none saw it, SOURCE_NONE outside the charts; cameras:
    their names in that order; stats: JSON-ready numbers; samples: per camera, if kept."""

    image: np.ndarray
    textured: np.ndarray
    chart: np.ndarray
    stats: dict
    samples: list[CameraSamples] | None = None
    source: np.ndarray | None = None
    cameras: list[str] = field(default_factory=list)
    fronts: list[np.ndarray] | None = None

    def source_legend(self) -> dict[str, str]:
        """What each value of the source map means (for the deliverable's metadata)."""
        return {str(SOURCE_NONE): "no surface (gutter)", **{str(k + 1): name for k, name in enumerate(self.cameras)},
                str(SOURCE_FILLED): "seen by no camera: filled from the surface around it"}


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def edge_distance(depth_map: DepthMap, options: BakeOptions) -> np.ndarray:
    """(H,W) uint8 distance in pixels (capped at edge_px) to the background or a depth jump."""
    d = depth_map.depth.astype(np.float64)
    valid = np.isfinite(d)
    cam = depth_map.camera
    vis = options.visibility
    limit = np.where(valid, d, 0) / cam.K[0, 0] * (vis.jump_px + vis.slope_px * vis.max_slope)
    p = np.pad(np.where(valid, d, np.inf), 1, mode="edge")
    centre = p[1:-1, 1:-1]
    with np.errstate(invalid="ignore"):
        jump = np.zeros(d.shape, dtype=bool)
        for nb in (p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]):
            jump |= ~(np.abs(nb - centre) <= limit)
    return erode_distance(valid & ~jump, options.edge_px)


def sample_camera(depth_map: DepthMap, photo: np.ndarray, surface: TexelSurface, normals: np.ndarray,
                  texel_face_normals: np.ndarray, options: BakeOptions, reference_distance: float) -> CameraSamples:
    """Visibility, colour, weight (without the sharpness term) and raw sharpness of one camera.

    normals (k,3): the texels' outward (interpolated vertex) normals, texel_face_normals (k,3) their
    triangles' outward normals. The distance term is (reference_distance / z)^2, the same reference
    for every camera so that a closer camera (more pixels on the surface) weighs more."""
    camera = depth_map.camera
    if photo.shape[:2] != (camera.height, camera.width):
        raise TexturingError(f"photo is {photo.shape[1]}x{photo.shape[0]}, camera {camera.name} is "
                             f"{camera.width}x{camera.height}", field="photo")
    proj = project_points(depth_map, surface.position, normals, options.visibility, texel_face_normals)
    texel = np.flatnonzero(proj.visible)
    uv, z, cos = proj.uv[texel], proj.z[texel], proj.cos[texel]
    linear = photo_to_linear(photo[..., :3])
    inner = erode_distance(np.isfinite(depth_map.depth), options.silhouette_px + 1)
    if options.silhouette_px > 0:
        # Pixels on the subject's outline mix it with the background; a grazing view maps each of
        # them onto a wide strip of surface. Replace them by their inner neighbours' colour.
        linear, _ = dilate(linear, inner >= options.silhouette_px, options.silhouette_px + 1)
    # the detail above the noise, from pixels whose 3x3 Laplacian reads no replaced pixel
    detail, laplacian = detail_gain(linear, inner > options.silhouette_px)
    linear = aperture_correct(linear, detail, laplacian, options.pixel_aperture)
    del laplacian
    grey = photo[..., :3].astype(np.float32).mean(axis=2) / (255.0 if photo.dtype == np.uint8 else 1.0)
    sharpness = laplacian_energy(grey, options.sharpness_radius_px).astype(np.float32)
    # colour and sharpness from one lookup of a 4-channel image: the gathers dominate
    stack = np.concatenate([linear, sharpness[..., None]], axis=2)
    looked_up = bicubic(stack, uv) if options.interpolation == "cubic" else bilinear(stack, uv)
    colour, sharp = np.ascontiguousarray(looked_up[:, :3]), looked_up[:, 3].copy()
    floor = options.weight_floor
    # A sample's error is the photo's noise, the same for every camera, plus the detail its pixel
    # footprint on the surface loses, which grows as the view turns grazing or moves away. Where
    # the photo holds no detail above its noise, equal weights average the cameras' noise best;
    # where detail dominates, the sharper (more frontal, closer) view should win. So the angle and
    # distance terms act in proportion to the detail gain g: cos^(1 + (p - 1) g) (ref / z)^(2 g).
    g = detail[np.clip(uv[:, 1].astype(np.int64), 0, camera.height - 1),
               np.clip(uv[:, 0].astype(np.int64), 0, camera.width - 1)] if options.adaptive_weights else 1.0
    c = np.clip(cos, 1e-6, 1.0)
    w = np.exp(np.log(c) * (1.0 + (options.angle_power - 1.0) * g)
               + 2.0 * g * np.log(np.float32(reference_distance) / z)).astype(np.float32)
    margin = np.minimum(np.minimum(uv[:, 0], camera.width - uv[:, 0]), np.minimum(uv[:, 1], camera.height - uv[:, 1]))
    w *= np.maximum(_smoothstep(margin / (options.border_fraction * min(camera.width, camera.height))), floor)
    dist = edge_distance(depth_map, options)
    col = np.clip(uv[:, 0].astype(np.int64), 0, camera.width - 1)
    row = np.clip(uv[:, 1].astype(np.int64), 0, camera.height - 1)
    w *= np.maximum(_smoothstep(dist[row, col] / max(options.edge_px, 1)), floor)
    return CameraSamples(name=camera.name, texel=texel, weight=w.astype(np.float32), colour=colour,
                         levelled=colour.copy(), sharpness=sharp)


def _apply_sharpness(samples: list[CameraSamples], options: BakeOptions) -> None:
    """Weight by sharpness relative to the median over all cameras (a blurred camera loses)."""
    every = np.concatenate([s.sharpness for s in samples])
    if not len(every) or options.sharpness_power == 0:
        return
    median = float(np.median(every)) + 1e-12
    for s in samples:
        s.weight *= np.power(np.clip(s.sharpness / median, 0.25, 4.0), options.sharpness_power).astype(np.float32)


def fit_stride(n_texels: int) -> int:
    """Levelling fits and the disagreement figures use every k-th texel beyond FIT_TEXELS texels:
    the fitted fields are smooth over many texels, so more samples only cost time."""
    return max(1, -(-n_texels // FIT_TEXELS))


def _blend(samples: list[CameraSamples], n_texels: int,
           take: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean colour (K,3) of the levelled samples and the total weight (K,); with ``take``
    (one bool mask per camera's samples) only those samples count."""
    num = np.zeros((n_texels, 3), np.float32)
    den = np.zeros(n_texels, np.float32)
    for k, s in enumerate(samples):
        m = slice(None) if take is None else take[k]
        w = s.weight[m]
        num[s.texel[m]] += s.levelled[m] * w[:, None]
        den[s.texel[m]] += w
    colour = np.divide(num, den[:, None], out=np.zeros_like(num), where=den[:, None] > 0)
    return colour, den


Overlap = tuple[int, int, np.ndarray, np.ndarray]


def overlaps(samples: list[CameraSamples], n_texels: int) -> list[Overlap]:
    """For each camera pair: (a, b, slots in a's samples, slots in b's) of the texels both see."""
    slots = []
    for s in samples:
        slot = np.full(n_texels, -1, np.int64)
        slot[s.texel] = np.arange(len(s.texel))
        slots.append(slot)
    pairs = []
    for a in range(len(samples)):
        for b in range(a + 1, len(samples)):
            both = np.flatnonzero((slots[a] >= 0) & (slots[b] >= 0))
            pairs.append((a, b, slots[a][both], slots[b][both]))
    return pairs


def _disagreement(samples: list[CameraSamples], pairs: list[Overlap]) -> float:
    """Mean absolute linear colour difference between cameras on the texels they share,
    weighted by the smaller of the two weights (what a blend would show)."""
    total, count = 0.0, 0.0
    for a, b, ia, ib in pairs:
        w = np.minimum(samples[a].weight[ia], samples[b].weight[ib]).astype(np.float64)
        total += float((np.abs(samples[a].levelled[ia] - samples[b].levelled[ib]).mean(axis=1) * w).sum())
        count += float(w.sum())
    return total / count if count else 0.0


def level_global(samples: list[CameraSamples], pairs: list[Overlap]) -> Gains:
    """Fit and apply a gain and offset per camera and channel (see :func:`.levelling.fit_gains`)."""
    data = []
    for a, b, ia, ib in pairs:
        w = np.minimum(samples[a].weight[ia], samples[b].weight[ib])
        data.append((a, b, samples[a].levelled[ia], samples[b].levelled[ib], w))
    gains = fit_gains(data, len(samples))
    for k, s in enumerate(samples):
        s.levelled = (s.levelled * gains.gain[k].astype(np.float32) + gains.offset[k].astype(np.float32))
    return gains


def level_local(samples: list[CameraSamples], surface: TexelSurface, faces: np.ndarray, n_vertices: int,
                options: BakeOptions) -> list[float]:
    """Per camera, a smooth per-vertex additive correction towards the blend where others also see
    the surface (one solve for all cameras); returns each camera's mean absolute correction."""
    n_texels = len(surface.pixel)
    fit = np.zeros(n_texels, bool)
    fit[::fit_stride(n_texels)] = True
    take = [fit[s.texel] for s in samples]
    consensus, total = _blend(samples, n_texels, take)
    masses, targets = [], []
    for s, m in zip(samples, take):
        texel, weight = s.texel[m], s.weight[m]
        overlap = np.minimum(weight, total[texel] - weight)
        use = overlap > 0
        t = texel[use]
        mass, mean = scatter_to_vertices(consensus[t] - s.levelled[m][use], overlap[use], faces,
                                         surface.triangle[t], surface.bary[t], n_vertices)
        if (mass > 0).any():
            mass = mass / mass[mass > 0].mean()
        masses.append(np.repeat(mass[:, None], 3, axis=1))
        targets.append(mean)
    fields = smooth_field(MeshLaplacian.of(faces, n_vertices), np.hstack(masses), np.hstack(targets),
                          smoothness=options.local_smoothness, decay_edges=options.local_decay_edges)
    sizes = []
    for k, s in enumerate(samples):
        correction = interpolate(fields[:, 3 * k:3 * k + 3], faces, surface.triangle[s.texel], surface.bary[s.texel])
        s.levelled = s.levelled + correction
        sizes.append(float(np.abs(correction).mean()) if len(correction) else 0.0)
    return sizes


def texel_size(surface: TexelSurface, sample: int = 20000) -> float:
    """Median distance in world units between a texel's point and its right-hand neighbour's."""
    r = surface.resolution
    slot = np.full(r * r, -1, np.int64)
    slot[surface.pixel] = np.arange(len(surface.pixel))
    right = slot[np.minimum(surface.pixel[::max(1, len(surface.pixel) // sample)] + 1, r * r - 1)]
    left = np.arange(len(surface.pixel))[::max(1, len(surface.pixel) // sample)]
    ok = right >= 0
    if not ok.any():
        return 1.0
    return float(np.median(np.linalg.norm(surface.position[right[ok]] - surface.position[left[ok]], axis=1)))


def _fill_unseen(vertices: np.ndarray, faces: np.ndarray, surface: TexelSurface, colour: np.ndarray,
                 seen: np.ndarray, options: BakeOptions) -> np.ndarray:
    """Colours (u,3) of the unseen texels: a 3D push-pull from the seen ones (every k-th beyond
    FIT_TEXELS: each fill cell averages hundreds of texels) read back at the mesh vertices and
    interpolated over each triangle, which is continuous across UV seams as the texels are."""
    known = np.flatnonzero(seen)[::fit_stride(int(seen.sum()))]
    at_vertices = push_pull_points(surface.position[known], colour[known], vertices,
                                   options.fill_cell_texels * texel_size(surface))
    unseen = ~seen
    return interpolate(at_vertices, faces, surface.triangle[unseen], surface.bary[unseen])


def bake(vertices: np.ndarray, faces: np.ndarray, surface: TexelSurface, cameras: list[PinholeCamera],
         photos: list[np.ndarray], options: BakeOptions = BakeOptions(), *, progress: Progress | None = None,
         keep_samples: bool = False) -> BakeResult:
    """Bake photos ((H,W,3) uint8 sRGB or float linear, one per camera) onto the atlas texels.

    vertices (n,3) and faces (m,3) are the mesh the ``surface`` was rasterised from (world units
    of the cameras). ``progress(fraction, stage)`` is called between stages; returning False
    cancels (raises :class:`~..errors.Cancelled`).
    """
    if len(cameras) != len(photos):
        raise TexturingError(f"{len(cameras)} cameras but {len(photos)} photos", field="photos")
    if not cameras:
        raise TexturingError("no texture cameras to bake from", field="cameras")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    timings: dict[str, float] = {}
    cpu_timings: dict[str, float] = {}
    clock, cpu_clock = time.perf_counter(), time.process_time()
    n_stages = len(cameras) + 5

    def stage(done: int, name: str) -> None:
        nonlocal clock, cpu_clock
        now, cpu_now = time.perf_counter(), time.process_time()
        timings[name], cpu_timings[name] = round(now - clock, 3), round(cpu_now - cpu_clock, 3)
        clock, cpu_clock = now, cpu_now
        if progress is not None and progress(done / n_stages, name) is False:
            raise Cancelled(name)

    n_texels = len(surface.pixel)
    centroid = vertices.mean(axis=0)
    reference = float(np.median([np.linalg.norm(c.centre - centroid) for c in cameras]))
    depth_maps = thread_map(lambda cam: render_depth(cam, vertices, faces), cameras)
    outward, orientation = oriented_faces(vertices, faces, depth_maps)
    # vertex normals of the outward winding, interpolated with the texels' own corner order
    normals = interpolate(vertex_normals(vertices, outward), faces, surface.triangle, surface.bary)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    flat = face_normals(vertices, outward)
    flat = (flat / np.maximum(np.linalg.norm(flat, axis=1, keepdims=True), 1e-30)).astype(np.float32)[surface.triangle]
    stage(1, "z-buffers and orientation")
    # The cameras are sampled independently, in threads (:mod:`.threads`). Each camera's stage
    # ends when its samples are ready, in camera order.
    samples = []
    with pool(len(cameras)) as executor:
        pending = [executor.submit(sample_camera, dm, np.asarray(photo), surface, normals, flat, options, reference)
                   for dm, photo in zip(depth_maps, photos)]
        try:
            for k, (dm, job) in enumerate(zip(depth_maps, pending)):
                samples.append(job.result())
                stage(k + 2, f"sample {dm.camera.name}")
        finally:
            for job in pending:
                job.cancel()  # after an error or a cancel: those not started yet are dropped
    fronts = [dm.triangle for dm in depth_maps]
    del depth_maps, pending
    _apply_sharpness(samples, options)
    stride = fit_stride(n_texels)
    pairs = [(a, b, ia[::stride], ib[::stride]) for a, b, ia, ib in overlaps(samples, n_texels)]
    before = _disagreement(samples, pairs)
    gains = Gains(np.ones((len(samples), 3)), np.zeros((len(samples), 3)))
    if options.level_global and len(samples) > 1:
        gains = level_global(samples, pairs)
    after_global = _disagreement(samples, pairs)
    stage(len(cameras) + 2, "level global")
    local = [0.0] * len(samples)
    if options.level_local and len(samples) > 1:
        local = level_local(samples, surface, faces, len(vertices), options)
    after_local = _disagreement(samples, pairs)
    stage(len(cameras) + 3, "level local")
    colour, total = _blend(samples, n_texels)
    seen = total > 0
    best = np.zeros(n_texels, np.float32)
    source_of = np.full(n_texels, SOURCE_FILLED, np.uint8)
    for k, s in enumerate(samples):
        wins = s.weight > best[s.texel]
        best[s.texel[wins]] = s.weight[wins]
        source_of[s.texel[wins]] = k + 1
    stage(len(cameras) + 4, "blend")
    if seen.any() and not seen.all():
        colour[~seen] = _fill_unseen(vertices, faces, surface, colour, seen, options)
    r = surface.resolution
    image = np.zeros((r * r, 3), np.float32)
    image[surface.pixel] = colour
    textured = np.zeros(r * r, bool)
    textured[surface.pixel[seen]] = True
    source = np.full(r * r, SOURCE_NONE, np.uint8)
    source[surface.pixel] = source_of
    image, textured, source = image.reshape(r, r, 3), textured.reshape(r, r), source.reshape(r, r)
    chart = surface.mask
    if seen.any():
        image, grown = dilate(image, chart, options.padding)
        # Beyond the gutter: a coarse continuation, so mip-maps do not pull in black.
        image = push_pull(image, grown, skip_levels=BACKGROUND_SKIP_LEVELS)
    stage(len(cameras) + 5, "fill")
    stats = {
        "resolution": r,
        "chart_texels": int(n_texels),
        "textured_texels": int(seen.sum()),
        "textured_fraction": float(seen.mean()) if n_texels else 0.0,
        "atlas_utilisation": float(n_texels / (r * r)),
        "cameras": {s.name: {"visible_texels": int(len(s.texel)),
                             "visible_fraction": float(len(s.texel) / max(n_texels, 1)),
                             "gain": gains.gain[k].round(5).tolist(), "offset": gains.offset[k].round(5).tolist(),
                             "mean_local_correction": round(local[k], 6)}
                    for k, s in enumerate(samples)},
        "camera_disagreement": {"before": round(before, 6), "after_global": round(after_global, 6),
                                "after_local": round(after_local, 6)},
        "orientation": orientation,
        "dominant_texels": {s.name: int((source_of == k + 1).sum()) for k, s in enumerate(samples)},
        "seconds": timings,
        "cpu_seconds": cpu_timings,  # process CPU time: wall time without waiting for shared cores
    }
    return BakeResult(image=image, textured=textured, chart=chart, stats=stats,
                      samples=samples if keep_samples else None, source=source, cameras=[c.name for c in cameras],
                      fronts=fronts)
