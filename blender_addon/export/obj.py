"""Wavefront OBJ + MTL writer for a textured triangle mesh."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import atomic


def _rows(fmt: str, values: np.ndarray) -> str:
    """Format every row of a 2D array with one %-format call (no Python loop over rows)."""
    values = np.asarray(values)
    return (fmt * len(values)) % tuple(values.ravel().tolist()) if len(values) else ""


def obj_text(vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, uv_faces: np.ndarray, *,
             normals: np.ndarray | None = None, material: str = "texture", mtl_name: str | None = None,
             comments: tuple[str, ...] = ()) -> str:
    """OBJ text: v (n,3), vt (p,2) with v up, optional vn (n,3); faces (m,3) into v (and vn), uv_faces (m,3) into vt."""
    head = "# colmap-bridge textured mesh\n" + "".join(f"# {c}\n" for c in comments)
    if mtl_name:
        head += f"mtllib {mtl_name}\n"
    parts = [head, _rows("v %.6f %.6f %.6f\n", vertices), _rows("vt %.7f %.7f\n", uv)]
    f = np.asarray(faces, np.int64) + 1
    t = np.asarray(uv_faces, np.int64) + 1
    if normals is not None:
        parts.append(_rows("vn %.5f %.5f %.5f\n", normals))
        corners = np.stack([f, t, f], axis=2).reshape(len(f), 9)
        fmt = "f %d/%d/%d %d/%d/%d %d/%d/%d\n"
    else:
        corners = np.stack([f, t], axis=2).reshape(len(f), 6)
        fmt = "f %d/%d %d/%d %d/%d\n"
    parts.append(f"usemtl {material}\ns 1\n")
    parts.append(_rows(fmt, corners))
    return "".join(parts)


def mtl_text(material: str, texture: str) -> str:
    """A material that shows the texture as is: white diffuse and ambient, no specular, illum 1."""
    return (f"newmtl {material}\nKa 1.000 1.000 1.000\nKd 1.000 1.000 1.000\nKs 0.000 0.000 0.000\n"
            f"d 1.0\nillum 1\nmap_Ka {texture}\nmap_Kd {texture}\n")


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, uv_faces: np.ndarray, *,
              texture: str, normals: np.ndarray | None = None, material: str = "texture",
              comments: tuple[str, ...] = ()) -> tuple[Path, Path]:
    """Write ``path`` (.obj) and its .mtl beside it; ``texture`` is the image path relative to the .mtl."""
    path = Path(path)
    mtl = path.with_suffix(".mtl")
    atomic.write_text(mtl, mtl_text(material, texture))
    atomic.write_text(path, obj_text(vertices, faces, uv, uv_faces, normals=normals, material=material,
                                     mtl_name=mtl.name, comments=comments))
    return path, mtl
