"""Binary PLY writer: vertices with optional normals and 8-bit colours, triangle faces."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import TexturingError
from . import atomic


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, *, normals: np.ndarray | None = None,
              colors: np.ndarray | None = None, comments: tuple[str, ...] = ()) -> bytes:
    """Little-endian binary PLY: x y z [nx ny nz] [red green blue] (float32, uint8) and uchar/int faces."""
    v = np.asarray(vertices, np.float32)
    f = np.asarray(faces, np.int64)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if colors is not None:
        c = np.asarray(colors)
        if c.dtype != np.uint8 or c.shape != (len(v), 3):
            raise TexturingError(f"colors {c.dtype} {c.shape} but expected uint8 (n,3)", field="colors")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vert = np.empty(len(v), dtype=fields)
    vert["x"], vert["y"], vert["z"] = v[:, 0], v[:, 1], v[:, 2]
    if normals is not None:
        n = np.asarray(normals, np.float32)
        vert["nx"], vert["ny"], vert["nz"] = n[:, 0], n[:, 1], n[:, 2]
    if colors is not None:
        vert["red"], vert["green"], vert["blue"] = c[:, 0], c[:, 1], c[:, 2]
    face = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"], face["i"] = 3, f
    names = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", *[f"comment {c}" for c in comments],
              f"element vertex {len(v)}", *[f"property {names[t]} {n}" for n, t in fields],
              f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray, **kwargs) -> Path:
    """Write a binary PLY atomically (see :func:`ply_bytes`)."""
    return atomic.write_bytes(path, ply_bytes(vertices, faces, **kwargs))
