"""The texture cameras' undistorted images, resampled with a Lanczos filter instead of COLMAP's bilinear one.

COLMAP's undistorter interpolates bilinearly, and its undistorted cameras sit a fraction of a pixel
off the raw ones (a new principal point, a slightly larger image), so nearly every pixel is a
blend of neighbours: a tent filter over the skin's detail. Measured on the sample's rig with the
generator's detailed albedo (benchmarks/bench_texture_quality.py): the undistorted photos lie
39.0 / 40.5 dB from the truth with bilinear resampling and 40.5 / 41.6 dB with Lanczos, from the
same raw images. The texture images are only ever baked, so they are rewarped here from the raw
images through the same distorted -> undistorted camera pair COLMAP used (same size, same
geometry; the bilinear remap of this module reproduces COLMAP's images to 3 DN). The stereo
images stay COLMAP's: the matchers' figures were measured on them.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import atomic


def undistortion_map(distorted, undistorted) -> tuple[np.ndarray, np.ndarray]:
    """(map_x, map_y) float32 (H,W) for cv2.remap: where in the raw image (pixel centres at integers)
    each undistorted pixel's centre falls, for pycolmap cameras of the same view."""
    w, h = undistorted.width, undistorted.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
    rays = np.ascontiguousarray(undistorted.cam_from_img(np.stack([u.ravel(), v.ravel()], axis=1)))
    rays = np.ascontiguousarray(np.hstack([rays[:, :2], np.ones((len(rays), 1))]))
    xy = distorted.img_from_cam(rays)
    return ((xy[:, 0] - 0.5).reshape(h, w).astype(np.float32), (xy[:, 1] - 0.5).reshape(h, w).astype(np.float32))


def rewarp_texture_images(distorted_sparse: Path, workspace: Path, image_root: Path, names: list[str], *,
                          interpolation: int = cv2.INTER_LANCZOS4) -> None:
    """Overwrite ``workspace/images/<name>`` for each texture image name with a Lanczos resampling
    of ``image_root/<name>`` through the models of ``distorted_sparse`` and ``workspace/sparse``
    (``interpolation``: an OpenCV flag; INTER_LINEAR gives COLMAP's own images back)."""
    import pycolmap

    if not names:
        return
    raw_model = pycolmap.Reconstruction(str(distorted_sparse))
    out_model = pycolmap.Reconstruction(str(Path(workspace) / "sparse"))
    raw_by_name = {im.name: im for im in raw_model.images.values()}
    for image in out_model.images.values():
        if image.name not in names or image.name not in raw_by_name:
            continue
        target = Path(workspace) / "images" / image.name
        theirs = cv2.imread(str(target), cv2.IMREAD_UNCHANGED)
        raw = cv2.imread(str(Path(image_root) / image.name), cv2.IMREAD_UNCHANGED)
        if raw is None or theirs is None:  # a format OpenCV cannot read: keep COLMAP's image
            continue
        raw = _like(raw, theirs)
        if raw is None:
            continue
        mx, my = undistortion_map(raw_model.cameras[raw_by_name[image.name].camera_id], out_model.cameras[image.camera_id])
        if mx.shape != theirs.shape[:2]:
            continue
        warped = cv2.remap(raw, mx, my, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        ok, data = cv2.imencode(target.suffix or ".png", warped)
        if ok:
            atomic.write_bytes(target, data.tobytes())


def _like(raw: np.ndarray, theirs: np.ndarray) -> np.ndarray | None:
    """``raw`` in the bit depth and channels of COLMAP's undistorted image (None if they do not map)."""
    if raw.dtype != theirs.dtype:
        if raw.dtype == np.uint16 and theirs.dtype == np.uint8:
            raw = np.round(raw / 257.0).astype(np.uint8)
        else:
            return None
    channels = lambda a: 1 if a.ndim == 2 else a.shape[2]  # noqa: E731
    if channels(raw) == channels(theirs):
        return raw
    if channels(raw) == 4 and channels(theirs) == 3:
        return np.ascontiguousarray(raw[..., :3])
    if channels(raw) in (3, 4) and channels(theirs) == 1:
        return cv2.cvtColor(raw[..., :3], cv2.COLOR_BGR2GRAY)
    if channels(raw) == 1 and channels(theirs) == 3:
        return cv2.cvtColor(raw, cv2.COLOR_GRAY2BGR)
    return None
