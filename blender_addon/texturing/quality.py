"""Quality figures of a bake: the textured mesh re-rendered into each texture camera, PSNR
against its photo, and the colour jump across UV seams."""
from __future__ import annotations

import numpy as np

from .atlas import Atlas
from .cameras import PinholeCamera
from .image import bilinear
from .raster import depth_buffer


def pixel_surface_points(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray,
                         front: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast each pixel centre onto the z-buffered front triangle.

    Returns (k,) flat pixel indices with a surface, (k,) triangle and (k,3) barycentrics of the
    exact ray hit (perspective-correct, unlike screen-space barycentrics). ``front``: the camera's
    (H,W) front-triangle map of this mesh where already rendered (the bake's z-buffer,
    ``DepthMap.triangle``: the same rasterisation), else it is rendered here.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if front is None:
        xy, z = camera.project(v)
        _, front = depth_buffer(xy, z, f, camera.width, camera.height)
    elif front.shape != (camera.height, camera.width):
        raise ValueError(f"front map {front.shape} for a {camera.width}x{camera.height} camera")
    pixel = np.flatnonzero(front.ravel() >= 0)
    tri = front.ravel()[pixel]
    rows, cols = np.divmod(pixel, camera.width)
    rays = np.stack([cols + 0.5, rows + 0.5, np.ones(len(pixel))], axis=1) @ np.linalg.inv(camera.K).T
    cam_v = camera.to_camera(v)
    a, b, c = cam_v[f[tri, 0]], cam_v[f[tri, 1]], cam_v[f[tri, 2]]
    # Moller-Trumbore with the ray from the camera centre (the origin of camera coordinates).
    e1, e2 = b - a, c - a
    pvec = np.cross(rays, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    det = np.where(np.abs(det) < 1e-30, 1e-30, det)
    tvec = -a
    l1 = np.einsum("ij,ij->i", tvec, pvec) / det
    qvec = np.cross(tvec, e1)
    l2 = np.einsum("ij,ij->i", rays, qvec) / det
    bary = np.clip(np.stack([1 - l1 - l2, l1, l2], axis=1), 0, 1)
    bary /= bary.sum(axis=1, keepdims=True)
    return pixel, tri, bary


def render_atlas(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray, atlas: Atlas,
                 image: np.ndarray, front: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The mesh textured with ``image`` (R,R,C) seen by ``camera``: ((H,W,C) float32, (H,W) bool
    coverage), bilinear texture lookup, one sample at each pixel centre (``front``: see
    :func:`pixel_surface_points`)."""
    pixel, tri, bary = pixel_surface_points(camera, vertices, faces, front)
    uv = (atlas.uv[atlas.faces[tri]] * bary[:, :, None]).sum(axis=1)
    r = atlas.resolution
    colour = bilinear(image, np.stack([uv[:, 0] * r, (1.0 - uv[:, 1]) * r], axis=1))
    out = np.zeros((camera.height * camera.width,) + image.shape[2:], np.float32)
    out[pixel] = colour
    mask = np.zeros(camera.height * camera.width, bool)
    mask[pixel] = True
    return out.reshape((camera.height, camera.width) + image.shape[2:]), mask.reshape(camera.height, camera.width)


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB of a against b over the masked pixels."""
    diff = (np.asarray(a, np.float64) - np.asarray(b, np.float64))[mask]
    mse = float(np.mean(diff * diff)) if diff.size else float("nan")
    return float("inf") if mse == 0 else 10.0 * np.log10(peak * peak / mse)


def _seam_edges(atlas: Atlas) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mesh edges shared by two triangles: (e,) first face, its corner indices (e,2), second face,
    its corner indices (e,2) for the same two mesh vertices in the same order."""
    mesh_faces = atlas.vertex_map[atlas.faces]
    m = len(mesh_faces)
    corner_a = np.array([[0, 1], [1, 2], [2, 0]])
    face = np.repeat(np.arange(m), 3)
    ca = np.tile(corner_a, (m, 1))
    va = mesh_faces[face[:, None], ca]
    key = np.sort(va, axis=1)
    n = int(mesh_faces.max()) + 1
    k = key[:, 0] * n + key[:, 1]
    order = np.argsort(k, kind="stable")
    ks = k[order]
    pair = np.flatnonzero(ks[1:] == ks[:-1])
    i, j = order[pair], order[pair + 1]
    # Orient j's corners like i's (same mesh vertex first).
    cj = ca[j].copy()
    flip = va[j, 0] != va[i, 0]
    cj[flip] = cj[flip][:, ::-1]
    return face[i], ca[i], face[j], cj


def seam_scores(atlas: Atlas, image: np.ndarray, *, triangles: np.ndarray | None = None,
                samples_per_edge: int = 4, seed: int = 0) -> dict:
    """Colour jumps of the atlas across UV seams and between neighbouring texels inside charts.

    seam: for points along every mesh edge whose two triangles have different UVs there, the
    difference between the texture looked up through one triangle and through the other (what
    a renderer shows on the two sides of the seam). interior: the difference between texture
    lookups one texel apart at the same points along non-seam edges. Means of |difference|
    over channels, in the image's units. ``triangles`` (m,) bool limits both to edges between
    selected triangles (e.g. those the cameras saw).
    """
    fa, ca, fb, cb = _seam_edges(atlas)
    if triangles is not None:
        keep = triangles[fa] & triangles[fb]
        fa, ca, fb, cb = fa[keep], ca[keep], fb[keep], cb[keep]
    uv = atlas.uv.astype(np.float64)
    ua0, ua1 = uv[atlas.faces[fa, ca[:, 0]]], uv[atlas.faces[fa, ca[:, 1]]]
    ub0, ub1 = uv[atlas.faces[fb, cb[:, 0]]], uv[atlas.faces[fb, cb[:, 1]]]
    r = atlas.resolution
    seam = (np.abs(ua0 - ub0).max(axis=1) > 0.5 / r) | (np.abs(ua1 - ub1).max(axis=1) > 0.5 / r)
    t = (np.arange(samples_per_edge) + 0.5) / samples_per_edge

    def along(p0, p1):
        return (p0[:, None, :] * (1 - t)[None, :, None] + p1[:, None, :] * t[None, :, None]).reshape(-1, 2)

    def lookup(u):
        return bilinear(image, np.stack([u[:, 0] * r, (1 - u[:, 1]) * r], axis=1)).reshape(len(u), -1)

    sa, sb = along(ua0[seam], ua1[seam]), along(ub0[seam], ub1[seam])
    seam_jump = np.abs(lookup(sa) - lookup(sb)).mean(axis=1)
    inner = along(ua0[~seam], ua1[~seam])
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, 2 * np.pi, len(inner))
    step = np.stack([np.cos(angle), np.sin(angle)], axis=1) / r
    interior_jump = np.abs(lookup(inner) - lookup(inner + step)).mean(axis=1)
    return {"seam_edges": int(seam.sum()), "seam_mean": float(seam_jump.mean()) if len(seam_jump) else 0.0,
            "seam_p95": float(np.percentile(seam_jump, 95)) if len(seam_jump) else 0.0,
            "interior_mean": float(interior_jump.mean()) if len(interior_jump) else 0.0,
            "interior_p95": float(np.percentile(interior_jump, 95)) if len(interior_jump) else 0.0}
