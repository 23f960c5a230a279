"""Per-image silhouettes: where the subject may be. Conservative by construction.

A silhouette that is too small carves true surface out of the visual hull, and nothing later
can bring it back; one that is too large only makes the hull looser. So every step here errs
towards foreground: a low threshold on the brightest channel, more dilation than erosion, holes
filled. Three sources:

- ``threshold``: a dark backdrop (face and body rigs, Middlebury's dino). The default threshold is
  derived from each image's own histogram (see :func:`backdrop_threshold`); Middlebury's recipe
  for the dino is ``threshold=0.19, dilate_px=10, erode_px=7``.
- ``masks``: a folder in COLMAP's mask convention, ``<folder>/<image name>.png``, 0 = background.
  An image without a mask file gets no silhouette (it carves nothing).
- ``none``: no silhouettes; the hull is then only the volume the cameras see.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import BridgeError

SOURCES = ("threshold", "masks", "none")


@dataclass(frozen=True, kw_only=True)
class SilhouetteOptions:
    source: str = "threshold"
    threshold: float | None = None  # on the brightest channel, 0..1; None: from each image's histogram
    dilate_px: int = 10
    erode_px: int = 7
    fill_holes: bool = True
    mask_dir: str | None = None  # for source="masks"

    def validate(self) -> None:
        if self.source not in SOURCES:
            raise BridgeError(f"unknown silhouette source {self.source!r}, expected one of {', '.join(SOURCES)}",
                              field="silhouettes.source")
        if self.threshold is not None and not 0.0 < self.threshold < 1.0:
            raise BridgeError(f"threshold {self.threshold} must lie strictly between 0 and 1", field="silhouettes.threshold")
        if self.dilate_px < 0 or self.erode_px < 0:
            raise BridgeError("dilate_px and erode_px must be >= 0", field="silhouettes.dilate_px")
        if self.erode_px > self.dilate_px:
            raise BridgeError(f"erode_px ({self.erode_px}) above dilate_px ({self.dilate_px}) would shrink the "
                              "silhouette: not conservative", field="silhouettes.erode_px")
        if self.source == "masks" and not self.mask_dir:
            raise BridgeError("source 'masks' needs mask_dir", field="silhouettes.mask_dir")


def brightness(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 in 0..1: the brightest channel (a subject bright in any channel is foreground)."""
    img = np.asarray(image)
    scale = float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else 1.0
    grey = img.max(axis=2) if img.ndim == 3 else img
    return grey.astype(np.float32) / scale


def backdrop_threshold(grey: np.ndarray) -> float:
    """A threshold just above a dark backdrop, from the image's own histogram.

    Otsu's split separates backdrop from subject; the threshold is twice the 90th percentile of
    what falls below it plus two grey levels, so that sensor noise and a faintly textured cloth stay
    background while the subject's dark limbs and shadows (lit at grazing angles) stay foreground.
    It never exceeds three quarters of Otsu's split.
    """
    g8 = np.clip(grey * 255.0 + 0.5, 0, 255).astype(np.uint8)
    otsu, _ = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    # Otsu's threshold is the top of the dark class; the split lies halfway to the next grey level
    # present (the same on a noisy image, but on a clean two-level one it is not the backdrop's value)
    above = g8[g8 > otsu]
    otsu = (float(otsu) + (float(above.min()) if above.size else float(otsu))) / 2.0 / 255.0
    back = grey[grey <= otsu]
    if back.size == 0:
        return 0.75 * otsu
    top = float(np.percentile(back, 90))
    return float(min(2.0 * top + 2.0 / 255.0, 0.75 * otsu))


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Background regions that do not reach the image border become foreground."""
    m = mask.astype(np.uint8)
    h, w = m.shape
    flood = np.pad(m, 1, constant_values=0)
    ff_mask = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(flood, ff_mask, (0, 0), 2)
    return flood[1:-1, 1:-1] != 2


def threshold_silhouette(image: np.ndarray, options: SilhouetteOptions = SilhouetteOptions()) -> np.ndarray:
    """(H, W) bool silhouette of a subject in front of a dark backdrop."""
    grey = brightness(image)
    thr = options.threshold if options.threshold is not None else backdrop_threshold(grey)
    mask = (grey > thr).astype(np.uint8)
    if options.dilate_px:
        mask = cv2.dilate(mask, _disc(options.dilate_px))
    if options.erode_px:
        # outside the frame counts as foreground, so erosion does not eat a subject cut by the border
        mask = cv2.erode(mask, _disc(options.erode_px), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    sil = mask.astype(bool)
    return fill_holes(sil) if options.fill_holes else sil


def mask_path(mask_dir: str | Path, image_name: str) -> Path:
    """COLMAP's convention: the mask of ``images/a/b.png`` is ``<mask_dir>/a/b.png.png``."""
    return Path(mask_dir) / f"{image_name}.png"


def read_mask(path: str | Path, shape: tuple[int, int]) -> np.ndarray:
    path = Path(path)
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise BridgeError("cannot be read as an image", file=path)
    if m.ndim == 3:
        m = m.max(axis=2)
    if m.shape != tuple(shape):
        raise BridgeError(f"mask is {m.shape[1]}x{m.shape[0]}, its image is {shape[1]}x{shape[0]}", file=path)
    return m != 0


def silhouettes(images: dict[str, np.ndarray], options: SilhouetteOptions = SilhouetteOptions()
                ) -> dict[str, np.ndarray | None]:
    """Image name -> (H, W) bool silhouette, or None where the image has none."""
    options.validate()
    out: dict[str, np.ndarray | None] = {}
    for name, image in images.items():
        if options.source == "none":
            out[name] = None
        elif options.source == "masks":
            p = mask_path(options.mask_dir, name)
            out[name] = read_mask(p, image.shape[:2]) if p.is_file() else None
        else:
            out[name] = threshold_silhouette(image, options)
    return out


def touches_border(silhouette: np.ndarray) -> bool:
    """True when the subject runs off the image: the hull must not carve what lies beyond the frame."""
    s = silhouette
    return bool(s[0].any() or s[-1].any() or s[:, 0].any() or s[:, -1].any())


def overlay(image: np.ndarray, silhouette: np.ndarray | None) -> np.ndarray:
    """(H, W, 3) uint8 BGR picture: background dimmed and tinted blue, the silhouette's outline in yellow."""
    img = np.asarray(image)
    scale = 255.0 / float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else 255.0
    bgr = (img.astype(np.float32) * scale).clip(0, 255).astype(np.uint8)
    if bgr.ndim == 2:
        bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
    if silhouette is None:
        return bgr
    out = bgr.copy()
    back = ~silhouette
    tint = np.array([160, 60, 0], np.float32)
    out[back] = (0.45 * out[back] + 0.55 * tint).astype(np.uint8)
    contours, _ = cv2.findContours(silhouette.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    thickness = max(1, round(max(img.shape[:2]) / 500))
    cv2.drawContours(out, contours, -1, (0, 230, 255), thickness)
    return out
