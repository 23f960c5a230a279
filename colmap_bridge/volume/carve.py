"""Space carving: the photo hull inside the visual hull (Kutulakos and Seitz's multi-sweep algorithm).

Start from the visual hull as voxels and remove every surface voxel whose colour is not the same
in the cameras that see it; what remains, once no sweep removes anything, is the largest shape
consistent with the photographs. Visibility comes from the sweep order: a plane of voxels moves
along +x, -x, +y, -y, +z, -z, and for each plane only the cameras behind it (on the side the
sweep came from) are asked. Whatever can hide a voxel from such a camera lies between the camera
and the plane, so it was visited first; each kept surface voxel marks the pixels it covers in
those cameras, and later voxels are judged only on pixels nobody marked. Passes repeat until one
removes (almost) nothing.

Consistency is the adaptive test of Slabaugh et al., at two scales; a voxel goes when either
fails. At the voxel's own footprint the spread of the per-camera mean colours must stay below
``threshold`` plus ``kappa`` times the spread inside each camera's footprint (a voxel on a
textured surface, up to half a voxel off it, sees different texture in each camera in proportion
to the texture's local contrast); the default threshold is three times the images' noise,
measured on the subject (Immerkaer's estimator, made robust with a median), and at least 2 % of
full scale. That test cannot see smooth shading: on a matte surface of uniform colour under lamps
fixed in the world a voxel d mm off the surface sees points whose shading differs by a few grey
levels per millimetre, under one pixel's noise and the 2 %. So, when asked (``patch_px`` above
0.5), the same test runs again over a square patch of at least ``patch_px`` pixels either side: its mean's noise is the pixel's over
the square root of its pixel count, and the spread allowed is ``noise_sigmas`` deviations of that
(from the measured noise, not an absolute) plus ``kappa`` times the patches' inner spread (which
keeps texture and contours, where the patch means differ anyway, to the first test).
Where the shading does not vary at all (saturated or flat-lit regions) no test can tell a voxel
off the surface from one on it: the photo hull stays where the visual hull put it.

Carving needs cameras that record the same radiance (the same illumination and response): give
it one such group, such as the stereo cameras of a face rig.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from . import marching
from .cameras import PinholeCamera, pixel_footprint_mm, stack
from .hull import VisualHull

# a sweep along an axis asks a camera about a voxel when the ray between them runs along that
# axis at least this much relative to the other axes (0.7: within about 55 degrees of the axis;
# cameras near 45 degrees serve two sweeps). Rays that run more along the plane than across it
# would need voxels of one plane to hide one another, which the sweep does not track.
DOMINANCE = 0.7
# the least colour spread always allowed (of full scale): real cameras differ by more than their
# noise (quantisation, response, small calibration errors); below this, carving on the dino ring
# ran away into the object (bench_volume). Kutulakos and Seitz used 6 % on their photographs.
MIN_THRESHOLD = 0.02


@dataclass(frozen=True, kw_only=True)
class CarveOptions:
    voxel_mm: float | None = None  # None: 1.5 pixel footprints at the hull's centre
    threshold: float | None = None  # colour spread (0..1 of full scale) always allowed; None: 3x the noise, >= 2 %
    kappa: float = 1.0  # how much of the footprints' own spread is allowed on top (see bench_volume)
    min_views: int = 2  # a voxel is judged only when at least this many cameras see it
    max_passes: int = 6
    converged_fraction: float = 1e-4  # stop when a pass removes fewer than this share of the voxels
    footprint_scale: float = 1.2  # footprint half-size over half the voxel's projected size
    # the second test's patch: least half-size (pixels; 0.5, the default, turns the test off). 2.5
    # (5 x 5): the mean's noise a fifth of a pixel's. Off by default: it assumes the cameras record
    # the same radiance to within their noise; on the dino's photographs (0.5 mm voxels) it ran
    # away into the object (foreground covered 53 % against 87 %), so it is for captures whose
    # cameras are radiometrically matched (bench_volume's textureless variant)
    patch_px: float = 0.5
    noise_sigmas: float = 3.0  # patch test: deviations of the patch means' noise allowed
    patch_threshold: float = 0.0  # patch test: spread always allowed on top (0..1 of full scale)

    def validate(self) -> None:
        if self.voxel_mm is not None and not self.voxel_mm > 0:
            raise ValueError(f"carve voxel_mm must be > 0, got {self.voxel_mm}")
        if self.threshold is not None and not self.threshold > 0:
            raise ValueError(f"carve threshold must be > 0, got {self.threshold}")
        if self.kappa < 0 or self.min_views < 2 or self.max_passes < 1 or self.footprint_scale <= 0:
            raise ValueError("carve options: kappa >= 0, min_views >= 2, max_passes >= 1, footprint_scale > 0")
        if self.patch_px < 0.5 or self.noise_sigmas < 0 or self.patch_threshold < 0:
            raise ValueError("carve options: patch_px >= 0.5, noise_sigmas >= 0, patch_threshold >= 0")


@dataclass
class CarveResult:
    occupancy: np.ndarray  # (nx, ny, nz) bool
    origin: np.ndarray  # centre of voxel (0, 0, 0), mm
    voxel_mm: float
    threshold: float
    passes: list  # voxels removed per pass
    seconds: float
    noise: float = 0.0  # the images' noise (deviation, 0..1 of full scale) the rule was derived from

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed mesh of the carved volume, smoothed by half a voxel (marching tetrahedra over the
        occupancy blurred with a [1 2 1] kernel on each axis, at level 1/2)."""
        return _smooth_mesh(self.occupancy, self.origin, self.voxel_mm)

    def surface_voxels(self) -> np.ndarray:
        """(N, 3) centres (mm) of occupied voxels with an empty face neighbour."""
        occ = np.pad(self.occupancy, 1)
        core = occ[1:-1, 1:-1, 1:-1]
        open_ = np.zeros_like(core)
        for axis in range(3):
            for s in (-1, 1):
                open_ |= ~np.roll(occ, s, axis=axis)[1:-1, 1:-1, 1:-1]
        idx = np.argwhere(core & open_)
        return self.origin + idx * self.voxel_mm


def noise_level(image: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Standard deviation of the image's noise (same units as the image), measured where the
    subject is flattest: the median absolute response to Immerkaer's mask (which cancels planar
    shading) over the tenth of ``mask``'s pixels with the weakest gradient, so that texture is
    not taken for noise."""
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 3:
        img = img.mean(axis=2)
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    resp = np.abs(cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT))
    grad = np.hypot(cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3))
    grad = cv2.blur(grad, (5, 5))
    m = np.ones(img.shape, bool) if mask is None else cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    m[:2], m[-2:], m[:, :2], m[:, -2:] = False, False, False, False
    if m.sum() < 100:
        m = np.ones(img.shape, bool)
    g = grad[m]
    flat = g <= np.percentile(g, 10)
    # white noise of deviation s gives a response of deviation 6 s; median |x| = 0.6745 deviations
    return float(np.median(resp[m][flat]) / (6.0 * 0.6745))


def _as_float_channels(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    scale = float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else 1.0
    f = img.astype(np.float32) / scale
    return f[None] if f.ndim == 2 else np.moveaxis(f, 2, 0)


@njit(cache=True)
def _voxel_index(axis, p, q, r):
    # prange indices may be unsigned: mixed with signed ones they would unify to float
    p, q, r = np.int64(p), np.int64(q), np.int64(r)
    if axis == 0:
        return p, q, r
    if axis == 1:
        return r, p, q
    return q, r, p


@njit(cache=True)
def _occupied(occ, i, j, k):
    if i < 0 or j < 0 or k < 0 or i >= occ.shape[0] or j >= occ.shape[1] or k >= occ.shape[2]:
        return False
    return occ[i, j, k] != 0


@njit(cache=True)
def _surface(occ, i, j, k):
    return (not _occupied(occ, i - 1, j, k) or not _occupied(occ, i + 1, j, k) or not _occupied(occ, i, j - 1, k)
            or not _occupied(occ, i, j + 1, k) or not _occupied(occ, i, j, k - 1) or not _occupied(occ, i, j, k + 1))


@njit(cache=True)
def _near_surface(occ, i, j, k):
    """An empty voxel among the 26 neighbours: a ray can reach this voxel through an edge or corner."""
    for di in range(-1, 2):
        for dj in range(-1, 2):
            for dk in range(-1, 2):
                if not _occupied(occ, i + di, j + dj, k + dk):
                    return True
    return False


@njit(cache=True)
def _dominant(c, x, y, z, centres, axis, direction, slack):
    """Camera c looks at (x, y, z) along the sweep: its ray runs forwards along ``axis`` and at
    least as much along it as along either other axis (times ``slack``). Then voxels of one plane
    cannot hide one another from it, and every camera-voxel pair belongs to exactly one sweep."""
    d0 = x - centres[c, 0]
    d1 = y - centres[c, 1]
    d2 = z - centres[c, 2]
    da = d0 if axis == 0 else (d1 if axis == 1 else d2)
    if direction * da <= 0:
        return False
    m = max(abs(d0), abs(d1), abs(d2))
    return abs(da) >= slack * m


@njit(cache=True)
def _footprint(c, x, y, z, R, t, intr, size, half_mm, scale, least_px):
    """(ok, u0, u1, v0, v1): the square a voxel centred at (x, y, z) covers in camera c's image
    (pixel coordinates, COLMAP's convention; at least ``least_px`` either side), clipped to the image."""
    xc = R[c, 0, 0] * x + R[c, 0, 1] * y + R[c, 0, 2] * z + t[c, 0]
    yc = R[c, 1, 0] * x + R[c, 1, 1] * y + R[c, 1, 2] * z + t[c, 1]
    zc = R[c, 2, 0] * x + R[c, 2, 1] * y + R[c, 2, 2] * z + t[c, 2]
    if zc <= 1e-9:
        return False, 0.0, 0.0, 0.0, 0.0
    fx, fy, cx, cy, sk = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4]
    u = (fx * xc + sk * yc) / zc + cx
    v = fy * yc / zc + cy
    w, h = size[c, 0], size[c, 1]
    if u < 0.0 or v < 0.0 or u >= w or v >= h:
        return False, 0.0, 0.0, 0.0, 0.0
    hs = max(scale * half_mm * max(fx, fy) / zc, least_px)
    return True, max(u - hs, 0.0), min(u + hs, float(w)), max(v - hs, 0.0), min(v + hs, float(h))


@njit(cache=True)
def _overlap(i, a, b):
    """Length of pixel i's span [i, i + 1) inside [a, b]."""
    return max(min(b, i + 1.0) - max(a, float(i)), 0.0)


@njit(cache=True)
def _inconsistent(x, y, z, axis, direction, centres, active, n_active, R, t, intr, size, images, marks, half_mm, scale,
                  thr, kappa, min_views, sigma, z_noise, patch_px):
    """Photo-consistency of one voxel: box-filtered colour of each camera's patch (the voxel's
    footprint, at least ``patch_px`` pixels either side of its centre) over the pixels nobody has
    marked yet; a camera sees the voxel when at least half its patch is free. The spread allowed is
    ``thr`` plus ``z_noise`` deviations of the patch means' own noise (``sigma`` per pixel, shrunk
    by the patch's pixel count) plus ``kappa`` times the spread inside the patches."""
    nch = images.shape[1]
    n_vis = 0
    m0 = m1 = m2 = q0 = q1 = q2 = 0.0  # sums of per-camera means and of their squares
    within = 0.0
    noise2 = 0.0  # sum over cameras of the patch mean's noise variance over sigma^2
    for a in range(n_active):
        c = active[a]
        if not _dominant(c, x, y, z, centres, axis, direction, DOMINANCE):
            continue
        ok, u0, u1, v0, v1 = _footprint(c, x, y, z, R, t, intr, size, half_mm, scale, patch_px)
        if not ok:
            continue
        wsum = 0.0
        free = 0.0
        w2sum = 0.0
        s0 = s1 = s2 = w0 = w1 = w2 = 0.0
        for row in range(int(v0), min(int(math.ceil(v1)), size[c, 1])):
            wr = _overlap(row, v0, v1)
            for col in range(int(u0), min(int(math.ceil(u1)), size[c, 0])):
                wt = wr * _overlap(col, u0, u1)
                wsum += wt
                if marks[c, row, col] != 0 or wt <= 0.0:
                    continue
                free += wt
                w2sum += wt * wt
                val = images[c, 0, row, col]
                s0 += wt * val
                w0 += wt * val * val
                if nch == 3:
                    val = images[c, 1, row, col]
                    s1 += wt * val
                    w1 += wt * val * val
                    val = images[c, 2, row, col]
                    s2 += wt * val
                    w2 += wt * val * val
        if free < 0.5 * wsum or free <= 0.0:
            continue
        n_vis += 1
        s0 /= free
        s1 /= free
        s2 /= free
        m0 += s0
        m1 += s1
        m2 += s2
        q0 += s0 * s0
        q1 += s1 * s1
        q2 += s2 * s2
        noise2 += w2sum / (free * free)
        # the whole patch's spread, not scaled down to the voxel's footprint: scaled, a patch that
        # reaches over an occluding contour (a step, not a ramp) carved a shaded sphere away entirely
        within += (max(w0 / free - s0 * s0, 0.0) + max(w1 / free - s1 * s1, 0.0) + max(w2 / free - s2 * s2, 0.0)) / nch
    if n_vis < min_views:
        return False
    m0 /= n_vis
    m1 /= n_vis
    m2 /= n_vis
    between = (max(q0 / n_vis - m0 * m0, 0.0) + max(q1 / n_vis - m1 * m1, 0.0) + max(q2 / n_vis - m2 * m2, 0.0)) / nch
    # the spread of n_vis noisy means, each of variance sigma^2 noise2_c, has an expected square of
    # (n_vis - 1) / n_vis times their mean variance
    noise = sigma * math.sqrt(noise2 / n_vis * (n_vis - 1) / n_vis)
    return math.sqrt(between) > thr + z_noise * noise + kappa * math.sqrt(within / n_vis)


@njit(cache=True)
def _voxel_inconsistent(x, y, z, h, axis, direction, centres, active, n_active, R, t, intr, size, images, marks, scale,
                        rule, min_views):
    """Inconsistent at the voxel's own footprint (texture) or over the wider patch (shading: its mean
    has less noise). ``rule``: (footprint threshold, kappa, noise sigma, patch threshold, patch noise
    deviations, patch half-size px)."""
    if _inconsistent(x, y, z, axis, direction, centres, active, n_active, R, t, intr, size, images, marks, 0.5 * h,
                     scale, rule[0], rule[1], min_views, rule[2], 0.0, 0.5):
        return True
    return rule[5] > 0.5 and _inconsistent(x, y, z, axis, direction, centres, active, n_active, R, t, intr, size, images,
                                           marks, 0.5 * h, scale, rule[3], rule[1], min_views, rule[2], rule[4], rule[5])


@njit(cache=True)
def _test_plane(occ, origin, h, axis, direction, p, centres, active, n_active, R, t, intr, size, images, marks, scale,
                rule, min_views, flags):
    nq, nr = flags.shape
    for q in range(nq):
        for r in range(nr):
            flags[q, r] = 0
            i, j, k = _voxel_index(axis, p, q, r)
            if occ[i, j, k] == 0 or not _surface(occ, i, j, k):
                continue
            if _voxel_inconsistent(origin[0] + i * h, origin[1] + j * h, origin[2] + k * h, h, axis, direction, centres,
                                   active, n_active, R, t, intr, size, images, marks, scale, rule, min_views):
                flags[q, r] = 1


@njit(cache=True)
def _mark_plane(occ, origin, h, axis, direction, p, centres, active, n_active, R, t, intr, size, marks, scale, nq, nr):
    for q in range(nq):
        for r in range(nr):
            i, j, k = _voxel_index(axis, p, q, r)
            if occ[i, j, k] == 0 or not _near_surface(occ, i, j, k):
                continue
            x, y, z = origin[0] + i * h, origin[1] + j * h, origin[2] + k * h
            for a in range(n_active):
                c = active[a]
                if not _dominant(c, x, y, z, centres, axis, direction, 0.9 * DOMINANCE):
                    continue
                ok, u0, u1, v0, v1 = _footprint(c, x, y, z, R, t, intr, size, 0.5 * h, scale, 0.5)
                if ok:
                    # pixels whose centre the voxel covers: marking every pixel it touches would
                    # grow each occluder by a pixel and close off concavities
                    for row in range(int(math.ceil(v0 - 0.5)), min(int(math.floor(v1 - 0.5)) + 1, size[c, 1])):
                        for col in range(int(math.ceil(u0 - 0.5)), min(int(math.floor(u1 - 0.5)) + 1, size[c, 0])):
                            marks[c, row, col] = 1


@njit(cache=True)
def _sweep(occ, origin, h, axis, direction, R, t, intr, size, centres, images, marks, scale, rule, min_views):
    """One plane sweep along ``axis`` (``direction`` +1 or -1); returns the number of voxels removed."""
    n = occ.shape
    nq, nr = n[(axis + 1) % 3], n[(axis + 2) % 3]
    n_planes = n[axis]
    cams = R.shape[0]
    active = np.empty(cams, np.int64)
    flags = np.zeros((nq, nr), np.uint8)
    removed = 0
    marks[:] = 0
    for step in range(n_planes):
        p = step if direction > 0 else n_planes - 1 - step
        xp = origin[axis] + p * h
        n_active = 0
        for c in range(cams):
            if direction * (centres[c, axis] - xp) < -0.5 * h:
                active[n_active] = c
                n_active += 1
        if n_active == 0:
            continue
        while n_active >= min_views:
            _test_plane(occ, origin, h, axis, direction, p, centres, active, n_active, R, t, intr, size, images, marks,
                        scale, rule, min_views, flags)
            count = 0
            for q in range(nq):
                for r in range(nr):
                    if flags[q, r]:
                        i, j, k = _voxel_index(axis, p, q, r)
                        occ[i, j, k] = 0
                        count += 1
            removed += count
            if count == 0:
                break
        # the plane's remaining surface hides what lies beyond it from the active cameras
        _mark_plane(occ, origin, h, axis, direction, p, centres, active, n_active, R, t, intr, size, marks, scale, nq, nr)
    return removed


def space_carve(cameras: list[PinholeCamera], images: list[np.ndarray], hull: VisualHull,
                options: CarveOptions = CarveOptions(), *, silhouettes: list[np.ndarray | None] | None = None,
                progress=None, cancel=None) -> CarveResult:
    """Carve ``hull`` (as voxels) down to the photo hull of ``images`` seen by ``cameras``.

    ``images``: (H, W) or (H, W, 3), integer or float 0..1, the same undistorted images the
    cameras describe. ``silhouettes`` (optional) restrict the noise estimate to the subject.
    ``progress(done, total)`` is called after each sweep; ``cancel()`` returning True stops.
    """
    options.validate()
    if len(cameras) != len(images):
        raise ValueError(f"{len(cameras)} cameras but {len(images)} images")
    start = time.perf_counter()
    chans = [_as_float_channels(im) for im in images]
    nch = {c.shape[0] for c in chans}
    if len(nch) != 1 or nch.pop() not in (1, 3):
        raise ValueError("carving needs images with the same number of channels, 1 or 3")
    for cam, im in zip(cameras, chans):
        if im.shape[1:] != (cam.height, cam.width):
            raise ValueError(f"camera {cam.name!r}: image is {im.shape[2]}x{im.shape[1]}, camera {cam.width}x{cam.height}")
    lo, hi = hull.bounds()
    h = options.voxel_mm or 1.5 * pixel_footprint_mm(cameras, 0.5 * (lo + hi))
    occ, origin = hull.occupancy(h)
    occ = np.ascontiguousarray(occ.astype(np.uint8))
    sils = silhouettes or [None] * len(chans)
    sigma = float(np.median([noise_level(np.moveaxis(c, 0, -1), s) for c, s in zip(chans, sils)]))
    if options.threshold is not None:
        thr = float(options.threshold)
    else:
        thr = max(3.0 * sigma, MIN_THRESHOLD)
    rule = np.array([thr, options.kappa, sigma, options.patch_threshold, options.noise_sigmas, options.patch_px],
                    np.float64)
    a = stack(cameras)
    hmax = max(c.height for c in cameras)
    wmax = max(c.width for c in cameras)
    imgs = np.zeros((len(chans), chans[0].shape[0], hmax, wmax), np.float32)
    for i, c in enumerate(chans):
        imgs[i, :, :c.shape[1], :c.shape[2]] = c
    marks = np.zeros((len(chans), hmax, wmax), np.uint8)
    total0 = int(occ.sum())
    passes = []
    sweeps = [(ax, d) for ax in range(3) for d in (1, -1)]
    for p in range(options.max_passes):
        removed = 0
        for s, (axis, direction) in enumerate(sweeps):
            if cancel is not None and cancel():
                raise KeyboardInterrupt
            removed += _sweep(occ, origin, h, axis, direction, a.R, a.t, a.intrinsics, a.size, a.centres, imgs, marks,
                              options.footprint_scale, rule, options.min_views)
            if progress is not None:
                progress(p * len(sweeps) + s + 1, options.max_passes * len(sweeps))
        passes.append(removed)
        if removed <= options.converged_fraction * total0:
            break
    return CarveResult(occ.astype(bool), origin, h, thr, passes, time.perf_counter() - start, noise=sigma)


def _smooth_mesh(occ: np.ndarray, origin: np.ndarray, h: float, slab: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Marching tetrahedra over the blurred occupancy, slab by slab along x (nodes at voxel centres)."""
    occ = np.pad(occ, 2)  # empty border: the mesh closes
    origin = np.asarray(origin) - 2 * h
    nx, ny, nz = occ.shape
    cells_all, vals_all, keys_all = [], [], []
    for x0 in range(0, nx - 1, slab):
        x1 = min(x0 + slab, nx - 1)  # cells x0..x1-1 use nodes x0..x1
        lo, hi = max(x0 - 1, 0), min(x1 + 2, nx)
        s = occ[lo:hi].astype(np.float32)
        for axis in range(3):
            pad = [(0, 0)] * 3
            pad[axis] = (1, 1)
            p = np.pad(s, pad)
            sl = [slice(None)] * 3
            a = list(sl); a[axis] = slice(0, -2)
            b = list(sl); b[axis] = slice(1, -1)
            c = list(sl); c[axis] = slice(2, None)
            s = 0.25 * p[tuple(a)] + 0.5 * p[tuple(b)] + 0.25 * p[tuple(c)]
        nodes = s[x0 - lo:x0 - lo + (x1 - x0) + 1]  # node planes x0..x1
        inside = nodes > 0.5
        mixed = np.zeros((x1 - x0, ny - 1, nz - 1), bool)
        base = inside[:-1, :-1, :-1]
        for ox, oy, oz in marching._OFFSETS[1:]:
            mixed |= inside[ox:x1 - x0 + ox, oy:ny - 1 + oy, oz:nz - 1 + oz] != base
        cells = np.argwhere(mixed)
        corner = cells[:, None, :] + marching._OFFSETS[None]
        vals_all.append(nodes[corner[..., 0], corner[..., 1], corner[..., 2]])
        corner[..., 0] += x0
        keys_all.append((corner[..., 0] * ny + corner[..., 1]) * nz + corner[..., 2])
        cells[:, 0] += x0
        cells_all.append(cells)
    cells = np.concatenate(cells_all)
    return marching.march_cells(origin + cells * h, h, np.concatenate(vals_all), np.concatenate(keys_all), iso=0.5)
