"""Texture quality against the true albedo (issue 20): how close a bake comes to the surface's real
colour, where one or several cameras see it, and how sharp it stays.

    .venv/bin/python benchmarks/bench_texture_quality.py [--resolution 4096] [--scale 1.0] [--cameras 1.0]

The subject is the sample's true face mesh seen by the sample's two texture cameras. Until the
sample's own photos carry a detailed albedo with a ground-truth look-up (samples/generator,
issue 20 item 2), the photos are rendered here from a stand-in albedo with that detail --
pores, freckles, eyebrow and hair strands, a hair-line, the lips' edge -- under even light
(emission = albedo, as the generator's colour cameras see it): each pixel the mean of 3 x 3 ray
hits on the true mesh, sRGB-encoded with 1 DN of noise. The bake runs on those photos with
default options, and is scored three ways:

- PSNR (sRGB, 8-bit scale) of the baked texture against the true albedo at every atlas texel's
  surface point, over the surface a texture camera sees within 60 deg of its view direction
  (target >= 42 dB), and over the surface only one camera sees (target >= 38 dB). "Seen" is
  judged independently of the add-on: the bridge's z-buffer shows the point's triangle (or one
  touching it) at its pixel, and the point faces the camera (true outward normal). The same two
  figures in the cameras' pixels (the bake rendered into each camera against the truth at the
  pixels' surface points), and each photo's own PSNR against the truth: what a bake can reach.
- sharpness: gradient energy of the baked model re-rendered into each camera over that of the
  camera's photo, inside the subject (target >= 0.9): blur shows here, not only misregistration.
- the share of the surface no camera sees that the bake leaves unmarked (it must be 0: those
  texels are filled and marked in the source map).

The scenario functions are shared with tests/test_texture_quality.py (reduced sizes).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from blender_addon.texturing.atlas import AtlasOptions, rasterize_atlas  # noqa: E402
from blender_addon.texturing.bake import SOURCE_FILLED, BakeOptions, bake  # noqa: E402
from blender_addon.texturing.cameras import PinholeCamera  # noqa: E402
from blender_addon.texturing.image import erode_distance, linear_to_srgb  # noqa: E402
from blender_addon.texturing.quality import pixel_surface_points, render_atlas  # noqa: E402

SKIN = np.array([0.55, 0.36, 0.28])  # linear RGB
HAIR = np.array([0.055, 0.038, 0.028])
LIPS = np.array([0.42, 0.16, 0.15])
SEEN_WITHIN_DEG = 60.0
TARGETS = {"psnr_seen_60": 42.0, "psnr_one_camera": 38.0, "sharpness": 0.9}


# --- the stand-in albedo ----------------------------------------------------------------------

def value_noise(points: np.ndarray, cell, seed: int) -> np.ndarray:
    """Smooth noise in [0, 1] at (n,3) points (mm) over a hashed lattice of ``cell`` mm per axis."""
    q = np.asarray(points, dtype=np.float64) / np.asarray(cell, dtype=np.float64)
    base = np.floor(q)
    t = q - base
    t = t * t * (3 - 2 * t)
    i = base.astype(np.int64)
    out = np.zeros(len(q))
    for corner in range(8):
        d = np.array([(corner >> k) & 1 for k in range(3)])
        c = (i + d).astype(np.uint64)
        h = (c[:, 0] * np.uint64(73856093)) ^ (c[:, 1] * np.uint64(19349663)) ^ (c[:, 2] * np.uint64(83492791)) \
            ^ np.uint64(seed * 2654435761 % 2**32)
        h ^= h >> np.uint64(33)
        h *= np.uint64(0xFF51AFD7ED558CCD)
        h ^= h >> np.uint64(33)
        value = (h >> np.uint64(11)).astype(np.float64) / 2.0**53
        w = np.prod(np.where(d == 1, t, 1 - t), axis=1)
        out += w * value
    return out


def _smooth(x, lo, hi):
    t = np.clip((x - lo) / (hi - lo), 0, 1)
    return t * t * (3 - 2 * t)


def standin_albedo(points: np.ndarray, detail: float = 1.0, seed: int = 0) -> np.ndarray:
    """Linear RGB albedo (n,3) at surface points (n,3) of the sample's face (mm; y up, face +z):
    skin tint, pores, freckles, eyebrow strands, a hair-line with strands, the lips' sharp edge.
    ``detail`` scales the size of every fine feature (2: twice as coarse)."""
    p = np.asarray(points, dtype=np.float64)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    ax = np.abs(x)
    front = _smooth(z, 0.0, 40.0)
    s = detail
    rgb = np.tile(SKIN, (len(p), 1)) * (1 + 0.16 * (value_noise(p, (22.0,) * 3, seed) - 0.5))[:, None]
    pores = _smooth(value_noise(p, (0.7 * s,) * 3, seed + 1), 0.62, 0.9)
    rgb *= (1 - 0.14 * pores)[:, None]
    zone = front * np.exp(-0.5 * (((ax - 30) / 22) ** 2 + ((y + 2) / 20) ** 2))
    speck = value_noise(p, (1.6 * s,) * 3, seed + 2)
    freckle = _smooth(speck, 0.62, 0.68) * np.clip(1.5 * zone, 0, 1)
    rgb *= 1 - freckle[:, None] * np.array([0.30, 0.42, 0.48])
    brow_y = 44.0 - 0.012 * (ax - 28.0) ** 2
    half = 3.8 * _smooth(ax, 10.0, 18.0) * (1 - _smooth(ax, 42.0, 52.0))
    brow = front * _smooth(half - np.abs(y - brow_y), -0.6 * s, 0.6 * s) * _smooth(half, 0.0, 1.0)
    strands = value_noise(np.stack([x * 0.94 + y * 0.34 * np.sign(x), y, z], axis=1), (3.5 * s, 0.32 * s, 0.32 * s),
                          seed + 4)
    dark = brow * (0.45 + 0.55 * _smooth(strands, 0.3, 0.7))
    rgb = rgb * (1 - dark[:, None]) + dark[:, None] * HAIR * 1.6
    edge = 72.0 - 0.004 * x * x + 1.6 * s * (value_noise(p, (3.0 * s,) * 3, seed + 5) - 0.5)
    hair = _smooth(y - edge, -0.5 * s, 0.5 * s)
    hair_colour = HAIR * (0.65 + 0.7 * value_noise(p, (0.3 * s, 5.0 * s, 0.3 * s), seed + 6))[:, None]
    rgb = rgb * (1 - hair[:, None]) + hair[:, None] * hair_colour
    lip = front * _smooth(1.0 - ((x / 18.5) ** 2 + ((y + 48.0) / 6.5) ** 2), -0.06, 0.06)
    lip_colour = LIPS * (0.85 + 0.3 * value_noise(p, (0.45 * s, 2.5 * s, 0.45 * s), seed + 7))[:, None]
    rgb = rgb * (1 - lip[:, None]) + lip[:, None] * lip_colour
    return np.clip(rgb, 0.004, 0.95)


# --- photos of it ----------------------------------------------------------------------------

def scaled_camera(camera: PinholeCamera, factor: float) -> PinholeCamera:
    """The same camera with its image ``factor`` times as many pixels across (COLMAP pixel centres)."""
    K = np.diag([factor, factor, 1.0]) @ camera.K
    return replace(camera, K=K, width=int(round(camera.width * factor)), height=int(round(camera.height * factor)))


def render_photo(camera: PinholeCamera, vertices: np.ndarray, faces: np.ndarray, albedo, *, supersample: int = 3,
                 noise_dn: float = 1.0, seed: int = 0) -> np.ndarray:
    """(H,W,3) uint8 sRGB photo of the mesh under even light: each pixel the mean albedo of
    supersample^2 ray hits (background black), plus Gaussian noise of ``noise_dn`` levels."""
    fine = scaled_camera(camera, supersample)
    pixel, tri, bary = pixel_surface_points(fine, vertices, faces)
    points = np.einsum("kj,kjc->kc", bary, np.asarray(vertices, dtype=np.float64)[np.asarray(faces)[tri]])
    image = np.zeros((fine.height * fine.width, 3))
    image[pixel] = albedo(points)
    image = image.reshape(camera.height, supersample, camera.width, supersample, 3).mean(axis=(1, 3))
    rng = np.random.default_rng(seed)
    codes = linear_to_srgb(image) * 255.0 + rng.normal(0.0, noise_dn, image.shape)
    return np.clip(np.round(codes), 0, 255).astype(np.uint8)


# --- scoring ---------------------------------------------------------------------------------

@dataclass
class Truth:
    """True visibility of surface points from the texture cameras: seen (c,k) bool, cos (c,k)."""

    seen: np.ndarray
    cos: np.ndarray

    @property
    def seen_within(self) -> np.ndarray:
        return (self.seen & (self.cos >= np.cos(np.radians(SEEN_WITHIN_DEG)))).any(axis=0)

    @property
    def one_camera(self) -> np.ndarray:
        return self.seen.sum(axis=0) == 1

    @property
    def unseen(self) -> np.ndarray:
        return ~self.seen.any(axis=0)


def true_visibility(cameras, vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                    triangles: np.ndarray, oversample: int = 4) -> Truth:
    """Which cameras see each surface point (k,3) on triangle (k,): the bridge's z-buffer, at
    ``oversample`` times the image's resolution so that the test holds down to grazing views, shows
    that triangle or one sharing a vertex with it at the point's (sub)pixel, and the true surface
    faces the camera there (outward: the side with positive enclosed volume)."""
    from colmap_bridge.calibration.camera import CalibratedCamera
    from colmap_bridge.evaluate.raster import rasterize
    from blender_addon.geometry import shapes, topology

    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    outward = (1.0 if shapes.signed_volume(v, f) > 0 else -1.0) * topology.face_normals(v, f)
    seen, cos = [], []
    for cam in map(lambda c: scaled_camera(c, oversample), cameras):
        bridge = CalibratedCamera(name=cam.name, width=cam.width, height=cam.height, fx=cam.K[0, 0], fy=cam.K[1, 1],
                                  cx=cam.K[0, 2], cy=cam.K[1, 2], rotation=cam.R, translation=cam.t)
        _, ids = rasterize(bridge, v, f)
        uv, z = cam.project(points.astype(np.float64))
        col, row = np.floor(uv[:, 0]).astype(np.int64), np.floor(uv[:, 1]).astype(np.int64)
        ok = (col >= 0) & (row >= 0) & (col < cam.width) & (row < cam.height) & (z > 0)
        hit = np.full(len(points), -1)
        hit[ok] = ids[row[ok], col[ok]]
        fa, fb = f[triangles], f[np.maximum(hit, 0)]
        same = (hit >= 0) & (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
        view = cam.centre - points
        c = np.einsum("ij,ij->i", outward[triangles], view) / np.linalg.norm(view, axis=1)
        seen.append(same & (c > 0))
        cos.append(c)
    return Truth(seen=np.array(seen), cos=np.array(cos))


def psnr_srgb(a_linear: np.ndarray, b_linear: np.ndarray) -> float:
    d = linear_to_srgb(a_linear).astype(np.float64) - linear_to_srgb(b_linear)
    mse = float(np.mean(d * d)) if d.size else float("nan")
    return float("inf") if mse == 0 else 10 * np.log10(1.0 / mse)


def gradient_energy(grey: np.ndarray, mask: np.ndarray) -> float:
    """Mean squared forward difference (both axes) over pixels whose right and lower neighbours are in the mask."""
    gx = np.diff(grey, axis=1)[:-1, :]
    gy = np.diff(grey, axis=0)[:, :-1]
    m = mask[:-1, :-1] & mask[1:, :-1] & mask[:-1, 1:]
    return float(np.mean(gx[m] ** 2 + gy[m] ** 2))


def photo_ceiling(camera, photo, vertices, faces, albedo, min_cos: float = 0.5) -> float:
    """PSNR (sRGB) of a photo against the true albedo at its pixel centres where the surface faces the
    camera within acos(min_cos): what any bake from it can reach, its pixels' blur and noise included."""
    from blender_addon.geometry import shapes, topology

    pixel, tri, bary = pixel_surface_points(camera, vertices, faces)
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    points = np.einsum("kj,kjc->kc", bary, v[f[tri]])
    outward = (1.0 if shapes.signed_volume(v, f) > 0 else -1.0) * topology.face_normals(v, f)[tri]
    view = camera.centre - points
    keep = np.einsum("ij,ij->i", outward, view) / np.linalg.norm(view, axis=1) >= min_cos
    seen = photo.reshape(-1, 3)[pixel[keep]] / 255.0
    d = seen - linear_to_srgb(albedo(points[keep]))
    return float(10 * np.log10(1.0 / np.mean(d * d)))


def pixel_scores(cameras, vertices, faces, atlas, image, albedo, outline_px: int = 4) -> dict:
    """The bake seen as the cameras see it: the textured mesh rendered into each texture camera (one
    ray per pixel centre, bilinear texture look-up) against the true albedo at the same surface
    points, pooled over the cameras: PSNR (sRGB) over pixels whose surface faces the camera within
    60 deg, and over pixels whose surface point no other texture camera sees. Pixels within
    ``outline_px`` of the subject's outline are left out (a pixel there mixes surface and background)."""
    from blender_addon.geometry import shapes, topology

    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    outward = (1.0 if shapes.signed_volume(v, f) > 0 else -1.0) * topology.face_normals(v, f)
    r = atlas.resolution
    within, alone = [], []
    for k, cam in enumerate(cameras):
        pixel, tri, bary = pixel_surface_points(cam, v, f)
        covered = np.zeros(cam.height * cam.width, bool)
        covered[pixel] = True
        inner = (erode_distance(covered.reshape(cam.height, cam.width), outline_px) >= outline_px).ravel()[pixel]
        pixel, tri, bary = pixel[inner], tri[inner], bary[inner]
        points = np.einsum("kj,kjc->kc", bary, v[f[tri]])
        uv = (atlas.uv[atlas.faces[tri]] * bary[:, :, None]).sum(axis=1)
        from blender_addon.texturing.image import bilinear

        rendered = bilinear(image, np.stack([uv[:, 0] * r, (1.0 - uv[:, 1]) * r], axis=1))
        err = ((linear_to_srgb(rendered).astype(np.float64) - linear_to_srgb(albedo(points))) ** 2).mean(axis=1)
        view = cam.centre - points
        cos = np.einsum("ij,ij->i", outward[tri], view) / np.linalg.norm(view, axis=1)
        others = [c for j, c in enumerate(cameras) if j != k]
        seen_elsewhere = true_visibility(others, v, f, points, tri).seen.any(axis=0) if others else np.zeros(len(tri), bool)
        within.append(err[cos >= np.cos(np.radians(SEEN_WITHIN_DEG))])
        alone.append(err[~seen_elsewhere & (cos > 0)])
    to_db = lambda e: float(10 * np.log10(1.0 / np.mean(e)))  # noqa: E731
    return {"psnr_seen_60": to_db(np.concatenate(within)), "psnr_one_camera": to_db(np.concatenate(alone)),
            "pixels_seen_60": int(sum(map(len, within))), "pixels_one_camera": int(sum(map(len, alone)))}


def score(cameras, photos, vertices, faces, atlas, surface, result, albedo_at_texels: np.ndarray,
          truth: Truth, outline_px: int = 4, albedo=None) -> dict:
    """The figures of one bake (see the module's text); albedo_at_texels (k,3) linear truth at the
    surface's texels; ``albedo`` (points (n,3) -> linear (n,3)), if given, adds each photo's own
    PSNR against the truth (:func:`photo_ceiling`)."""
    baked = result.image.reshape(-1, 3)[surface.pixel]
    within, single, unseen = truth.seen_within, truth.one_camera, truth.unseen
    err = (linear_to_srgb(baked).astype(np.float64) - linear_to_srgb(albedo_at_texels)) ** 2
    worst = np.sort(err.mean(axis=1)[within])[::-1]
    out = {"texels": int(len(baked)), "seen_within_60": int(within.sum()), "one_camera": int(single.sum()),
           "unseen": int(unseen.sum()),
           "psnr_seen_60": psnr_srgb(baked[within], albedo_at_texels[within]),
           "psnr_one_camera": psnr_srgb(baked[single], albedo_at_texels[single]),
           "psnr_seen_any": psnr_srgb(baked[~unseen], albedo_at_texels[~unseen]),
           "error_share_worst_1pct": float(worst[:max(1, len(worst) // 100)].sum() / max(worst.sum(), 1e-30)),
           "unseen_not_marked": float((result.source.ravel()[surface.pixel][unseen] != SOURCE_FILLED).mean())
           if unseen.any() else 0.0,
           "sharpness": {}, "psnr_render_vs_photo": {}}
    for cam, photo in zip(cameras, photos):
        render, covered = render_atlas(cam, vertices, faces, atlas, result.image)
        mask = erode_distance(covered, outline_px) >= outline_px
        grey_render = linear_to_srgb(render).mean(axis=2)
        grey_photo = photo[..., :3].astype(np.float64).mean(axis=2) / 255.0
        out["sharpness"][cam.name] = gradient_energy(grey_render, mask) / gradient_energy(grey_photo, mask)
        diff = linear_to_srgb(render)[mask] - photo[mask] / 255.0
        out["psnr_render_vs_photo"][cam.name] = float(10 * np.log10(1.0 / np.mean(diff ** 2)))
        if albedo is not None:
            out.setdefault("psnr_photo_vs_truth", {})[cam.name] = photo_ceiling(cam, photo, vertices, faces, albedo)
    if albedo is not None:
        out["in_camera_pixels"] = pixel_scores(cameras, vertices, faces, atlas, result.image, albedo, outline_px)
    return out


@dataclass
class Scene:
    cameras: list
    photos: list
    vertices: np.ndarray
    faces: np.ndarray
    atlas: object
    surface: object
    albedo_at_texels: np.ndarray
    truth: Truth
    albedo: object  # points (n,3) -> linear RGB (n,3)

    def bake(self, options: BakeOptions = BakeOptions()):
        return bake(self.vertices, self.faces, self.surface, self.cameras, self.photos, options)

    def score(self, result) -> dict:
        return score(self.cameras, self.photos, self.vertices, self.faces, self.atlas, self.surface, result,
                     self.albedo_at_texels, self.truth, albedo=self.albedo)


def standin_scene(camera_scale: float = 1.0, detail: float = 1.0, resolution: int = 4096, seed: int = 0):
    """The :class:`Scene` of the stand-in:
    the sample's true mesh and its texture cameras (image size times ``camera_scale``) photographing
    :func:`standin_albedo` (features ``detail`` times the sample's size)."""
    from tests.fixtures.texture_scene import face_atlas, face_mesh, texture_cameras

    v, f = face_mesh()
    cams, _ = texture_cameras()
    cams = [scaled_camera(c, camera_scale) for c in cams] if camera_scale != 1.0 else list(cams)

    def albedo(points):
        return standin_albedo(points, detail, seed)

    photos = [render_photo(c, v, f, albedo, seed=seed + k) for k, c in enumerate(cams)]
    atlas = replace(face_atlas(), resolution=resolution)
    surface = rasterize_atlas(atlas, v, f)
    truth = true_visibility(cams, v, f, surface.position, surface.triangle)
    return Scene(cams, photos, v, f, atlas, surface, albedo(surface.position), truth, albedo)


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=4096, help="atlas texels per side")
    ap.add_argument("--cameras", type=float, default=1.0, help="camera image size factor (1: the sample's)")
    ap.add_argument("--detail", type=float, default=1.0, help="size factor of the albedo's fine features")
    args = ap.parse_args()
    print(f"load average {load()}; stand-in albedo (detail x{args.detail}), cameras x{args.cameras}, "
          f"atlas {args.resolution}^2")
    t, c = time.perf_counter(), time.process_time()
    scene = standin_scene(args.cameras, args.detail, args.resolution)
    print(f"scene (photos, atlas texels, true visibility): {time.perf_counter() - t:.1f} s wall, "
          f"{time.process_time() - c:.1f} s CPU; load {load()}")
    for interpolation in ("cubic", "linear"):
        t, c = time.perf_counter(), time.process_time()
        result = scene.bake(BakeOptions(interpolation=interpolation))
        print(f"bake ({interpolation} photo look-ups{', the default' if interpolation == 'cubic' else ''}): "
              f"{time.perf_counter() - t:.1f} s wall, {time.process_time() - c:.1f} s CPU; load {load()}")
        report(scene.score(result))


def report(figures: dict) -> None:
    print(f"texels {figures['texels']}: seen within 60 deg {figures['seen_within_60']}, by one camera only "
          f"{figures['one_camera']}, by none {figures['unseen']}")
    for key, label in (("psnr_seen_60", "PSNR where a camera sees within 60 deg"),
                       ("psnr_one_camera", "PSNR where one camera only sees"), ("psnr_seen_any", "PSNR where seen")):
        target = f" (target >= {TARGETS[key]:.0f})" if key in TARGETS else ""
        print(f"  {label:42s} {figures[key]:6.2f} dB{target}")
    pix = figures["in_camera_pixels"]
    print(f"  the same, rendered into the cameras ({pix['pixels_seen_60']} / {pix['pixels_one_camera']} pixels): "
          f"{pix['psnr_seen_60']:.2f} dB within 60 deg, {pix['psnr_one_camera']:.2f} dB where only that camera sees")
    print(f"  worst 1 % of texels seen within 60 deg carry {100 * figures['error_share_worst_1pct']:.0f} % of "
          "the squared error")
    print(f"  unseen texels not marked as filled: {100 * figures['unseen_not_marked']:.2f} %")
    for name in figures["sharpness"]:
        print(f"  camera {name}: sharpness (gradient energy, render / photo) {figures['sharpness'][name]:.3f} "
              f"(target >= {TARGETS['sharpness']}), re-render vs photo {figures['psnr_render_vs_photo'][name]:.2f} dB, "
              f"the photo itself vs the truth {figures['psnr_photo_vs_truth'][name]:.2f} dB (within 60 deg: "
              "what a bake from it can reach)")


if __name__ == "__main__":
    main()
