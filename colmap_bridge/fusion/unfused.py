"""Pixels a stereo pair matched and checked itself that fusion left out, back as points (issue 16).

COLMAP's fusion keeps a pixel when a second map of another camera (or the other matcher's map of
the same camera) lands on the same surface point within its depth, reprojection and normal
limits. On surface only one pair sees, the second opinion can only come from that pair's partner,
and at the edges of self-occlusions (beside the nose, under the brow) and where the partner sees
the surface foreshortened, the partner's pixel holds a neighbouring point or nothing: the pixel
is dropped although its matcher checked it. Seed-and-grow's pixels carry that check themselves:
a disparity survives only when the left-right cross-check of its pair agrees (its confidence is
the fit of that match). Measured on the issue variant at full size (benchmarks/bench_matrix.py):
of the seed-and-grow pixels no fused point represents, 80 % lie within 1 mm of the truth and 4 %
beyond 2 mm, while of PatchMatch's 75-85 % lie beyond 1 mm (those fusion is right to drop, so
only matchers that cross-check their own pair, ``writes_confidence`` in mvs/registry.py, count).

COLMAP's fusion also thins out what it keeps: it merges every pixel within its reprojection limit
(2 px) of a cluster's reference point into one point, so where the views disagree by a pixel or two
(surface one pair sees, foreshortened in its partner) one fused point stands for a patch of pixels.
Measured on the issue variant at full size (benchmarks/bench_matrix.py, per pixel against the
truth): of the pixels fusion drops, few have no fused point within 1 mm (~500 of 950k); 48k
seed-and-grow pixels have none within their own footprint on the surface, and those are 99.4-99.9 %
within 0.5 mm of the truth (0-0.1 % beyond 2 mm), while PatchMatch's are 70 % (5 % beyond 2 mm).
Fused recall within 0.5 mm went 93.1 -> 95.1 % with them, precision unchanged.

A pixel comes back when no fused point lies within its footprint on the surface (depth / focal
length: the point of this pixel or of one of its neighbours would), its confidence is at least the
combine rule's ``override_confidence`` (the level at which the matcher's word already outvotes
PatchMatch), and it is not alone: at least one of its 8 neighbours carries a depth within what one
pixel of disparity means for the pair's geometry at that point (the disparity-gradient limit:
neighbours on one visible surface differ by less than a pixel of disparity; one wrong disparity is a
speck, a true surface a patch). Asking for two neighbours instead of one kept out more of the rims of
the matched regions, next to the holes (measured: 0.2 points less completeness within 1 mm; the
pixels it drops are 92-100 % within 0.5 mm). A free-space test (another camera's map seeing a
surface behind the point) was measured too and left out: it rejected 1.4-3.8 % of the candidates,
of which 99-100 % were within 0.5 mm (the other camera's map was wrong there, not the
pair). Outliers among them are the cleanup's to remove (off their neighbours' surface), as for every
fused point.
"""
from __future__ import annotations

import cv2
import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from ..workspace import View
from .cloud import FusedCloud


def represented(view: View, depth: np.ndarray, tree: cKDTree) -> np.ndarray:
    """(H, W) bool: a point of ``tree`` (the fused cloud) lies within the pixel's footprint on the
    surface (its depth over the focal length) of the pixel's own point."""
    keep = depth > 0
    xyz, _, rows, cols = pixels_to_points(view, depth, np.zeros(depth.shape + (3,)), keep)
    foot = depth[rows, cols] / view.K[0, 0]
    d, _ = tree.query(xyz, distance_upper_bound=float(foot.max(initial=0.0)) * 1.001, workers=-1)
    out = np.zeros(depth.shape, bool)
    out[rows, cols] = d <= foot
    return out


@njit(cache=True, parallel=True)
def _patch_support(depth, rel_tol, out):
    """out[r, c]: how many of the 8 neighbours carry a depth within rel_tol[r, c] * depth of the pixel's."""
    h, w = depth.shape
    for r in prange(h):
        for c in range(w):
            d = depth[r, c]
            n = 0
            if d > 0:
                for dr in range(-1, 2):
                    for dc in range(-1, 2):
                        rr, cc = r + dr, c + dc
                        if (dr != 0 or dc != 0) and 0 <= rr < h and 0 <= cc < w:
                            e = depth[rr, cc]
                            if e > 0 and abs(e - d) <= rel_tol[r, c] * d:
                                n += 1
            out[r, c] = n


def pair_depth_noise(view: View, partner: View, depth: np.ndarray, match_error_px: float) -> np.ndarray:
    """(H, W) relative depth noise a match error of ``match_error_px`` pixels gives this pair: a shift
    of that many pixels in the partner moves the point along this view's ray by about
    err * z_partner / (f_partner * sin(angle between the rays)); relative to the depth."""
    h, w = depth.shape
    rows, cols = np.mgrid[0:h, 0:w]
    rays = np.stack([cols, rows, np.ones_like(cols)], -1).astype(np.float64) @ np.linalg.inv(view.K).T
    world = (rays * depth[..., None] - view.t) @ view.R
    to_self = view.centre - world
    to_partner = partner.centre - world
    dist_self = np.linalg.norm(to_self, axis=-1)
    dist_partner = np.linalg.norm(to_partner, axis=-1)
    sin = np.linalg.norm(np.cross(to_self, to_partner), axis=-1) / np.maximum(dist_self * dist_partner, 1e-12)
    along = match_error_px * dist_partner / partner.K[0, 0] / np.maximum(sin, 1e-3)
    return (along / np.maximum(dist_self, 1e-12)).astype(np.float64)


def pixels_to_points(view: View, depth: np.ndarray, normal: np.ndarray, keep: np.ndarray):
    """World points and normals (facing the camera) of the ``keep`` pixels of a dense map."""
    rows, cols = np.nonzero(keep)
    rays = np.stack([cols, rows, np.ones_like(cols)], 1).astype(np.float64) @ np.linalg.inv(view.K).T
    xyz = (rays * depth[rows, cols, None].astype(np.float64) - view.t) @ view.R
    n = normal[rows, cols].astype(np.float64) @ view.R  # camera -> world (R is world -> camera)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 0, n / np.maximum(length, 1e-12), -rays / np.linalg.norm(rays, axis=1, keepdims=True) @ view.R)
    return xyz, n, rows, cols


def append_points(cloud: FusedCloud, xyz: np.ndarray, normals: np.ndarray, colors: np.ndarray,
                  image_index: np.ndarray) -> FusedCloud:
    """``cloud`` with points seen by one workspace image each (``image_index`` per point) appended."""
    n = len(xyz)
    offsets = np.concatenate([cloud.vis_offsets, cloud.vis_offsets[-1] + 1 + np.arange(n)]).astype(np.int64)
    return FusedCloud(np.concatenate([cloud.xyz, xyz]), np.concatenate([cloud.normals, normals]),
                      np.concatenate([cloud.colors, colors]).astype(np.uint8), offsets,
                      np.concatenate([cloud.vis_images, image_index.astype(np.uint32)]))


def restore_pair_checked(ws, cloud: FusedCloud, maps: dict[tuple[str, str], "SourceMaps"], partners: dict[str, str],
                         *, match_error_px: float, min_confidence: float,
                         min_support: int = 1) -> tuple[FusedCloud, dict]:
    """``cloud`` (workspace image indices) with the pixels of ``maps`` ({(image, matcher): the maps
    fusion took, with confidence}) that fusion left out and their pair's own check keeps (module
    docstring); ``partners``: image -> its pair partner. Returns the cloud and the count per image."""
    from ..workspace.images import read_grey

    order = {v.name: i for i, v in enumerate(ws.views())}
    views = {v.name: v for v in ws.views()}
    add_xyz, add_n, add_c, add_i, stats = [], [], [], [], {}
    tree = cKDTree(cloud.xyz) if len(cloud) else None
    for (image, _m), s in maps.items():
        if s.confidence is None or image not in partners or partners[image] not in views:
            continue
        h, w = s.depth.shape
        view = views[image].scaled(w, h)
        partner = views[partners[image]]
        depth = s.depth.astype(np.float64)
        candidate = (depth > 0) & (s.confidence >= min_confidence)
        if tree is not None:
            candidate &= ~represented(view, np.where(candidate, depth, 0.0), tree)
        if not candidate.any():
            stats[image] = 0
            continue
        rel = pair_depth_noise(view, partner.scaled(round(partner.width * w / views[image].width),
                                                     round(partner.height * h / views[image].height)),
                               np.where(depth > 0, depth, 1.0), match_error_px)
        support = np.empty((h, w), np.int64)
        _patch_support(depth, rel, support)
        keep = candidate & (support >= min_support)
        xyz, n, rows, cols = pixels_to_points(view, depth, s.normal, keep)
        path = ws.image_path(image)
        grey = read_grey(path) if path.is_file() else None
        g = (cv2.resize(grey, (w, h)) if grey is not None and grey.shape != (h, w) else grey)
        col = np.full((len(xyz), 3), 128, np.uint8) if g is None else np.repeat(g[rows, cols, None], 3, 1).astype(np.uint8)
        add_xyz.append(xyz), add_n.append(n), add_c.append(col), add_i.append(np.full(len(xyz), order[image]))
        stats[image] = int(keep.sum())
    if not add_xyz:
        return cloud, stats
    return append_points(cloud, np.concatenate(add_xyz), np.concatenate(add_n), np.concatenate(add_c),
                         np.concatenate(add_i)), stats
