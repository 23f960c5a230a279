"""Image arithmetic for the bake: sRGB <-> linear, bilinear sampling, box filters (numpy only)."""
from __future__ import annotations

import numpy as np


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0,1] -> linear light (IEC 61966-2-1), float32."""
    s = np.asarray(srgb, dtype=np.float32)
    return np.where(s <= 0.04045, s / 12.92, ((s + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear light -> sRGB-encoded values in [0,1] (clipped), float32.

    Each branch is evaluated only where it applies, in place (a 4096² atlas is 50M values: the
    power of the dark texels and the temporaries of both branches were most of the cost); the
    arithmetic per value is the same float32 as evaluating both and selecting."""
    x = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    dark = x <= np.float32(0.0031308)
    out = np.power(x, np.float32(1 / 2.4), out=np.empty_like(x), where=~dark)
    np.multiply(out, np.float32(1.055), out=out, where=~dark)
    np.subtract(out, np.float32(0.055), out=out, where=~dark)
    np.multiply(x, np.float32(12.92), out=out, where=dark)
    return out


_LUT8 = srgb_to_linear(np.arange(256, dtype=np.float32) / 255.0)


def photo_to_linear(photo: np.ndarray) -> np.ndarray:
    """(H,W,3) uint8 sRGB photo -> (H,W,3) float32 linear light (lookup table, no per-pixel power)."""
    photo = np.asarray(photo)
    if photo.dtype == np.uint8:
        return _LUT8[photo]
    return srgb_to_linear(photo)


def srgb_to_uint8(linear: np.ndarray) -> np.ndarray:
    """Linear light -> 8-bit sRGB, rounded."""
    return np.round(linear_to_srgb(linear) * 255.0).astype(np.uint8)


def bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample (H,W) or (H,W,C) ``image`` at image points uv (k,2) (pixel centres at +0.5).

    Points outside the image take the nearest edge value; returns (k,) or (k,C) float32.
    """
    h, w = image.shape[:2]
    flat = np.asarray(image).reshape(h * w, -1)
    x = np.clip(uv[:, 0] - 0.5, 0.0, w - 1.0)
    y = np.clip(uv[:, 1] - 0.5, 0.0, h - 1.0)
    x0 = np.minimum(x.astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(y.astype(np.int64), max(h - 2, 0))
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    # Flat indices of the four neighbours: one gather each from the (H*W, C) view.
    i00 = y0 * w + x0
    right, down = int(w > 1), w * int(h > 1)
    top = np.asarray(flat[i00], dtype=np.float32)
    top += (flat[i00 + right] - top) * fx
    bottom = np.asarray(flat[i00 + down], dtype=np.float32)
    bottom += (flat[i00 + down + right] - bottom) * fx
    top += (bottom - top) * fy
    return top[:, 0] if image.ndim == 2 else top


def _keys_weights(t: np.ndarray) -> np.ndarray:
    """(k,4) Catmull-Rom (Keys, a = -1/2) weights of the taps at -1, 0, 1, 2 for offsets t (k,) in [0,1)."""
    t2, t3 = t * t, t * t * t
    return np.stack([-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0,
                     -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2], axis=1).astype(np.float32)


BICUBIC_CHUNK = 32768  # points per pass: the passes' buffers (~2 MB) stay in cache between the 16 taps


def bicubic(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample (H,W) or (H,W,C) ``image`` at image points uv (k,2) (pixel centres at +0.5) with the
    Catmull-Rom cubic, which passes through the pixel values and keeps their detail between them
    far better than bilinear interpolation (a tent filter that blurs half a pixel on average).
    Taps outside the image take the nearest edge value; returns (k,) or (k,C) float32."""
    h, w = image.shape[:2]
    flat = np.asarray(image).reshape(h * w, -1).astype(np.float32, copy=False)  # uint8 -> float32 is exact
    out = np.empty((len(uv), flat.shape[1]), np.float32)
    # in chunks of points: each point's arithmetic is the same, its 16 taps' temporaries are reused
    # while still in cache instead of streaming millions of them through memory once per tap
    for s in range(0, len(uv), BICUBIC_CHUNK):
        _bicubic_into(flat, h, w, uv[s:s + BICUBIC_CHUNK], out[s:s + BICUBIC_CHUNK])
    return out[:, 0] if image.ndim == 2 else out


def _bicubic_into(flat: np.ndarray, h: int, w: int, uv: np.ndarray, out: np.ndarray) -> None:
    x = np.clip(uv[:, 0] - 0.5, 0.0, w - 1.0)
    y = np.clip(uv[:, 1] - 0.5, 0.0, h - 1.0)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    wx, wy = _keys_weights((x - x0).astype(np.float32)), _keys_weights((y - y0).astype(np.float32))
    out.fill(0.0)
    cols = [np.clip(x0 + d, 0, w - 1) for d in (-1, 0, 1, 2)]
    # the 16 taps are gathers each: reuse the buffers (no temporaries), same arithmetic
    line, tap, index, row = np.empty_like(out), np.empty_like(out), np.empty_like(x0), np.empty_like(y0)
    for j, dy in enumerate((-1, 0, 1, 2)):
        np.multiply(np.clip(y0 + dy, 0, h - 1, out=row), w, out=row)
        line.fill(0.0)
        for i in range(4):
            np.take(flat, np.add(row, cols[i], out=index), axis=0, out=tap, mode="clip")  # in range already
            line += np.multiply(tap, wx[:, i:i + 1], out=tap)
        out += np.multiply(line, wy[:, j:j + 1], out=line)


def box_mean(image: np.ndarray, radius: int) -> np.ndarray:
    """Mean over a (2r+1)^2 window (edge-clamped), by a summed-area table; (H,W) float64."""
    img = np.asarray(image, dtype=np.float64)
    r = int(radius)
    padded = np.pad(img, r + 1, mode="edge")
    sat = padded.cumsum(axis=0).cumsum(axis=1)
    k = 2 * r + 1
    h, w = img.shape
    total = sat[k:k + h, k:k + w] - sat[0:h, k:k + w] - sat[k:k + h, 0:w] + sat[0:h, 0:w]
    return total / (k * k)


def laplacian_energy(grey: np.ndarray, radius: int) -> np.ndarray:
    """Local sharpness: mean squared 4-neighbour Laplacian over a (2r+1)^2 window, (H,W)."""
    g = np.pad(np.asarray(grey, dtype=np.float64), 1, mode="edge")
    lap = 4 * g[1:-1, 1:-1] - g[:-2, 1:-1] - g[2:, 1:-1] - g[1:-1, :-2] - g[1:-1, 2:]
    return box_mean(lap * lap, radius)


def erode_distance(mask: np.ndarray, steps: int) -> np.ndarray:
    """(H,W) uint8: how many 3x3 erosions each True pixel survives, up to ``steps`` (a chamfer
    distance to the nearest False pixel, counted in pixels)."""
    dist = np.zeros(mask.shape, dtype=np.uint8)
    current = np.asarray(mask, dtype=bool).copy()
    for _ in range(steps):
        dist += current
        p = np.pad(current, 1, constant_values=False)
        current = current & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:] \
            & p[:-2, :-2] & p[:-2, 2:] & p[2:, :-2] & p[2:, 2:]
        if not current.any():
            break
    return dist


def detail_gain(linear: np.ndarray, inside: np.ndarray, radius: int = 3, floor_quantile: float = 0.1,
                noise_margin: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """How much of the local detail stands above the noise: ((H,W) float32 gain in [0,1], (H,W,3)
    Laplacian B_xx + B_yy of ``linear``).

    The local detail energy E is the squared Laplacian of the grey image over a (2r+1)^2 window;
    the noise's energy N is ``noise_margin`` times that of the flattest ``floor_quantile`` of the
    ``inside`` pixels (the subject; on skin the flattest windows are mostly noise, and the
    flattest tenth of 7x7 windows of pure noise lies well below its mean energy, so twice it
    bounds the mean from above: pure noise gets no gain); the gain is the Wiener-like (E - N) / E,
    0 outside ``inside``."""
    img = np.asarray(linear, dtype=np.float32)
    p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    lap = (p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:]) - 4 * img
    energy = box_mean((lap.mean(axis=2) ** 2).astype(np.float64), radius)
    if not inside.any():
        return np.zeros(img.shape[:2], np.float32), lap
    flat = energy[inside]
    noise = noise_margin * float(np.quantile(flat[::max(1, len(flat) // 100_000)], floor_quantile))  # a sample will do
    gain = np.where(inside, np.clip(1.0 - noise / np.maximum(energy, 1e-30), 0.0, 1.0), 0.0).astype(np.float32)
    return gain, lap


def aperture_correct(linear: np.ndarray, gain: np.ndarray, lap: np.ndarray, aperture: float = 1.0) -> np.ndarray:
    """Undo, to second order, the blur of each pixel integrating light over its area.

    A pixel that integrates over a box ``aperture`` pixels wide blurs the image along each axis by
    a kernel of variance aperture^2 / 12, i.e. ``B = I + (aperture^2 / 24) I''`` to second order; so
    ``I ~ B - (aperture^2 / 24) (B_xx + B_yy)`` (the kernel [-a, 1 + 2a, -a] per axis, a =
    aperture^2 / 24). The bake wants the surface's colour at a point, not averaged over a pixel.
    The correction also lifts the noise, so it is applied in proportion to ``gain`` (how far the
    detail stands above the noise, :func:`detail_gain`, which also gives ``lap``). (H,W,3) float32."""
    if aperture <= 0:
        return linear
    img = np.asarray(linear, dtype=np.float32)
    return np.maximum(img - np.float32(aperture * aperture / 24.0) * gain[..., None] * lap, 0.0)
