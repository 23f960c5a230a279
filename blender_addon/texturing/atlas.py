"""UV atlas (xatlas) and its texels: which triangle and surface point each texel shows.

Atlas image convention: row 0 is the top of the image, texel (row i, column j) has its centre
at uv = ((j + 0.5) / R, 1 - (i + 0.5) / R) for an R x R atlas (uv v runs up, as in OBJ and
Blender).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import TexturingError
from .raster import coverage
from .surface import interpolate, vertex_normals


@dataclass(frozen=True, kw_only=True)
class AtlasOptions:
    resolution: int = 4096  # texels per side of the square atlas
    padding: int = 4  # texels of gutter between charts (filled by dilation after the bake)
    chart_iterations: int = 1  # xatlas ChartOptions.max_iterations (more: better charts, slower)


@dataclass(frozen=True)
class Atlas:
    """vertex_map (p,): mesh vertex of each atlas vertex; faces (m,3): atlas vertex indices, in the
    mesh's triangle order; uv (p,2) float32 in [0,1]; resolution R of the R x R image."""

    vertex_map: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    resolution: int

    @property
    def corner_uv(self) -> np.ndarray:
        """(m*3,2) per-corner UVs in the mesh's triangle order (Blender's UV layer layout)."""
        return self.uv[self.faces.ravel()]

    def texel_xy(self) -> np.ndarray:
        """(p,2) atlas vertices in texel units, y down (rasteriser coordinates)."""
        r = self.resolution
        return np.stack([self.uv[:, 0] * r, (1.0 - self.uv[:, 1]) * r], axis=1).astype(np.float64)


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise TexturingError(f"{v.shape=} but expected (n,3)", field="vertices")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise TexturingError(f"{f.shape=} but expected (m,3) triangles, m > 0", field="faces")
    if f.min() < 0 or f.max() >= len(v):
        raise TexturingError(f"face indices span {f.min()}..{f.max()} for {len(v)} vertices", field="faces")
    return v, f


def make_atlas(vertices: np.ndarray, faces: np.ndarray, options: AtlasOptions = AtlasOptions()) -> Atlas:
    """Cut the mesh into charts and pack them into a square atlas with xatlas."""
    import xatlas

    v, f = _check_mesh(vertices, faces)
    atlas = xatlas.Atlas()
    atlas.add_mesh(v.astype(np.float32), f.astype(np.uint32))
    chart = xatlas.ChartOptions()
    chart.max_iterations = options.chart_iterations
    pack = xatlas.PackOptions()
    pack.resolution = options.resolution
    # xatlas's size estimate may overshoot the resolution a little; the layout is scaled down to
    # fit below, so ask for a margin of gutter.
    pack.padding = options.padding + 1
    pack.bilinear = True
    atlas.generate(chart, pack)
    vmap, idx, uv = atlas[0]
    w, h = atlas.width, atlas.height
    # Keep the chart aspect: fit the w x h layout into the square atlas.
    scale = options.resolution / max(w, h, options.resolution)
    uv = np.asarray(uv, dtype=np.float64) * np.array([w, h]) * scale / options.resolution
    idx = np.asarray(idx, dtype=np.int64)
    if idx.shape != f.shape:
        raise TexturingError(f"xatlas returned {idx.shape} faces for {f.shape}", field="faces")
    return Atlas(vertex_map=np.asarray(vmap, dtype=np.int64), faces=idx, uv=uv.astype(np.float32),
                 resolution=options.resolution)


def atlas_from_corner_uv(faces: np.ndarray, corner_uv: np.ndarray, resolution: int) -> Atlas:
    """An atlas from existing per-corner UVs (m*3,2), e.g. a Blender UV layer."""
    f = np.asarray(faces, dtype=np.int64)
    cuv = np.asarray(corner_uv, dtype=np.float32).reshape(-1, 2)
    if len(cuv) != f.size:
        raise TexturingError(f"{len(cuv)} corner UVs for {len(f)} triangles, expected {f.size}", field="uv")
    keys = np.concatenate([f.reshape(-1, 1).astype(np.float64), cuv.astype(np.float64)], axis=1)
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    return Atlas(vertex_map=unique[:, 0].astype(np.int64), faces=inverse.reshape(-1, 3).astype(np.int64),
                 uv=unique[:, 1:].astype(np.float32), resolution=int(resolution))


@dataclass(frozen=True)
class TexelSurface:
    """The atlas texels covered by the mesh: pixel (k,) flat index into the R x R image, triangle
    (k,), barycentrics (k,3), surface position (k,3) and unit normal (k,3), float32."""

    resolution: int
    pixel: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    position: np.ndarray
    normal: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(R,R) bool: texels inside a chart."""
        m = np.zeros(self.resolution * self.resolution, dtype=bool)
        m[self.pixel] = True
        return m.reshape(self.resolution, self.resolution)


BORDER_TEXELS = 1.5  # texels beyond chart outlines that are baked too (bilinear lookups reach 1 texel out)


def chart_border_triangles(atlas: Atlas) -> np.ndarray:
    """(m,) bool: triangles with an edge on a chart outline (an atlas edge used by one triangle)."""
    f = atlas.faces
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    key = e[:, 0] * (int(f.max()) + 1) + e[:, 1]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    single = counts[inverse.ravel()] == 1
    return single.reshape(3, -1).any(axis=0)


def rasterize_atlas(atlas: Atlas, vertices: np.ndarray, faces: np.ndarray,
                    normals: np.ndarray | None = None) -> TexelSurface:
    """Every texel whose centre lies in a chart or within BORDER_TEXELS of its outline, with its 3D
    point (extrapolated on the triangle's plane beyond the outline) and interpolated vertex normal."""
    v, f = _check_mesh(vertices, faces)
    if len(atlas.faces) != len(f):
        raise TexturingError(f"atlas has {len(atlas.faces)} triangles, the mesh {len(f)}", field="faces")
    r = atlas.resolution
    pixel, tri, bary = coverage(atlas.texel_xy(), atlas.faces, r, r, border=chart_border_triangles(atlas),
                                grow=BORDER_TEXELS)
    position = interpolate(v, f, tri, bary)
    vn = vertex_normals(v, f) if normals is None else np.asarray(normals, dtype=np.float64)
    normal = interpolate(vn, f, tri, bary)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    return TexelSurface(resolution=r, pixel=pixel, triangle=tri, bary=bary, position=position, normal=normal)
