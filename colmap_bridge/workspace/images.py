"""How the matchers see a workspace image: its size, its grey levels and where its pixels sit.

Size: with ``max_image_size`` (longest side, px; None = full size) an image is shrunk with
INTER_AREA to ``matching_size`` and its view's K scaled per axis (:meth:`View.scaled`). Every
matcher loads through :func:`load_view`, so their maps share one size by construction, and fusion,
meshing, evaluation and the report get the same size from :func:`matching_size`.

Pixel positions: the dense maps index rays by integer pixel, K^-1 (col, row, 1), while pixel
(col, row) of an image holds the surface at (col + 0.5, row + 0.5). A matcher either shifts the
image by half a pixel (:func:`shift_half_pixel`, PatchMatch: index = position for the content too,
so reference and source agree whatever the local scale between them) or works in array indices
with :attr:`View.K_index` and maps back (seed-and-grow's rectification).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import WorkspaceError
from .view import View


def matching_size(width: int, height: int, max_image_size: int | None) -> tuple[int, int]:
    """(width, height) an image is matched at: unchanged unless its longest side exceeds ``max_image_size``."""
    if max_image_size is None or max(width, height) <= max_image_size:
        return width, height
    scale = max_image_size / max(width, height)
    return round(width * scale), round(height * scale)


def read_grey(path: str | Path) -> np.ndarray:
    """(H, W) uint8 grey levels of an image file."""
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise WorkspaceError("cannot read the undistorted image", file=path)
    return grey


def resize_grey(grey: np.ndarray, width: int, height: int) -> np.ndarray:
    if grey.shape == (height, width):
        return grey
    return cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)


def load_view(view: View, path: str | Path, max_image_size: int | None) -> View:
    """``view`` at its matching size with its grey image (float32, 0..255) loaded from ``path``."""
    grey = read_grey(path)
    if grey.shape != (view.height, view.width):
        raise WorkspaceError(f"image is {grey.shape[1]}x{grey.shape[0]} but its camera in the sparse model is "
                             f"{view.width}x{view.height}", file=path, field="image size")
    w, h = matching_size(view.width, view.height, max_image_size)
    scaled = view.scaled(w, h) if (w, h) != (view.width, view.height) else view
    return View(scaled.name, scaled.K, scaled.R, scaled.t, w, h, scaled.camera, scaled.frame,
                resize_grey(grey, w, h).astype(np.float32))


def shift_half_pixel(image: np.ndarray) -> np.ndarray:
    """The image resampled so that array index (col, row) holds the content at position (col, row)."""
    return cv2.warpAffine(image, np.float32([[1, 0, 0.5], [0, 1, 0.5]]), (image.shape[1], image.shape[0]),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
