"""Pictures for the quality report: depth maps, point spacing, errors and coverage (PNG bytes)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

from ..evaluate.heatmap import cloud_heatmap, colourise

THUMB_WIDTH = 360


def png(img: np.ndarray) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


def thumbnail(img: np.ndarray, width: int = THUMB_WIDTH, nearest: bool = True) -> np.ndarray:
    h, w = img.shape[:2]
    size = (width, max(1, round(h * width / w)))
    return cv2.resize(img, size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def depth_picture(depth: np.ndarray, lo: float, hi: float) -> bytes:
    """Depth (mm) as colour, near blue to far red over [lo, hi]; black where the matcher gave none."""
    valid = depth > 0
    return png(thumbnail(colourise(np.where(valid, depth - lo, 0), valid, max(hi - lo, 1e-6))))


def coverage_picture(grey: np.ndarray, matched: np.ndarray, meshed: np.ndarray) -> bytes:
    """The image dimmed; green where the mesh covers matched pixels, red where matched pixels have
    no mesh (trimmed away), blue where the mesh fills what no matcher saw."""
    base = cv2.cvtColor((grey * 0.5).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    colours = {(True, True): (60, 200, 60), (True, False): (40, 40, 230), (False, True): (230, 120, 40)}
    for (m, s), bgr in colours.items():
        sel = (matched == m) & (meshed == s)
        base[sel] = (0.5 * base[sel] + 0.5 * np.array(bgr)).astype(np.uint8)
    return png(thumbnail(base, nearest=False))


def front_frame(up: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Rows: right, up, towards the viewer; for a front view of the subject from the rig's side."""
    up = up / np.linalg.norm(up)
    back = -(forward - up * (forward @ up))
    back /= np.linalg.norm(back)
    return np.stack([np.cross(up, back), up, back])


def front_heatmap(points: np.ndarray, values: np.ndarray, frame: np.ndarray, max_value: float) -> bytes:
    """Front view of points coloured by a value in mm (0 blue .. ``max_value`` red)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "view.png"
        cloud_heatmap(path, np.asarray(points) @ frame.T, np.asarray(values), max_mm=max_value, size=480)
        return path.read_bytes()


def silhouette_pictures(ws, views) -> dict[str, bytes]:
    """Each saved silhouette (the ``hull`` stage's) over its image: background tinted, outline drawn,
    so a silhouette that cuts into the subject shows at a glance. None when the frame has no hull."""
    from ..volume.silhouettes import overlay
    from ..volume.stage import saved_silhouette
    from ..volume.workspace import read_image

    out = {}
    for view in views:
        sil = saved_silhouette(ws, view.name)
        if sil is not None:
            out[f"silhouette {Path(view.name).stem}"] = png(thumbnail(overlay(read_image(ws, view.name), sil),
                                                                      nearest=False))
    return out
