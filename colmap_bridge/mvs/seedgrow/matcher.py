"""Seed-and-grow matching of a workspace's stereo pairs (any orientation), frame by frame.

Per frame: rectify every pair; seeds from a regular 3D grid, searched along their whole column,
kept when unique, well fitted (chi-squared) and, where the other pair sees them, confirmed by
it; best-first growth; least-squares refinement of every grown pixel; the chi-squared,
skew, cross-pair and local-median checks; maps written for both cameras of each pair.
"""
from __future__ import annotations

import json
import os
import time
from concurrent.futures import ThreadPoolExecutor, TimeoutError
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ... import atomic
from ...cancel import CancelToken
from ...workspace import View
from ...workspace.maps import map_path
from ...errors import WorkspaceError
from ...progress import Progress, Steps
from . import kernels
from .edges import compete_at_edges, jump_pixels
from .noise import noise_sigma, residual_sigma
from .options import SeedGrowOptions
from .outputs import KIND, camera_maps, rect_normals, write_camera_maps, write_pair_ply
from .rectify import RectifiedPair, rectify
from .views import PairJob, PairViews, WorkspaceViews


@dataclass
class PairState:
    job: PairJob
    pair: RectifiedPair
    tgt_gy: np.ndarray
    ref_valid: np.ndarray  # the rectified pixel comes from inside the original image
    tgt_valid: np.ndarray
    noise: float  # image noise sigma (grey levels) the thresholds are measured in
    depth_range: tuple[float, float] | None  # the reference image's (near, far) mm, where the workspace has one
    ref_gy: np.ndarray | None = None  # the reference image's column gradient, for matching the other way round
    z: np.ndarray | None = None  # rectified reference depth (mm), nan = none
    disparity: np.ndarray | None = None  # the grown disparities behind ``z`` (nan = none)
    ncc: np.ndarray | None = None
    confidence: np.ndarray | None = None
    chi2: np.ndarray | None = None
    stats: dict = field(default_factory=dict)
    # what the post-checks judged, for measuring them against ground truth: the depth of every
    # grown pixel before any check (float32, nan = none) and, per check, the pixels it removed
    grown_z: np.ndarray | None = None
    removed: dict = field(default_factory=dict)


def patch_levels(options: SeedGrowOptions) -> np.ndarray:
    """(n, step) per patch size, sampled on a (2n+1)^2 grid: the fixed diameter (9x9 samples),
    1.5x and 2x it up to maxpatchdiameter (same cost), and a small dense 7x7 patch for oblique
    surface, where the two views' patches differ by more than an affine warp."""
    d0 = options.fixedpatchdiameter
    rows = [(4, max(1, d0 // 8))]
    for factor in (1.5, 2.0):
        d = int(round(d0 * factor))
        if d <= options.maxpatchdiameter and max(1, d // 8) > rows[-1][1]:
            rows.append((4, d // 8))
    rows.append((3, 1))
    return np.array(rows, dtype=np.int64)


def _column_gradient(image: np.ndarray) -> np.ndarray:
    gy = np.zeros_like(image)
    gy[1:-1] = 0.5 * (image[2:] - image[:-2])
    return gy


def _prepare(views: WorkspaceViews, job: PairJob, options: SeedGrowOptions) -> PairState:
    pair = rectify(views.view(job.frame, job.ref), views.view(job.frame, job.tgt))
    gy = _column_gradient(pair.tgt_image)
    noise = options.pixelnoise
    if noise <= 0:
        # of the captured images: the rectified ones are interpolated, which hides the noise from
        # a high-pass estimator far more than from the fits' residuals
        noise = 0.5 * sum(noise_sigma(v.image, background=options.background_level) for v in (pair.ref, pair.tgt))
    # patches use the valid samples they cover (kernels._sample_ok), so the masks stay as they are
    state = PairState(job, pair, gy, pair.ref_valid, pair.tgt_valid, noise, views.depth_range(job.frame, job.ref))
    if options.left_right_max_diff > 0:
        state.ref_gy = _column_gradient(pair.ref_image)
    state.stats["image_noise_sigma"] = round(float(noise), 3)
    return state


def support_k(noise: float, options: SeedGrowOptions) -> float:
    """The kernels' support-weight constant 1 / (2 scale^2), the grey-level scale in the pair's
    noise sigmas (0 = unweighted patches)."""
    if options.support_contrast <= 0:
        return 0.0
    scale = options.support_contrast * noise
    return 1.0 / (2.0 * scale * scale)


def seed_pixels(state: PairState, options: SeedGrowOptions):
    """Seed candidates: reference pixels and the disparity range to search along each one's ray.

    With a seed volume (the legacy box): its grid points seen by both cameras and the pixel lattice,
    each searched over the box's depths along its ray. Without one (the default): the pixel lattice,
    searched over the reference image's depth range, which import derives for any rig."""
    o = options
    pair = state.pair
    h, w = pair.shape
    box = o.seed_box()
    keys = np.zeros(0, np.int64)
    if box is not None:
        axes = [np.arange(lo, hi + 1e-9, o.seedspacing) for lo, hi in zip(*box)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        uv, z = pair.project_ref(grid)
        uvt, zt = pair.project_tgt(grid)
        xi, yi = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
        xt, yt = np.round(uvt[:, 0]).astype(np.int64), np.round(uvt[:, 1]).astype(np.int64)
        inside = (z > 0) & (zt > 0) & (xi >= 0) & (yi >= 0) & (xi < w) & (yi < h) & (xt >= 0) & (yt >= 0) & (xt < w) & (yt < h)
        inside[inside] = state.ref_valid[yi[inside], xi[inside]] & state.tgt_valid[yt[inside], xt[inside]]
        keys = yi[inside] * w + xi[inside]
    elif state.depth_range is None:
        raise WorkspaceError(f"{state.job.label}: no seed volume and no depth range for {pair.ref.name} "
                             "(import writes one; or give seed_xmin..seed_zmax)", field="seed_xmin")
    if o.seed_pixel_step > 0:
        # a pixel lattice as well: the grid's projections thin out where the volume is deep (a
        # parallel pair's frustum), and a region the growth cannot reach needs a seed of its own
        ly, lx = np.mgrid[o.seed_pixel_step // 2:h:o.seed_pixel_step, o.seed_pixel_step // 2:w:o.seed_pixel_step]
        ly, lx = ly.ravel(), lx.ravel()
        lattice = state.ref_valid[ly, lx]
        keys = np.concatenate([keys, ly[lattice] * w + lx[lattice]])
    keys = np.unique(keys)
    ys, xs = keys // w, keys % w
    K = pair.K
    rays = np.stack([(xs - K[0, 2]) / K[0, 0], (ys - K[1, 2]) / K[1, 1], np.ones(len(xs))], -1)
    dirs = rays @ pair.rect_from_world  # world direction per unit of rectified depth
    if box is not None:
        # depth interval of the seed box along each pixel's ray (slab intersection in world space)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (box[0] - pair.ref.centre) / dirs
            t2 = (box[1] - pair.ref.centre) / dirs
        near = np.nanmax(np.minimum(t1, t2), axis=1).clip(min=1.0)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
    else:
        # the image's depths are along its own optical axis; rectified depth differs by the cosine
        # between the two axes along each ray
        along = dirs @ pair.ref.R[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            near, far = state.depth_range[0] / along, state.depth_range[1] / along
        near = np.where(along > 0, near, np.inf).clip(min=1.0)
        far = np.where(along > 0, far, 0.0)
    keep = far > near
    xs, ys, near, far = xs[keep], ys[keep], near[keep], far[keep]
    return xs, ys, pair.disparity_of_depth(far), pair.disparity_of_depth(near)


def _search_seeds(state: PairState, options: SeedGrowOptions, levels: np.ndarray):
    xs, ys, dmin, dmax = seed_pixels(state, options)
    pair = state.pair
    n, step = levels[0]
    found = np.zeros((len(xs), 3))
    kernels.search_seeds(pair.ref_image, pair.tgt_image, state.ref_valid, state.tgt_valid, xs, ys, dmin, dmax,
                         n, step, options.min_texture * state.noise, options.background_level, found,
                         support_k(state.noise, options))
    good = (found[:, 1] >= options.min_ncc_seed) & (found[:, 2] < options.seed_uniqueness * found[:, 1])
    state.stats.update(seed_candidates=int(len(xs)), seeds_correlated=int(good.sum()))
    return xs[good], ys[good], found[good, 0], found[good, 1]


def _refine_points(state: PairState, xs, ys, s, levels, options):
    """Least-squares fit at given pixels (the seeds); rows (s, sx, sy, gain, chi2_raw, ncc), ok."""
    pair = state.pair
    disparity = np.full(pair.shape, np.nan, np.float32)
    disparity[ys, xs] = s
    out = np.full(pair.shape + (6,), np.nan)
    ok = np.zeros(pair.shape, bool)
    kernels.refine_all(pair.ref_image, pair.tgt_image, state.tgt_gy, state.ref_valid, state.tgt_valid, disparity,
                       np.zeros(pair.shape, np.int8), levels, options.lsm_iterations, options.background_level, out, ok,
                       support_k(state.noise, options))
    return out[ys, xs], ok[ys, xs]


def _fit_ok(fit: np.ndarray, ok: np.ndarray, options: SeedGrowOptions, chi2_limit: float, noise: float) -> np.ndarray:
    keep = ok.copy()
    if options.chi2_check:
        keep &= fit[..., 4] / noise ** 2 <= chi2_limit
    return keep


def skew_error(fit: np.ndarray) -> np.ndarray:
    """How far each fitted patch warp (sx, sy) is from the disparity gradient of the refined map
    around it (px/px): a correct match on a smooth surface warps its patch as its neighbours say.
    One-sided differences on each side count too: at a depth edge the pixel's own surface lies on
    one side only, and a central difference across the edge would condemn a correct match; pixels
    without a neighbour on an axis are judged by the other axis alone (kernels.skew_errors)."""
    out = np.empty(fit.shape[:2])
    kernels.skew_errors(np.ascontiguousarray(fit, np.float64), out)
    return out


def _cross(state: PairState, other: PairState, z: np.ndarray, chi2: np.ndarray, levels, options):
    """kernels.cross_check of ``z`` (this pair's rectified depth, with its chi-squared) against ``other``."""
    p, q = state.pair, other.pair
    status = np.full(z.shape, -1, np.int8)
    refined = np.full(z.shape, np.nan)
    chi2_geo = np.zeros(z.shape)
    o_depth = other.z if other.z is not None else np.full(q.shape, np.nan)
    o_chi2 = other.chi2 if other.chi2 is not None else np.full(q.shape, np.nan)
    noise = 1.0 / other.noise ** 2
    kernels.cross_check(z, chi2, p.rect_from_world, p.ref.centre, p.tgt.centre, p.K, o_depth, o_chi2,
                        q.rect_from_world, q.ref.centre, q.tgt.centre, q.K, q.baseline, q.ref_image, q.tgt_image,
                        other.tgt_gy, other.ref_valid, other.tgt_valid, levels, options.min_ncc_confirm,
                        options.growchi2sigmalimit / noise, noise, options.lsm_iterations, options.background_level,
                        options.precisionlimit, options.occlusion_margin, options.pixelsigma, status, refined, chi2_geo,
                        support_k(other.noise, options))
    return status, refined, chi2_geo


def _seeds(state: PairState, others: list[PairState], options: SeedGrowOptions, levels):
    xs, ys, s, score = _search_seeds(state, options, levels)
    fit, ok = _refine_points(state, xs, ys, s, levels, options)
    if options.pixelnoise <= 0:
        sigma = residual_sigma(fit[ok, 4], int((2 * levels[0, 0] + 1) ** 2))
        if sigma is not None:  # else the images' estimate stays
            state.noise = sigma
            state.stats["noise_sigma"] = round(sigma, 3)
    keep = _fit_ok(fit, ok, options, options.seedchi2sigmalimit, state.noise)
    xs, ys, fit = xs[keep], ys[keep], fit[keep]
    if options.cross_check and others and len(xs):
        z = np.full(state.pair.shape, np.nan)
        z[ys, xs] = state.pair.depth_of_disparity(fit[:, 0])
        bad = np.zeros(len(xs), bool)
        chi2 = fit[:, 4] / state.noise ** 2
        chi2_map = np.full(z.shape, np.nan)
        chi2_map[ys, xs] = chi2
        for other in others:
            status, _, chi2_geo = _cross(state, other, z, chi2_map, levels, options)
            bad |= status[ys, xs] == kernels.INCONSISTENT
            chi2 = chi2 + chi2_geo[ys, xs]
        if options.chi2_check:
            bad |= chi2 > options.seedchi2sigmalimit
        xs, ys, fit = xs[~bad], ys[~bad], fit[~bad]
    state.stats["seeds"] = int(len(xs))
    return xs, ys, np.ascontiguousarray(fit)


def _forward_job(state: PairState, seeds) -> GrowJob:
    p = state.pair
    return GrowJob((p.ref_image, p.tgt_image, state.tgt_gy, state.ref_valid, state.tgt_valid),
                   np.ones(p.shape, np.bool_), seeds, state.noise)


def _edges(images, fit, level, levels, state: PairState, options: SeedGrowOptions, stat: str) -> np.ndarray:
    """The grown fit with its pixels by depth edges decided between the surfaces either side
    (edges.compete_at_edges; before the polish, which refits whichever surface won)."""
    if options.edge_window <= 0:
        return fit
    fit, changed = compete_at_edges(*images, fit, level, levels, options.max_disparity_step, options.edge_window // 2,
                                    options.background_level, state.noise)
    state.stats[stat] = changed
    return fit


def _finish(state: PairState, fit: np.ndarray, options: SeedGrowOptions, level: np.ndarray | None = None,
            levels: np.ndarray | None = None) -> None:
    """The polish fit of every grown pixel and the skew check: the pair's disparity, depth,
    confidence and chi-squared maps."""
    pair = state.pair
    if level is not None:
        fit = _edges((pair.ref_image, pair.tgt_image, state.ref_valid, state.tgt_valid), fit, level, levels, state,
                     options, "edge_changed")
    if options.polish_diameter > 0:
        kernels.polish_all(pair.ref_image, pair.tgt_image, state.tgt_gy, state.ref_valid, state.tgt_valid, fit,
                           options.polish_diameter // 2, 1, options.polish_iterations, options.background_level, 0.5)
    grown = np.isfinite(fit[..., 0])
    keep = grown & (skew_error(fit) <= options.maxskewerror)
    state.stats["after_skew"] = int(keep.sum())
    z = np.where(grown, pair.depth_of_disparity(np.where(grown, fit[..., 0], 1.0)), np.nan)
    state.grown_z = z.astype(np.float32)
    state.removed["skew"] = grown & ~keep
    state.disparity = np.where(keep, fit[..., 0], np.nan)
    state.ncc = np.where(keep, fit[..., 5], np.nan)
    state.z = np.where(keep, z, np.nan)
    state.confidence = np.where(keep, np.clip(fit[..., 5], 0, 1), np.nan)
    state.chi2 = np.where(keep, fit[..., 4] / state.noise ** 2, np.nan)


def _square(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` dilated by a (2 radius + 1)^2 square."""
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0


def _slopes(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of a disparity map along x and y (one-sided at its edge, 0 alone)."""
    gx, gy = np.empty(d.shape), np.empty(d.shape)
    kernels.slopes(np.ascontiguousarray(d, np.float64), gx, gy)
    return gx, gy


def _reverse_job(state: PairState, options: SeedGrowOptions, levels) -> tuple[GrowJob, np.ndarray]:
    """The disparity map of the pair matched the other way round (the target as reference, in the
    same rectified frame: target pixel (x, r) sees reference row r + map[r, x]), for the
    left-right check.

    Where the surface the reference map holds is continuous, the reverse match is the same patch
    pair seen from the other side and cannot disagree with it: there the map is the reference
    map inverted (the nearest surface where several cover a target pixel: the one the target
    sees). Within the largest patch's reach of a hole or a disparity jump of the inverted map the
    target's patches cover something else than the reference's, and the target is matched on its
    own there: best-first growth, as the reference was grown, from the inverted map's pixels
    around that band into it. Returns the growth job and the inverted map."""
    pair = state.pair
    o = options
    inv = np.full(pair.shape, np.nan)
    inv_ncc = np.full(pair.shape, np.nan)
    kernels.invert_visible(state.disparity, state.ncc, inv, inv_ncc)
    covered = np.isfinite(inv)
    edge = ~covered | jump_pixels(inv, o.max_disparity_step, missing_is_jump=True)
    reach = int((levels[:, 0] * levels[:, 1]).max())
    band = _square(edge, reach) & _square(covered, reach) & state.tgt_valid
    ys, xs = np.nonzero(covered & ~band & _square(band, 1))
    gx, gy = _slopes(inv)
    seed_fit = np.stack([-inv[ys, xs], -gx[ys, xs], -gy[ys, xs], np.ones(len(xs)), np.zeros(len(xs)),
                         inv_ncc[ys, xs]], -1)
    job = GrowJob((pair.tgt_image, pair.ref_image, state.ref_gy, state.tgt_valid, state.ref_valid), band,
                  (xs, ys, seed_fit), state.noise)
    return job, inv


def _reverse_result(state: PairState, job: GrowJob, inv: np.ndarray, grown: int, options: SeedGrowOptions,
                    levels: np.ndarray | None = None) -> np.ndarray:
    band = job.allowed
    if levels is not None:  # the reverse growth fattens as the forward one does: the same competition
        job.fit = _edges(job.images[:2] + job.images[3:], job.fit, job.level, levels, state, options,
                         "reverse_edge_changed")
    ok = band & np.isfinite(job.fit[..., 0]) & (skew_error(job.fit) <= options.maxskewerror)
    state.stats["reverse_band"] = int(band.sum())
    state.stats["reverse_grown"] = int(grown)
    return np.where(band, np.where(ok, -job.fit[..., 0], np.nan), inv)


def _left_right(state: PairState, reverse: np.ndarray, options: SeedGrowOptions) -> None:
    """Left-right check of a pair's grown map against the reverse map (``_reverse_job``): each
    point's disparity against the reverse disparity at the target pixel it matched. A larger
    reverse disparity means the target sees nearer surface there (the point is occluded from it),
    a smaller one another surface: either way the match is wrong. Points the reverse map has no
    disparity for are kept (nothing to refute them)."""
    h, w = state.pair.shape
    ys, xs = np.nonzero(np.isfinite(state.z))
    s = state.disparity[ys, xs]
    rows = np.floor(ys - s + 0.5).astype(np.int64)
    inside = (rows >= 0) & (rows < h)
    back = np.full(len(s), np.nan)
    back[inside] = reverse[rows[inside], xs[inside]]
    wrong = np.abs(s - back) > options.left_right_max_diff  # nan compares False: kept
    keep = np.ones((h, w), bool)
    keep[ys[wrong], xs[wrong]] = False
    state.removed["left-right"] = ~keep
    state.z = np.where(keep, state.z, np.nan)
    state.chi2 = np.where(keep, state.chi2, np.nan)
    state.confidence = np.where(keep, state.confidence, np.nan)
    state.stats["left_right_removed"] = int(wrong.sum())


def _final_checks(states: list[PairState], options: SeedGrowOptions, levels):
    """Cross-pair check of every grown point against the other pairs' maps (all computed before
    any is changed), then the chi-squared with the geometric term and the local median."""
    results = []
    for state in states:
        z = state.z.copy()
        chi2 = state.chi2.copy()
        before = np.isfinite(z)
        if options.cross_check:
            for other in states:
                if other is state:
                    continue
                status, refined, chi2_geo = _cross(state, other, state.z, state.chi2, levels, options)
                consistent = status == kernels.CONSISTENT
                z = np.where(status == kernels.INCONSISTENT, np.nan, np.where(consistent, refined, z))
                chi2 = chi2 + np.where(consistent, chi2_geo, 0)
                state.stats[f"consistent_with_{other.job.ref}"] = int(consistent.sum())
                state.stats[f"inconsistent_with_{other.job.ref}"] = int((status == kernels.INCONSISTENT).sum())
                state.stats[f"disputed_with_{other.job.ref}"] = int((status == kernels.DISPUTED).sum())
        state.removed["cross-pair"] = before & ~np.isfinite(z)
        if options.chi2_check:
            before = np.isfinite(z)
            z = np.where(chi2 > options.growchi2sigmalimit, np.nan, z)
            state.removed["chi-squared"] = before & ~np.isfinite(z)
        if options.median_max_diff > 0:
            before = np.isfinite(z)
            zz = np.nan_to_num(z).astype(np.float32)
            med = cv2.medianBlur(zz, 5)
            # off by the tolerance in depth and by more than the disparity floor: a far surface's
            # depth steps are metres per pixel of disparity, where a depth tolerance means nothing
            with np.errstate(divide="ignore", invalid="ignore"):
                ds = np.abs(state.pair.disparity_of_depth(zz) - state.pair.disparity_of_depth(med))
            z = np.where((med > 0) & (np.abs(zz - med) > options.median_max_diff)
                         & (ds > options.median_min_disparity), np.nan, z)
            state.removed["median"] = before & ~np.isfinite(z)
        results.append(z)
    for state, z in zip(states, results):
        state.z = z
        state.confidence = np.where(np.isfinite(z), state.confidence, np.nan)
        state.stats["points"] = int(np.isfinite(z).sum())


def _target_maps(state: PairState, options: SeedGrowOptions = SeedGrowOptions()) -> tuple[np.ndarray, np.ndarray]:
    """The target camera's rectified depth and confidence, by rasterising the reference disparities
    into the target (``kernels.invert_surface``: interpolated between neighbouring reference pixels
    of one continuous surface, also where the target sees it stretched; the nearest surface where
    several cover a pixel); the confidence is the one of the reference pixel each target pixel matched."""
    pair = state.pair
    s = pair.disparity_of_depth(state.z).astype(np.float64)
    out = np.full(pair.shape, np.nan)
    kernels.invert_surface(s, options.max_disparity_step, out)
    h, w = pair.shape
    rows, cols = np.nonzero(np.isfinite(out))
    ref_rows = np.clip(np.round(rows + out[rows, cols]).astype(np.int64), 0, h - 1)
    confidence = np.full(pair.shape, np.nan)
    confidence[rows, cols] = state.confidence[ref_rows, cols]
    return pair.depth_of_disparity(out), confidence


@dataclass
class SeedGrowResult:
    frames_done: list[str]
    frames_skipped: list[str]
    pairs: dict[str, dict]  # label -> statistics
    seconds: float
    profiles: dict[str, "FrameProfile"] = field(default_factory=dict)  # frame -> seconds of each part


def _record_path(workspace: Path, frame: str) -> Path:
    return workspace / "stereo" / KIND / f"frame_{frame}.json"


STAGES = ("rectify", "seeds", "grow", "checks", "write")


@dataclass
class GrowJob:
    """One best-first growth: reference/target images (rectified), where growth may enter, the
    seeds (x, y, fit rows) and the outputs ``fit`` (s, sx, sy, gain, chi2_raw, ncc) and ``level``."""
    images: tuple  # (A, B, Bgy, vA, vB)
    allowed: np.ndarray
    seeds: tuple  # (xs, ys, fit rows)
    noise: float
    fit: np.ndarray = None
    level: np.ndarray = None

    def __post_init__(self):
        shape = self.allowed.shape
        self.fit = np.full(shape + (6,), np.nan)
        self.level = np.zeros(shape, np.int8)


def _windows(shape: tuple[int, int], tile: int) -> list[tuple[int, int, int, int]]:
    """The tiles (x0, y0, x1, y1) of a fixed grid (the whole image when ``tile`` is 0): fixed by
    the image alone, so the result does not depend on how many cores run them."""
    h, w = shape
    t_h, t_w = (h, w) if tile <= 0 else (tile, tile)
    return [(x, y, min(x + t_w, w), min(y + t_h, h)) for y in range(0, h, t_h) for x in range(0, w, t_w)]


def _ring_seeds(job: GrowJob, window, new: np.ndarray):
    """Pixels accepted in the last round (``new``) in the one-pixel ring around ``window`` with an
    8-neighbour inside it that growth may still enter: they carry the growth across the tile border."""
    x0, y0, x1, y1 = window
    h, w = new.shape
    ex0, ey0, ex1, ey1 = max(x0 - 1, 0), max(y0 - 1, 0), min(x1 + 1, w), min(y1 + 1, h)
    ring = new[ey0:ey1, ex0:ex1].copy()
    ring[y0 - ey0:y1 - ey0, x0 - ex0:x1 - ex0] = False
    if not ring.any():
        return None
    inside = np.zeros(ring.shape, np.uint8)
    open_ = ~np.isfinite(job.fit[y0:y1, x0:x1, 0]) & job.allowed[y0:y1, x0:x1] & job.images[3][y0:y1, x0:x1]
    inside[y0 - ey0:y1 - ey0, x0 - ex0:x1 - ex0] = open_
    near = cv2.dilate(inside, np.ones((3, 3), np.uint8)) > 0
    ys, xs = np.nonzero(ring & near)
    if not len(xs):
        return None
    ys, xs = ys + ey0, xs + ex0
    return xs.astype(np.int64), ys.astype(np.int64), job.fit[ys, xs], job.level[ys, xs]


def grow_jobs(jobs: list[GrowJob], options: SeedGrowOptions, levels, cancel: CancelToken, flag) -> list[int]:
    """Best-first growth of every job, tile by tile on every core (grow_tile): first each tile from
    the seeds inside it, then, round by round, each tile from the pixels its neighbours accepted
    along its border in the round before, until no growth crosses a border. Each tile writes only
    its own pixels and reads the others' from the finished round, so the result is the same
    whatever the number of cores and the order the threads run in."""
    o = options
    windows = [_windows(job.allowed.shape, o.grow_tile) for job in jobs]

    def task(job: GrowJob, window, seeds):
        xs, ys, fit, lvl = seeds
        max_chi2 = o.growchi2sigmalimit * job.noise ** 2 if o.chi2_check else np.inf
        A, B, Bgy, vA, vB = job.images
        return kernels.grow(A, B, Bgy, vA, vB, xs, ys, np.ascontiguousarray(fit), np.ascontiguousarray(lvl, np.int8),
                            levels, o.adaptive, o.min_ncc_grow, o.grow_search, o.max_disparity_step,
                            o.min_texture * job.noise, o.background_level, o.grow_iterations, max_chi2, job.allowed,
                            *window, job.fit, job.level, flag, support_k(job.noise, o))

    work = []
    for job, wins in zip(jobs, windows):
        xs, ys, fit = job.seeds
        xs, ys = np.asarray(xs, np.int64), np.asarray(ys, np.int64)
        for win in wins:
            x0, y0, x1, y1 = win
            inside = (xs >= x0) & (xs < x1) & (ys >= y0) & (ys < y1)
            if inside.any():
                work.append((job, win, (xs[inside], ys[inside], fit[inside], np.zeros(int(inside.sum()), np.int8))))
    counts = {id(job): 0 for job in jobs}
    while work:
        # a task writes only its own window: the pixels a round accepts lie in the windows it ran
        before = [np.isfinite(job.fit[win[1]:win[3], win[0]:win[2], 0]) for job, win, _ in work]
        # the largest tasks first, for an even load across the cores
        order = sorted(range(len(work)), key=lambda k: -len(work[k][2][0]))
        work, before = [work[k] for k in order], [before[k] for k in order]
        done = _in_threads([lambda t=t: task(*t) for t in work], cancel, flag)
        new = {}
        for (job, (x0, y0, x1, y1), _), n, old in zip(work, done, before):
            counts[id(job)] += n
            if id(job) not in new:
                new[id(job)] = np.zeros(job.allowed.shape, bool)
            new[id(job)][y0:y1, x0:x1] = np.isfinite(job.fit[y0:y1, x0:x1, 0]) & ~old
        work = []
        for job, wins in zip(jobs, windows):
            if len(wins) == 1 or id(job) not in new:
                continue
            for win in wins:
                seeds = _ring_seeds(job, win, new[id(job)])
                if seeds is not None:
                    work.append((job, win, seeds))
    return [counts[id(job)] for job in jobs]


class FrameProfile(dict):
    """Wall and CPU seconds (all threads of the process) of each part of a frame: name -> [wall, cpu]."""

    def part(self, name: str):
        return _Part(self, name)


class _Part:
    def __init__(self, profile: FrameProfile, name: str):
        self.profile, self.name = profile, name

    def __enter__(self):
        self.t, self.c = time.perf_counter(), time.process_time()

    def __exit__(self, *exc):
        entry = self.profile.setdefault(self.name, [0.0, 0.0])
        entry[0] += time.perf_counter() - self.t
        entry[1] += time.process_time() - self.c


def _in_threads(tasks, cancel: CancelToken, flag: np.ndarray) -> list:
    """Run ``tasks`` (callables that release the GIL) on every core; the flag tells the kernels
    to stop when ``cancel`` fires. Each task writes only its own outputs, so the results do not
    depend on the order the threads run them in."""
    with ThreadPoolExecutor(max_workers=max(1, min(len(tasks), os.cpu_count() or 1))) as pool:
        futures = [pool.submit(task) for task in tasks]
        try:
            for f in futures:
                while True:
                    try:
                        f.result(timeout=0.2)
                        break
                    except TimeoutError:
                        if cancel.cancelled:
                            flag[0] = True
        finally:
            flag[0] = flag[0] or cancel.cancelled
    cancel.check()
    return [f.result() for f in futures]


def match_frame(views: WorkspaceViews, frame: str, options: SeedGrowOptions = SeedGrowOptions(), *,
                cancel: CancelToken | None = None, on_stage=None, profile: FrameProfile | None = None) -> list[PairState]:
    """Seed-and-grow for one frame's pairs, in memory (no files written). ``on_stage(name)`` is
    called as each of the first four STAGES begins; ``profile`` receives the seconds of each part."""
    cancel = cancel or CancelToken()
    on_stage = on_stage or (lambda name: None)
    profile = FrameProfile() if profile is None else profile
    on_stage("rectify")
    levels = patch_levels(options)
    jobs = [j for j in views.jobs() if j.frame == frame]
    with profile.part("load images"):
        for job in jobs:
            views.view(job.frame, job.ref), views.view(job.frame, job.tgt)
    with profile.part("rectify, image noise"):
        states = [_prepare(views, job, options) for job in jobs]
    flag = np.zeros(1, np.bool_)
    seeds = []
    on_stage("seeds")
    with profile.part("seeds (search, fit, cross-pair)"):
        for state in states:
            t = time.perf_counter()
            cancel.check()
            others = [s for s in states if s is not state and s.job.ref != state.job.tgt]
            seeds.append(_seeds(state, others, options, levels))
            state.stats["seed_s"] = time.perf_counter() - t

    on_stage("grow")
    t = time.perf_counter()
    with profile.part("growth"):
        jobs = [_forward_job(st, sd) for st, sd in zip(states, seeds)]
        for state, n in zip(states, grow_jobs(jobs, options, levels, cancel, flag)):
            state.stats["grown"] = n
    with profile.part("polish, skew"):
        for state, job in zip(states, jobs):
            _finish(state, job.fit, options, job.level, levels)
    for state in states:
        state.stats["grow_s"] = (time.perf_counter() - t) / len(states)
    on_stage("checks")
    t = time.perf_counter()
    if options.left_right_max_diff > 0:
        with profile.part("reverse band growth"):
            prepared = [_reverse_job(st, options, levels) for st in states]
            counts = grow_jobs([job for job, _ in prepared], options, levels, cancel, flag)
            reverse = [_reverse_result(st, job, inv, n, options, levels)
                       for st, (job, inv), n in zip(states, prepared, counts)]
        with profile.part("left-right check"):
            for state, back in zip(states, reverse):
                _left_right(state, back, options)
    with profile.part("cross-pair, chi2, median checks"):
        _final_checks(states, options, levels)
    for state in states:
        state.stats["check_s"] = (time.perf_counter() - t) / len(states)
    return states


def match_pair(ref: View, tgt: View, options: SeedGrowOptions = SeedGrowOptions(), *,
               depth_range: tuple[float, float] | None = None, cancel: CancelToken | None = None) -> PairState:
    """Seed-and-grow on one pair of loaded views (any orientation), in memory: the state holds the
    rectified reference depth ``z`` (use :func:`outputs.depth_on_pixels` for the view's grid).
    Seeds are searched over ``depth_range`` (near, far mm along the reference camera's axis, both
    views' range) unless ``options`` gives a seed volume."""
    options.validate()
    return match_frame(PairViews(ref, tgt, depth_range), PairViews.FRAME, options, cancel=cancel)[0]


def write_frame(workspace: Path, states: list[PairState], options: SeedGrowOptions = SeedGrowOptions()) -> None:
    """Both cameras' maps and the PLY of every pair; the cameras in parallel threads (each writes
    its own files; the compiled kernels run first, on the calling thread)."""
    tasks = []
    for state in states:
        pair = state.pair
        z_tgt, conf_tgt = _target_maps(state, options)
        for view, R, z, conf in ((pair.ref, pair.R_ref, state.z, state.confidence), (pair.tgt, pair.R_tgt, z_tgt, conf_tgt)):
            normal = rect_normals(pair.K, z)
            tasks.append(lambda view=view, R=R, K=pair.K, z=z, conf=conf, normal=normal:
                         write_camera_maps(workspace, view, *camera_maps(view, R, K, z, conf, normal)))
        tasks.append(lambda state=state: write_pair_ply(
            workspace / "stereo" / KIND / f"{state.job.frame}_{state.job.ref}_{state.job.tgt}.ply", state.pair, state.z,
            state.confidence))
    with ThreadPoolExecutor(max_workers=max(1, min(len(tasks), os.cpu_count() or 1))) as pool:
        for f in [pool.submit(task) for task in tasks]:
            f.result()


def seed_grow(workspace: str | Path, options: SeedGrowOptions = SeedGrowOptions(), *, frames: list[str] | None = None,
              force: bool = False, progress: Progress | None = None,
              cancel: CancelToken | None = None) -> SeedGrowResult:
    """Depth, normal and confidence maps (``stereo/{depth,normal,confidence}_maps/<image>.seedgrow.bin``)
    for both cameras of every stereo pair, and one PLY per pair (``stereo/seedgrow/``).

    A frame whose maps exist and were made with the same options is skipped unless ``force``.
    """
    options.validate()
    t0 = time.perf_counter()
    workspace = Path(workspace)
    views = WorkspaceViews(workspace, options.max_image_size)
    if not views.jobs():
        raise WorkspaceError("the workspace has no stereo pair with images", file=workspace / "workspace.json",
                             field="pairs")
    all_frames = sorted({j.frame for j in views.jobs()})
    unknown = [f for f in frames or [] if f not in all_frames]
    if unknown:
        raise WorkspaceError(f"no such frame {unknown[0]!r} (frames: {', '.join(all_frames)})", field="frames")
    todo = frames or all_frames
    done, skipped, stats, profiles = [], [], {}, {}
    record = options.to_dict()
    steps = Steps(progress, "seed-and-grow", len(todo) * len(STAGES), "stage")

    for frame in todo:
        def on_stage(name: str) -> None:  # a stage counts once it has begun (as the matcher's STAGES say)
            steps.advance(item=f"frame {frame}: {name}")

        rec_path = _record_path(workspace, frame)
        names = [views.image_name(frame, c) for j in views.jobs() if j.frame == frame for c in (j.ref, j.tgt)]
        if not force and rec_path.is_file() and json.loads(rec_path.read_text()).get("options") == record \
                and all(map_path(workspace, n, KIND).is_file() for n in names):
            skipped.append(frame)
            steps.advance(len(STAGES))
            continue
        profile = FrameProfile()
        states = match_frame(views, frame, options, cancel=cancel, on_stage=on_stage, profile=profile)
        on_stage("write")
        with profile.part("outputs (maps, PLY)"):
            write_frame(workspace, states, options)
        profiles[frame] = profile
        frame_stats = {s.job.label: s.stats for s in states}
        stats.update(frame_stats)
        # the record goes last: a frame without it is redone
        atomic.write_text(rec_path, json.dumps({"options": record, "pairs": frame_stats}, indent=2))
        done.append(frame)
    return SeedGrowResult(done, skipped, stats, time.perf_counter() - t0, profiles)
