"""Fused point clouds in COLMAP's files: ``fused.ply`` (x y z nx ny nz red green blue) and
``fused.ply.vis`` (uint64 point count, then per point a uint32 count and uint32 image indices).

Visibility is held as CSR arrays (``vis_offsets`` (N+1,), ``vis_images`` (M,)), so filtering a
million points never loops in Python. Image indices follow COLMAP's: positions in the model's
images sorted by image id.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from .. import atomic
from ..errors import WorkspaceError

_PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                       ("red", "u1"), ("green", "u1"), ("blue", "u1")])


@dataclass
class FusedCloud:
    xyz: np.ndarray  # (N, 3) float64 mm
    normals: np.ndarray  # (N, 3) float64, unit
    colors: np.ndarray  # (N, 3) uint8
    vis_offsets: np.ndarray  # (N + 1,) int64
    vis_images: np.ndarray  # (M,) uint32 image indices

    def __len__(self) -> int:
        return len(self.xyz)

    def select(self, keep: np.ndarray) -> "FusedCloud":
        """The points where ``keep`` (bool (N,) or indices) holds, visibility included."""
        idx = np.nonzero(keep)[0] if np.asarray(keep).dtype == bool else np.asarray(keep, dtype=np.int64)
        counts = np.diff(self.vis_offsets)[idx]
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        starts = self.vis_offsets[idx]
        gather = np.repeat(starts - offsets[:-1], counts) + np.arange(offsets[-1])
        return FusedCloud(self.xyz[idx], self.normals[idx], self.colors[idx], offsets, self.vis_images[gather])

    def visibility_counts(self) -> np.ndarray:
        return np.diff(self.vis_offsets)

    def point_of_each_view(self) -> np.ndarray:
        """(M,) the point index each entry of ``vis_images`` belongs to."""
        return np.repeat(np.arange(len(self)), self.visibility_counts())


@njit(cache=True)
def _parse_vis(words, n):
    offsets = np.empty(n + 1, dtype=np.int64)
    offsets[0] = 0
    pos = 0
    for i in range(n):
        if pos >= words.size:
            return offsets, -1
        offsets[i + 1] = offsets[i] + words[pos]
        pos += 1 + words[pos]
    return offsets, pos


def read_vis(path: str | Path, expected: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 8:
        raise WorkspaceError("truncated visibility file (no point count)", file=path)
    n = int(np.frombuffer(data, "<u8", 1)[0])
    if expected is not None and n != expected:
        raise WorkspaceError(f"holds {n} points but the cloud has {expected}", file=path, field="point count")
    words = np.frombuffer(data, "<u4", offset=8)
    offsets, end = _parse_vis(words, n)
    if end < 0 or end != words.size:
        raise WorkspaceError("truncated or over-long visibility file", file=path)
    # drop each point's count word: entry j of point i sits at offsets[i] + i + 1 + j
    owner = np.repeat(np.arange(n), np.diff(offsets))
    return offsets, words[np.arange(offsets[-1]) + owner + 1].copy()


def vis_bytes(offsets: np.ndarray, images: np.ndarray) -> bytes:
    n = len(offsets) - 1
    counts = np.diff(offsets)
    words = np.empty(n + len(images), dtype="<u4")
    count_pos = offsets[:-1] + np.arange(n)
    words[count_pos] = counts
    mask = np.ones(len(words), dtype=bool)
    mask[count_pos] = False
    words[mask] = images
    return np.uint64(n).tobytes() + words.tobytes()


def read_fused(path: str | Path) -> FusedCloud:
    """``fused.ply`` and its ``.vis`` beside it (as COLMAP's stereo fusion writes them)."""
    from ..meshio import read_ply

    path = Path(path)
    if not path.is_file():
        raise WorkspaceError("fused point cloud does not exist", file=path)
    v = read_ply(path).get("vertex", {})
    missing = [k for k in ("x", "y", "z", "nx", "ny", "nz") if k not in v]
    if missing:
        raise WorkspaceError(f"expected a fused cloud with normals, property {missing[0]!r} is missing", file=path,
                             field=missing[0])
    n = len(v["x"])
    xyz = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    normals = np.stack([v["nx"], v["ny"], v["nz"]], axis=1).astype(np.float64)
    colors = (np.stack([v["red"], v["green"], v["blue"]], axis=1).astype(np.uint8) if "red" in v
              else np.full((n, 3), 128, np.uint8))
    vis = Path(f"{path}.vis")
    offsets, images = read_vis(vis, n) if vis.is_file() else (np.zeros(n + 1, np.int64), np.zeros(0, np.uint32))
    return FusedCloud(xyz, normals, colors, offsets, images)


def write_fused(path: str | Path, cloud: FusedCloud) -> Path:
    """Write ``path`` and ``path.vis``, each atomically; the .vis first, so a complete .ply always has
    its visibility beside it."""
    path = Path(path)
    rec = np.empty(len(cloud), dtype=_PLY_DTYPE)
    for i, k in enumerate("xyz"):
        rec[k] = cloud.xyz[:, i]
        rec["n" + k] = cloud.normals[:, i]
    for i, k in enumerate(("red", "green", "blue")):
        rec[k] = cloud.colors[:, i]
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(cloud)}"]
    head += [f"property float {k}" for k in ("x", "y", "z", "nx", "ny", "nz")]
    head += [f"property uchar {k}" for k in ("red", "green", "blue")]
    atomic.write_bytes(f"{path}.vis", vis_bytes(cloud.vis_offsets, cloud.vis_images))
    return atomic.write_bytes(path, ("\n".join(head) + "\nend_header\n").encode("ascii") + rec.tobytes())
