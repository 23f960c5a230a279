"""Colour levelling between cameras, fitted where the cameras see the same surface.

Two stages: a global gain and offset per camera and channel (exposure, white balance, black
level), then a smooth per-vertex additive correction per camera (vignetting, light fall-off),
so that blend weights may change abruptly (at occlusions) without showing a seam.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .surface import unique_edges

MAX_FIT_SAMPLES = 400_000


@dataclass(frozen=True)
class Gains:
    """gain (N,3) and offset (N,3) per camera and channel: levelled = gain * colour + offset."""

    gain: np.ndarray
    offset: np.ndarray


def fit_gains(pairs: list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]], n_cameras: int, *,
              gain_prior: float = 1e-3, offset_prior: float = 0.1, seed: int = 0) -> Gains:
    """Least squares over overlapping samples: gain_a c_a + offset_a = gain_b c_b + offset_b.

    pairs: (a, b, colour_a (k,3), colour_b (k,3), weight (k,)) for each camera pair. The gauge
    (overall brightness) is fixed by mean gain 1 and mean offset 0 over the cameras; a small
    pull towards the identity keeps cameras without overlap unchanged. Over the narrow colour
    range of skin a gain and an offset are nearly interchangeable, so offsets carry the stronger
    prior: an exposure or white-balance difference is explained as a gain.
    """
    gain = np.ones((n_cameras, 3))
    offset = np.zeros((n_cameras, 3))
    pairs = [p for p in pairs if len(p[4])]
    if n_cameras < 2 or not pairs:
        return Gains(gain, offset)
    rng = np.random.default_rng(seed)
    total = sum(len(p[4]) for p in pairs)
    for ch in range(3):
        rows, rhs = [], []
        for a, b, ca, cb, w in pairs:
            take = np.arange(len(w))
            if total > MAX_FIT_SAMPLES:
                take = rng.choice(len(w), size=max(1, len(w) * MAX_FIT_SAMPLES // total), replace=False)
            xa, xb, sw = ca[take, ch].astype(np.float64), cb[take, ch].astype(np.float64), np.sqrt(w[take])
            diff = xa - xb
            med = np.median(diff)
            mad = np.median(np.abs(diff - med)) + 1e-6
            keep = np.abs(diff - med) < 4 * 1.4826 * mad  # occlusion mistakes and highlights do not vote
            xa, xb, sw = xa[keep], xb[keep], sw[keep]
            m = np.zeros((len(xa), 2 * n_cameras))
            m[:, a], m[:, n_cameras + a] = xa * sw, sw
            m[:, b], m[:, n_cameras + b] = -xb * sw, -sw
            rows.append(m)
            rhs.append(np.zeros(len(xa)))
        scale = np.sqrt(sum(len(r) for r in rows))
        gauge = np.zeros((2, 2 * n_cameras))
        gauge[0, :n_cameras] = gauge[1, n_cameras:] = scale * 10
        prior = scale * np.sqrt(np.r_[np.full(n_cameras, gain_prior), np.full(n_cameras, offset_prior)])
        a_mat = np.vstack(rows + [gauge, np.diag(prior)])
        b_vec = np.concatenate(rhs + [[scale * 10 * n_cameras, 0.0], np.r_[np.ones(n_cameras), np.zeros(n_cameras)] * prior])
        x = np.linalg.lstsq(a_mat, b_vec, rcond=None)[0]
        gain[:, ch], offset[:, ch] = x[:n_cameras], x[n_cameras:]
    return Gains(gain, offset)


@dataclass(frozen=True)
class MeshLaplacian:
    """Graph Laplacian of a triangle mesh in CSR form: neighbour (2e,) grouped by vertex, row
    starts (n,) and vertex degrees (n,)."""

    neighbour: np.ndarray
    start: np.ndarray
    degree: np.ndarray

    @classmethod
    def of(cls, faces: np.ndarray, n_vertices: int) -> MeshLaplacian:
        e = unique_edges(faces)
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        order = np.argsort(src, kind="stable")
        deg = np.bincount(src, minlength=n_vertices)
        start = np.concatenate([[0], np.cumsum(deg)[:-1]])
        return cls(neighbour=dst[order], start=np.minimum(start, max(len(dst) - 1, 0)), degree=deg.astype(np.float64))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """L x for (n,c) x: degree * x minus the sum over neighbours."""
        if not len(self.neighbour):
            return np.zeros_like(x)
        sums = np.add.reduceat(np.take(x, self.neighbour, axis=0), self.start, axis=0)
        sums[self.degree == 0] = 0.0  # reduceat returns an element, not 0, for empty rows
        return self.degree[:, None] * x - sums


def smooth_field(laplacian: MeshLaplacian, mass: np.ndarray, target: np.ndarray, *, smoothness: float,
                 decay_edges: float, iterations: int = 60, tol: float = 1e-3) -> np.ndarray:
    """Per-vertex field d (n,c) minimising sum mass (d - target)^2 + smoothness |grad d|^2 + eps |d|^2.

    mass: (n,) or (n,c) data weight per vertex (and column); target: (n,c). eps =
    smoothness / decay_edges^2: away from the data the field fades to zero over about
    ``decay_edges`` edges. Conjugate gradients with a Jacobi preconditioner, all columns at once.
    """
    mass = np.asarray(mass, dtype=np.float64)
    mass = np.broadcast_to(mass[:, None] if mass.ndim == 1 else mass, target.shape)
    eps = smoothness / decay_edges**2
    diag = mass + eps

    def a_op(x):
        return diag * x + smoothness * laplacian.apply(x)

    b = mass * target
    precond = 1.0 / (diag + smoothness * laplacian.degree[:, None])
    x = np.where(mass > 0, target, 0.0)  # start from the data: far fewer iterations than from zero
    r = b - a_op(x)
    z = precond * r
    p = z.copy()
    rz = (r * z).sum(axis=0)
    b_norm = np.linalg.norm(b, axis=0) + 1e-30
    for _ in range(iterations):
        ap = a_op(p)
        alpha = rz / np.maximum((p * ap).sum(axis=0), 1e-30)
        x += alpha * p
        r -= alpha * ap
        if (np.linalg.norm(r, axis=0) / b_norm).max() < tol:
            break
        z = precond * r
        rz_new = (r * z).sum(axis=0)
        p = z + (rz_new / np.maximum(rz, 1e-30)) * p
        rz = rz_new
    return x


def scatter_to_vertices(values: np.ndarray, weight: np.ndarray, faces: np.ndarray, triangle: np.ndarray,
                        bary: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Weighted per-vertex means of texel values (k,c): (sum of weights (n,), mean (n,c))."""
    corners = np.asarray(faces)[triangle]
    # Texels just beyond a chart outline carry extrapolated (negative) barycentrics; as weights
    # they could make a vertex's mass negative and the smoothing system indefinite.
    bary = np.clip(bary, 0.0, None)
    bary = bary / np.maximum(bary.sum(axis=1, keepdims=True), 1e-12)
    mass = np.zeros(n_vertices)
    acc = np.zeros((n_vertices, values.shape[1]))
    for k in range(3):
        wk = weight * bary[:, k]
        mass += np.bincount(corners[:, k], weights=wk, minlength=n_vertices)
        for ch in range(values.shape[1]):
            acc[:, ch] += np.bincount(corners[:, k], weights=wk * values[:, ch], minlength=n_vertices)
    mean = np.divide(acc, mass[:, None], out=np.zeros_like(acc), where=mass[:, None] > 0)
    return mass, mean
