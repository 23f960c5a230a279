"""Shared, cached inputs of the texturing and export tests (the face sample, its atlas, one bake).

Expensive products are cached twice: in this process (functools.cache, so several test modules
share one bake) and under build/test-cache/ keyed by the inputs' content, so a rerun skips the
~10 s workspace import and the ~30 s xatlas run.
"""
from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "face_rig"
CACHE = REPO / "build" / "test-cache"
ATLAS_RESOLUTION = 1024


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p)
    return h.hexdigest()[:12]


def _sources(folder: Path) -> bytes:
    return b"".join(p.read_bytes() for p in sorted(folder.rglob("*.py")))


@functools.cache
def face_workspace() -> Path:
    """The sample's undistorted COLMAP workspace (import_rig), rebuilt when the sample or importer changes."""
    from colmap_bridge import import_rig

    key = _digest((SAMPLE / "sample.json").read_bytes(), _sources(REPO / "colmap_bridge" / "colmap_model"),
                  _sources(REPO / "colmap_bridge" / "calibration"))
    ws = CACHE / f"face_ws-{key}"
    if not (ws / "workspace.json").is_file():
        import_rig(SAMPLE, ws)
    return ws


@functools.cache
def face_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth mesh of the sample (world mm)."""
    from colmap_bridge.meshio import read_mesh
    from samples.generator.ground_truth import ensure_ground_truth

    gt = ensure_ground_truth(SAMPLE)
    return read_mesh(gt / "ground_truth" / "frame_000" / "mesh.ply")


@functools.cache
def face_atlas(resolution: int = ATLAS_RESOLUTION, padding: int = 2):
    """xatlas atlas of the ground-truth mesh, cached as .npz keyed by mesh, options and xatlas version."""
    import xatlas  # noqa: F401 (version in the key)
    from importlib.metadata import version

    from blender_addon.texturing.atlas import Atlas, AtlasOptions, make_atlas

    v, f = face_mesh()
    key = _digest(v.tobytes(), f.tobytes(), f"{resolution}-{padding}-{version('xatlas')}".encode(),
                  (REPO / "blender_addon" / "texturing" / "atlas.py").read_bytes())
    path = CACHE / f"face_atlas-{key}.npz"
    if path.is_file():
        z = np.load(path)
        return Atlas(vertex_map=z["vertex_map"], faces=z["faces"], uv=z["uv"], resolution=int(z["resolution"]))
    atlas = make_atlas(v, f, AtlasOptions(resolution=resolution, padding=padding))
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{path.name}")
    with open(tmp, "wb") as fh:
        np.savez(fh, vertex_map=atlas.vertex_map, faces=atlas.faces, uv=atlas.uv, resolution=atlas.resolution)
    tmp.replace(path)
    return atlas


@functools.cache
def texture_cameras():
    from blender_addon.texturing.cameras import load_cameras, read_photo

    cams = load_cameras(face_workspace(), role="texture")
    return cams, [read_photo(c) for c in cams]


@functools.cache
def face_surface(resolution: int = ATLAS_RESOLUTION):
    from dataclasses import replace

    from blender_addon.texturing.atlas import rasterize_atlas

    v, f = face_mesh()
    atlas = replace(face_atlas(), resolution=resolution)  # same charts, another texel size
    return atlas, rasterize_atlas(atlas, v, f)


@functools.cache
def face_bake():
    """(atlas, surface, cameras, photos, BakeResult with samples) at ATLAS_RESOLUTION, default options."""
    from blender_addon.texturing.bake import bake

    v, f = face_mesh()
    atlas, surface = face_surface()
    cams, photos = texture_cameras()
    return atlas, surface, cams, photos, bake(v, f, surface, cams, photos, keep_samples=True)


def bridge_camera(cam):
    """The bridge's CalibratedCamera for an add-on PinholeCamera (to use the bridge's numba z-buffer)."""
    from colmap_bridge.calibration.camera import CalibratedCamera

    return CalibratedCamera(name=cam.name, width=cam.width, height=cam.height, fx=cam.K[0, 0], fy=cam.K[1, 1],
                            cx=cam.K[0, 2], cy=cam.K[1, 2], rotation=cam.R, translation=cam.t)
