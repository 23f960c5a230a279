"""The visual hull: the volume every camera's silhouette allows (volume intersection).

The hull is kept as a field rather than a voxel set: ``field(X)`` is, in millimetres, how far a
point lies inside the hull (negative outside). Each camera contributes the signed distance of
the point's projection to its silhouette's outline (pixels, from a Euclidean distance
transform) turned into millimetres at the point's depth; the hull's field is the smallest of
them, further limited by the working box and by how many cameras have the point in their frame.
A camera whose silhouette stays inside its frame saw the whole subject, so beyond its frame
is background too; a camera whose silhouette is cut by the image border only speaks for what
it sees: beyond its frame (or behind it) it constrains nothing, and the subject keeps what lies
there. Millimetres are taken perpendicular to the ray and with the larger focal length,
so the field never overstates a distance: ``field(X) >= -d`` for a point ``d`` mm outside.

A voxel grid refined near the surface (an octree built coarse to fine) finds the cells the
surface passes through; marching tetrahedra over them gives a watertight mesh (``hull.ply``).
Queries (is a fused point inside, within a tolerance? what depth range may a pixel's ray hold?)
use the field or that mesh directly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit, prange

from . import marching
from .cameras import CameraArrays, PinholeCamera, pixel_footprint_mm, stack
from .raster import depth_range_maps
from .silhouettes import touches_border

OFFSETS = marching._OFFSETS
# a cell is decided inside or outside from its centre only when the field there clears its
# half-diagonal by this factor (the field's slope is at most about 1; this covers the rest)
SAFETY = 1.5


@dataclass(frozen=True, kw_only=True)
class HullOptions:
    voxel_mm: float | None = None  # finest cell; None: four pixel footprints at the working box's centre
    min_views: int = 2  # a point must be in the frame of at least this many cameras
    tolerance_mm: float | None = None  # the largest dilation asked of the hull; None: two voxels

    def validate(self) -> None:
        if self.voxel_mm is not None and not self.voxel_mm > 0:
            raise ValueError(f"hull voxel_mm must be > 0, got {self.voxel_mm}")
        if self.min_views < 1:
            raise ValueError(f"hull min_views must be >= 1, got {self.min_views}")
        if self.tolerance_mm is not None and self.tolerance_mm < 0:
            raise ValueError(f"hull tolerance_mm must be >= 0, got {self.tolerance_mm}")


def signed_distance_image(silhouette: np.ndarray | None, shape: tuple[int, int], open_border: bool) -> np.ndarray:
    """(H + 2, W + 2) float32: pixels from each pixel centre to the outline, positive inside.

    The image is padded by one pixel: of foreground where the border is open (the subject runs
    off the image and nothing is known beyond it: a background pixel next to the border then sits
    half a pixel out), of background where it is closed.
    """
    h, w = shape
    if silhouette is None:
        return np.full((h + 2, w + 2), np.float32(1e9))
    pad = np.pad(np.asarray(silhouette, dtype=bool), 1, constant_values=open_border).astype(np.uint8)
    inside = cv2.distanceTransform(pad, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    outside = cv2.distanceTransform(1 - pad, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(pad > 0, inside - 0.5, 0.5 - outside).astype(np.float32)


@njit(cache=True, parallel=True)
def _field(points, R, t, intr, size, sdf, has_sil, open_border, min_views, lo, hi, out):
    n = points.shape[0]
    cams = R.shape[0]
    chunk = 1024
    for ch in prange((n + chunk - 1) // chunk):
        e = np.empty(max(cams, 1))
        for p in range(ch * chunk, min(n, (ch + 1) * chunk)):
            x, y, z = points[p, 0], points[p, 1], points[p, 2]
            val = min(x - lo[0], hi[0] - x, y - lo[1], hi[1] - y, z - lo[2], hi[2] - z)
            for c in range(cams):
                xc = R[c, 0, 0] * x + R[c, 0, 1] * y + R[c, 0, 2] * z + t[c, 0]
                yc = R[c, 1, 0] * x + R[c, 1, 1] * y + R[c, 1, 2] * z + t[c, 1]
                zc = R[c, 2, 0] * x + R[c, 2, 1] * y + R[c, 2, 2] * z + t[c, 2]
                if zc <= 1e-9:
                    e[c] = -1e30
                    if has_sil[c] and not open_border[c]:
                        val = -1e30
                    continue
                fx, fy, cx, cy, sk = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3], intr[c, 4]
                u = (fx * xc + sk * yc) / zc + cx
                v = fy * yc / zc + cy
                # px -> mm at this depth, perpendicular to the ray, never too long
                scale = zc * zc / (math.sqrt(xc * xc + yc * yc + zc * zc) * max(fx, fy))
                w, h = size[c, 0], size[c, 1]
                e[c] = min(u, w - u, v, h - v) * scale
                if has_sil[c]:
                    # padded pixel i has its centre at u = i - 0.5; beyond the padding the value
                    # goes on with the distance from it (up if the border is open, down if not),
                    # so the field stays continuous
                    qc = min(max(u + 0.5, 0.0), w + 1.0)
                    qr = min(max(v + 0.5, 0.0), h + 1.0)
                    over = math.sqrt((u + 0.5 - qc) ** 2 + (v + 0.5 - qr) ** 2)
                    c0 = min(int(qc), w)
                    r0 = min(int(qr), h)
                    fc = qc - c0
                    fr = qr - r0
                    s = ((sdf[c, r0, c0] * (1 - fc) + sdf[c, r0, c0 + 1] * fc) * (1 - fr)
                         + (sdf[c, r0 + 1, c0] * (1 - fc) + sdf[c, r0 + 1, c0 + 1] * fc) * fr)
                    val = min(val, (s + over if open_border[c] else s - over) * scale)
            if min_views > cams:
                val = min(val, -1e30)
            else:
                # the min_views-th largest frame distance: >= 0 iff that many cameras have the point in frame
                for r in range(min_views):
                    best = r
                    for q in range(r + 1, cams):
                        if e[q] > e[best]:
                            best = q
                    e[r], e[best] = e[best], e[r]
                val = min(val, e[min_views - 1])
            out[p] = val


@dataclass(frozen=True)
class _Octree:
    origin: np.ndarray  # corner of cell (0, 0, 0), mm
    h: float  # finest cell size
    dims: np.ndarray  # finest cells per axis
    inside: list  # (level, (K, 3) cells at that level) decided inside
    boundary: np.ndarray  # (M, 3) finest cells near the surface
    boundary_centre: np.ndarray  # (M,) field at their centres


def _refine(field, origin: np.ndarray, h: float, extent: np.ndarray, band: float) -> _Octree:
    """Cells of a grid of size ``h`` over ``extent`` (mm), decided coarse to fine: a cell whose
    centre lies clearly inside or clearly outside (beyond ``band`` more) is not split."""
    n = np.maximum(np.ceil(extent / h).astype(np.int64), 1)
    levels = max(0, int(math.ceil(math.log2(max(n.max() / 16.0, 1.0)))))
    coarse = -(-n // (1 << levels))
    dims = coarse * (1 << levels)
    cells = np.argwhere(np.ones(tuple(coarse), bool)).astype(np.int64)
    inside = []
    for level in range(levels, -1, -1):
        size = h * (1 << level)
        f = field(origin + (cells + 0.5) * size) if len(cells) else np.zeros(0)
        r = SAFETY * 0.5 * math.sqrt(3.0) * size
        is_in = f > r
        is_bd = ~is_in & (f >= -(r + band))
        inside.append((level, cells[is_in]))
        if level == 0:
            return _Octree(origin, h, dims, inside, cells[is_bd], f[is_bd])
        cells = (cells[is_bd][:, None, :] * 2 + OFFSETS[None]).reshape(-1, 3)
    raise AssertionError("unreachable")


class VisualHull:
    """The visual hull of calibrated silhouettes. Build it with :func:`visual_hull`."""

    def __init__(self, cameras: list[PinholeCamera], silhouettes: list[np.ndarray | None], lo, hi,
                 options: HullOptions):
        options.validate()
        if len(cameras) != len(silhouettes):
            raise ValueError(f"{len(cameras)} cameras but {len(silhouettes)} silhouettes")
        for cam, sil in zip(cameras, silhouettes):
            if sil is not None and np.shape(sil) != (cam.height, cam.width):
                raise ValueError(f"camera {cam.name!r}: silhouette is {np.shape(sil)}, image is "
                                 f"{(cam.height, cam.width)}")
        self.cameras = list(cameras)
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        if self.lo.shape != (3,) or self.hi.shape != (3,) or np.any(self.hi <= self.lo):
            raise ValueError(f"working box {self.lo} .. {self.hi} is empty")
        self.options = options
        self.voxel_mm = options.voxel_mm or 4.0 * pixel_footprint_mm(cameras, 0.5 * (self.lo + self.hi))
        self.tolerance_mm = options.tolerance_mm if options.tolerance_mm is not None else 2.0 * self.voxel_mm
        self.border_cut = [sil is not None and touches_border(sil) for sil in silhouettes]
        self.has_silhouette = np.array([s is not None for s in silhouettes], dtype=np.bool_)
        self._open = np.array(self.border_cut, dtype=np.bool_)
        self._arrays: CameraArrays = stack(self.cameras)
        hmax = max(c.height for c in cameras) + 2
        wmax = max(c.width for c in cameras) + 2
        self._sdf = np.zeros((len(cameras), hmax, wmax), np.float32)
        for i, (cam, sil) in enumerate(zip(cameras, silhouettes)):
            self._sdf[i, :cam.height + 2, :cam.width + 2] = signed_distance_image(sil, (cam.height, cam.width),
                                                                               bool(self._open[i]))
        h = self.voxel_mm
        # margin: the largest dilation plus two cells, so the outermost nodes lie outside even the
        # dilated hull where it reaches the working box (else its mesh is open on the grid's face)
        margin = self.tolerance_mm + 2.0 * h
        self._origin = self.lo - margin
        self._octree = _refine(self.field, self._origin, h, self.hi - self.lo + 2.0 * margin, self.tolerance_mm)
        self._cells, self._node_keys, self._node_vals = self._closed_cells((0.0, -self.tolerance_mm))
        self._meshes: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    # --- queries -------------------------------------------------------------------------------
    def field(self, points: np.ndarray) -> np.ndarray:
        """(N,) mm inside the hull (negative: outside) for (N, 3) world points."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        out = np.empty(len(pts))
        a = self._arrays
        _field(pts, a.R, a.t, a.intrinsics, a.size, self._sdf, self.has_silhouette, self._open, int(self.options.min_views),
               self.lo, self.hi, out)
        return out

    def contains(self, points: np.ndarray, tolerance_mm: float = 0.0) -> np.ndarray:
        """(N,) bool: inside the hull dilated by ``tolerance_mm``."""
        return self.field(points) >= -float(tolerance_mm)

    def mesh(self, offset_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Watertight mesh of the hull dilated by ``offset_mm`` (at most the build tolerance):
        (vertices (N, 3) mm, faces (F, 3), normals outwards)."""
        offset = float(offset_mm)
        if not 0.0 <= offset <= self.tolerance_mm + 1e-9:
            raise ValueError(f"offset {offset} mm outside 0..{self.tolerance_mm} (the hull's tolerance_mm)")
        if offset not in self._meshes:
            if offset not in (0.0, -0.0) and not np.isclose(offset, self.tolerance_mm):
                self._cells, self._node_keys, self._node_vals = self._closed_cells((-offset,), self._cells)
            corners = self._corner_keys(self._cells)
            vals = self._node_vals[np.searchsorted(self._node_keys, corners)]
            origins = self._origin + self._cells * self.voxel_mm
            self._meshes[offset] = marching.march_cells(origins, self.voxel_mm, vals, corners, iso=-offset)
        return self._meshes[offset]

    def depth_ranges(self, camera: PinholeCamera, offset_mm: float | None = None, *, pixel_offset: float = 0.5
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel, the depths (along the optical axis, mm) where the pixel's ray enters and
        last leaves the hull dilated by ``offset_mm`` (default: the tolerance): (near, far), both
        0 where the ray misses it. ``pixel_offset`` as in the rasteriser: 0.5 samples pixel centres
        in COLMAP's convention, 0.0 COLMAP's dense maps (rays through integer pixel coordinates)."""
        offset = self.tolerance_mm if offset_mm is None else offset_mm
        verts, faces = self.mesh(offset)
        return depth_range_maps(camera, verts, faces, pixel_offset=pixel_offset)

    def bounds(self, offset_mm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Tight box of the (dilated) hull."""
        verts, _ = self.mesh(offset_mm)
        if len(verts) == 0:
            raise ValueError("the visual hull is empty: silhouettes and working box do not meet")
        return verts.min(axis=0), verts.max(axis=0)

    def occupancy(self, voxel_mm: float, lo=None, hi=None) -> tuple[np.ndarray, np.ndarray]:
        """Dense (nx, ny, nz) bool grid, True where a voxel's centre lies in the hull, over ``lo..hi``
        (default: the hull's tight box plus a voxel), and the centre of voxel (0, 0, 0)."""
        if lo is None or hi is None:
            lo, hi = self.bounds()
            lo, hi = lo - voxel_mm, hi + voxel_mm
        lo = np.asarray(lo, dtype=np.float64)
        tree = _refine(self.field, lo, float(voxel_mm), np.asarray(hi, dtype=np.float64) - lo, 0.0)
        n = np.maximum(np.ceil((np.asarray(hi) - lo) / voxel_mm).astype(np.int64), 1)
        occ = np.zeros(tuple(tree.dims), bool)
        for level, cells in tree.inside:
            s = 1 << level
            for c in cells:
                occ[c[0] * s:(c[0] + 1) * s, c[1] * s:(c[1] + 1) * s, c[2] * s:(c[2] + 1) * s] = True
        b = tree.boundary[tree.boundary_centre > 0]
        occ[b[:, 0], b[:, 1], b[:, 2]] = True
        return occ[:n[0], :n[1], :n[2]], lo + 0.5 * voxel_mm

    # --- construction ----------------------------------------------------------------------------
    def _corner_keys(self, cells: np.ndarray) -> np.ndarray:
        d = self._octree.dims + 1
        c = cells[:, None, :] + OFFSETS[None]
        return (c[..., 0] * d[1] + c[..., 1]) * d[2] + c[..., 2]

    def _closed_cells(self, isos, cells=None):
        """The finest boundary cells, grown until every face with a sign change (for any of
        ``isos``) has the cell beyond it: then the marched surface has no gaps."""
        tree = self._octree
        cells = tree.boundary if cells is None else cells
        dims = tree.dims
        node_keys = np.zeros(0, np.int64)
        node_vals = np.zeros(0)
        if hasattr(self, "_node_keys"):
            node_keys, node_vals = self._node_keys, self._node_vals

        def lin(c):
            return (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]

        while True:
            corners = self._corner_keys(cells)
            new = np.setdiff1d(corners.ravel(), node_keys)
            if len(new):
                d = dims + 1
                ijk = np.stack([new // (d[1] * d[2]), (new // d[2]) % d[1], new % d[2]], axis=1)
                vals = self.field(self._origin + ijk * self.voxel_mm)
                node_keys = np.concatenate([node_keys, new])
                node_vals = np.concatenate([node_vals, vals])
                order = np.argsort(node_keys)
                node_keys, node_vals = node_keys[order], node_vals[order]
            vals = node_vals[np.searchsorted(node_keys, corners)]
            have = np.sort(lin(cells))
            grow = []
            for axis in range(3):
                for side in (0, 1):
                    on_face = OFFSETS[:, axis] == side
                    fv = vals[:, on_face]
                    mixed = np.zeros(len(cells), bool)
                    for iso in isos:
                        above = fv > iso
                        mixed |= above.any(axis=1) & ~above.all(axis=1)
                    nb = cells[mixed].copy()
                    nb[:, axis] += 1 if side else -1
                    ok = np.all((nb >= 0) & (nb < dims), axis=1)
                    nb = nb[ok]
                    key = lin(nb)
                    pos = np.minimum(np.searchsorted(have, key), len(have) - 1)
                    grow.append(nb[have[pos] != key])
            grow = np.concatenate(grow)
            if len(grow) == 0:
                return cells, node_keys, node_vals
            cells = np.unique(np.concatenate([cells, grow]), axis=0)


def visual_hull(cameras: list[PinholeCamera], silhouettes: list[np.ndarray | None], lo, hi,
                options: HullOptions = HullOptions()) -> VisualHull:
    """The visual hull of ``silhouettes`` (one per camera, None where a camera has none) inside
    the working box ``lo..hi`` (mm)."""
    return VisualHull(cameras, silhouettes, lo, hi, options)
