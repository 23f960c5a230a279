"""The texture cameras' undistorted images, resampled so that they keep the raw pixels' detail.

COLMAP's undistorter interpolates bilinearly, and its undistorted cameras sit a fraction of a pixel
off the raw ones (the image grows by a few pixels and the principal point moves by half of that),
so nearly every pixel is a blend of neighbours: a tent filter over the skin's detail, half a pixel
wide where the shift is half a pixel. The texture images are only ever baked, so here they are
made again from the raw images: the undistorted texture camera keeps COLMAP's focal lengths and
size but its principal point is moved (by at most half a pixel) to lie a whole number of pixels
from the raw one, so that where the lens distortion is small -- the middle of the image, where the
subject is -- the undistortion is an integer shift that copies pixels; elsewhere a Lanczos filter
interpolates. The sparse model's texture cameras and their images' 2D points are moved with it.
Measured on the sample's rig with the generator's detailed albedo, half size (the photos within
60 deg against the truth; the raw photos are 42.9 dB from it at their own pixel centres):
COLMAP's images 39.0 / 40.5 dB (1C / 2C), Lanczos on COLMAP's cameras 40.5 / 41.6 dB, Lanczos
with the whole-pixel principal points 43.2 / 43.0 dB. The stereo images and cameras stay COLMAP's:
the matchers' figures were measured on them.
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


def whole_pixel_principal_point(undistorted, raw) -> tuple[float, float]:
    """(dx, dy), each within half a pixel: moving the undistorted camera's principal point by it puts
    it a whole number of pixels from the raw camera's."""
    out = []
    for a, b in ((undistorted.principal_point_x, raw.principal_point_x),
                 (undistorted.principal_point_y, raw.principal_point_y)):
        out.append(float(b + np.round(a - b) - a))
    return out[0], out[1]


def rewarp_texture_images(distorted_sparse: Path, workspace: Path, image_root: Path, names: list[str], *,
                          interpolation: int = cv2.INTER_LANCZOS4) -> None:
    """Overwrite ``workspace/images/<name>`` for each texture image name with a Lanczos resampling
    of ``image_root/<name>`` through the models of ``distorted_sparse`` and ``workspace/sparse``,
    after moving those images' cameras to whole-pixel principal points (a camera that also serves
    an image not in ``names`` stays as it is); ``interpolation``: an OpenCV flag."""
    import pycolmap

    if not names:
        return
    raw_model = pycolmap.Reconstruction(str(distorted_sparse))
    out_model = pycolmap.Reconstruction(str(Path(workspace) / "sparse"))
    raw_by_name = {im.name: im for im in raw_model.images.values()}
    sources = {}  # image name -> the raw image in the depth and channels of COLMAP's undistorted one
    for image in out_model.images.values():
        if image.name in names and image.name in raw_by_name:
            theirs = cv2.imread(str(Path(workspace) / "images" / image.name), cv2.IMREAD_UNCHANGED)
            raw = cv2.imread(str(Path(image_root) / image.name), cv2.IMREAD_UNCHANGED)
            if raw is not None and theirs is not None and (raw := _like(raw, theirs)) is not None:
                sources[image.name] = raw  # else a format OpenCV cannot read: COLMAP's image and camera stay
    moved = {}  # camera id -> (dx, dy) its principal point moves
    for image in out_model.images.values():
        cam = out_model.cameras[image.camera_id]
        if image.name not in sources or image.camera_id in moved or cam.model != pycolmap.CameraModelId.PINHOLE:
            continue
        if all(im.name in sources for im in out_model.images.values() if im.camera_id == image.camera_id):
            moved[image.camera_id] = whole_pixel_principal_point(cam, raw_model.cameras[raw_by_name[image.name].camera_id])
    for image in out_model.images.values():
        if image.camera_id in moved:
            shift = np.array(moved[image.camera_id])
            for point in image.points2D:
                point.xy = point.xy + shift
    for cid, (dx, dy) in moved.items():
        cam = out_model.cameras[cid]
        cam.principal_point_x, cam.principal_point_y = cam.principal_point_x + dx, cam.principal_point_y + dy
    if moved:
        out_model.write(str(Path(workspace) / "sparse"))
    for image in out_model.images.values():
        if image.name not in sources:
            continue
        target = Path(workspace) / "images" / image.name
        mx, my = undistortion_map(raw_model.cameras[raw_by_name[image.name].camera_id], out_model.cameras[image.camera_id])
        warped = cv2.remap(sources[image.name], mx, my, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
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
