"""PLY meshes with all their vertex properties, for the mesh steps on .ply files (no Blender).

Blender keeps float32 positions and rebuilds what it exports, so a .ply taken through it loses
double coordinates, normals and any other vertex property. Here a triangle mesh is read with
every vertex property as a numpy record array, the step runs on float64 positions, and
:func:`carry` gives the output's records the input's layout: kept vertices keep their values,
moved or new vertices get new positions and normals, and new vertices take their other values
(colours, quality, ...) from the hole's rim, interpolated over the new triangles.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ReconstructionError
from ..geometry.fairing import harmonic_fill
from ..geometry.smoothing import vertex_normals
from .ply import _FORMATS, check_mesh

_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint", "f4": "float",
          "f8": "double"}
NORMALS = ("nx", "ny", "nz")


@dataclass
class PlyMesh:
    """vertex (n,) records with the file's properties (x, y, z, ...), faces (m,3) int64 triangles,
    the face list's property name and types, and the file's comments."""

    vertex: np.ndarray
    faces: np.ndarray
    index_name: str = "vertex_indices"
    count_type: str = "u1"
    index_type: str = "i4"
    comments: tuple[str, ...] = ()

    @property
    def positions(self) -> np.ndarray:
        return np.stack([self.vertex[c] for c in "xyz"], axis=1).astype(np.float64)


def direct_step_possible(path: str | Path) -> bool:
    """Whether the mesh steps can run on this PLY without Blender: a vertex and a face element
    only, faces a triangle list and nothing else (others go through Blender's importer)."""
    header = check_mesh(path)
    names = [e.name for e in header.elements]
    face = header.element("face")
    return sorted(names) == ["face", "vertex"] and len(face.properties) == 1 and face.properties[0].count_dtype \
        is not None and header.element("vertex").fixed_dtype("<") is not None


def read_ply_mesh(path: str | Path) -> PlyMesh:
    """A triangle-mesh PLY (ascii or binary; see :func:`direct_step_possible`) with every vertex property."""
    header = check_mesh(path)
    path = header.path
    vertex, face = header.element("vertex"), header.element("face")
    index = face.properties[0]
    order = _FORMATS[header.format]
    comments = tuple(line[len("comment "):] for line in _header_text(path, header.data_offset).splitlines()
                     if line.startswith("comment "))
    if order is None:
        lines = path.read_bytes()[header.data_offset:].decode("ascii", errors="replace").splitlines()
        first = header.elements[0].name
        v_lines = lines[:vertex.count] if first == "vertex" else lines[face.count:face.count + vertex.count]
        f_lines = lines[vertex.count:vertex.count + face.count] if first == "vertex" else lines[:face.count]
        table = _ascii_table(path, v_lines, vertex.count, len(vertex.properties), "vertex", np.float64)
        records = np.empty(vertex.count, vertex.fixed_dtype("<"))
        for i, name in enumerate(records.dtype.names):
            records[name] = table[:, i]
        rows = [line.split() for line in f_lines]
        if any(len(r) != 4 or r[0] != "3" for r in rows):
            raise ReconstructionError(path, "faces: expected triangles (3 vertex indices each)")
        faces = _ascii_table(path, f_lines, face.count, 4, "face", np.int64)[:, 1:]
    else:
        data = path.read_bytes()
        offset = header.data_offset
        vertex_dtype = vertex.fixed_dtype(order)
        face_dtype = np.dtype([("n", order + index.count_dtype), ("i", order + index.dtype, (3,))])
        records = faces = None
        for element in header.elements:
            if element.name == "vertex":
                records = np.frombuffer(data, vertex_dtype, count=element.count, offset=offset)
                offset += element.count * vertex_dtype.itemsize
            else:
                table = np.frombuffer(data, face_dtype, count=element.count, offset=offset)
                if element.count and (table["n"] != 3).any():
                    raise ReconstructionError(path, "faces: expected triangles (3 vertex indices each)")
                faces = table["i"].astype(np.int64)
                offset += element.count * face_dtype.itemsize
        records = records.astype(vertex.fixed_dtype("<"))
    if len(faces) and (faces.min() < 0 or faces.max() >= vertex.count):
        raise ReconstructionError(path, f"faces: vertex indices span {faces.min()}..{faces.max()} for "
                                  f"{vertex.count} vertices")
    return PlyMesh(vertex=records, faces=faces.reshape(-1, 3), index_name=index.name, count_type=index.count_dtype,
                   index_type=index.dtype, comments=comments)


def _ascii_table(path: Path, lines: list[str], count: int, width: int, what: str, dtype) -> np.ndarray:
    """``count`` rows of ``width`` numbers from an ascii PLY body, or an error naming the element."""
    if len(lines) < count:
        raise ReconstructionError(path, f"{what}: the header promises {count} lines, the file has {len(lines)} "
                                  "(file truncated)")
    rows = [line.split() for line in lines]
    bad = next((i for i, r in enumerate(rows) if len(r) != width), None)
    if bad is not None:
        raise ReconstructionError(path, f"{what} {bad}: {len(rows[bad])} values, expected {width}")
    try:
        table = np.array(rows, dtype=dtype).reshape(count, width)
    except ValueError as e:
        raise ReconstructionError(path, f"{what}: not a number ({e})") from None
    return table


def _header_text(path: Path, size: int) -> str:
    with open(path, "rb") as fh:
        return fh.read(size).decode("ascii", errors="replace")


def carry(mesh: PlyMesh, positions: np.ndarray, faces: np.ndarray, source: np.ndarray, *,
          moved: bool, between: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None) -> PlyMesh:
    """The output mesh of a step with the input's vertex layout.

    positions (k,3) float64 and faces (f,3) are the step's result; source (k,) the input vertex
    each output vertex is (-1: new). ``moved``: the step changed positions (smoothing), so every
    normal is recomputed; otherwise only new vertices get computed normals. Normals keep the
    input's convention (inward or outward of the winding); values of new vertices other than
    positions and normals are interpolated from the vertices around them (harmonic over the new
    triangles) and rounded for integer properties. ``between`` (output vertices, input vertices
    a and b, fractions t): vertices on the input's edges (hole filling's rim splits), whose values,
    normals included, are interpolated along their edge and stay as given.
    """
    source = np.asarray(source, dtype=np.int64)
    out = np.zeros(len(positions), mesh.vertex.dtype)
    old = source >= 0
    out[old] = mesh.vertex[source[old]]
    names = mesh.vertex.dtype.names
    known = old.copy()
    if between is not None and len(between[0]):
        at, a, b, t = between
        for name in names:
            if name in "xyz":
                continue
            kind = mesh.vertex.dtype[name]
            mixed = (1 - t) * mesh.vertex[name][a].astype(np.float64) + t * mesh.vertex[name][b]
            if kind.kind in "iu":
                info = np.iinfo(kind)
                mixed = np.clip(np.round(mixed), info.min, info.max)
            out[name][at] = mixed.astype(kind)
        if set(NORMALS) <= set(names):
            nrm = np.stack([out[c][at] for c in NORMALS], axis=1).astype(np.float64)
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
            for axis, name in enumerate(NORMALS):
                out[name][at] = nrm[:, axis]
        known[at] = True
    new = np.flatnonzero(~known)
    rest = [n for n in names if n not in "xyz" and n not in NORMALS]
    if rest and len(new):
        values = np.zeros((len(positions), len(rest)))
        for c, name in enumerate(rest):
            values[known, c] = out[name][known]
        is_new = ~known
        around = faces[is_new[faces].any(axis=1)]  # the Laplace rows of new vertices need only these
        filled = harmonic_fill(values, around, new)
        for c, name in enumerate(rest):
            kind = mesh.vertex.dtype[name]
            column = filled[new, c]
            if kind.kind in "iu":
                info = np.iinfo(kind)
                column = np.clip(np.round(column), info.min, info.max)
            out[name][new] = column.astype(kind)
    for axis, name in enumerate("xyz"):
        out[name] = positions[:, axis]
    if set(NORMALS) <= set(names):
        computed = vertex_normals(positions, faces)
        given = np.stack([mesh.vertex[c] for c in NORMALS], axis=1).astype(np.float64)
        if old.any():
            agree = np.einsum("ij,ij->i", computed[old], given[source[old]])
            if agree.sum() < 0:  # the file's normals point against its winding's
                computed = -computed
        redo = np.ones(len(positions), bool) if moved else ~known
        for axis, name in enumerate(NORMALS):
            out[name][redo] = computed[redo, axis]
    return PlyMesh(vertex=out, faces=np.asarray(faces, dtype=np.int64), index_name=mesh.index_name,
                   count_type=mesh.count_type, index_type=mesh.index_type, comments=mesh.comments)


def ply_mesh_bytes(mesh: PlyMesh, comments: tuple[str, ...] = ()) -> bytes:
    """Binary little-endian PLY with the mesh's vertex properties (same names and types) and its triangles."""
    vertex = mesh.vertex.astype(mesh.vertex.dtype.newbyteorder("<"))
    props = [f"property {_NAMES[vertex.dtype[n].str[1:]]} {n}" for n in vertex.dtype.names]
    face = np.empty(len(mesh.faces), [("n", "<" + mesh.count_type), ("i", "<" + mesh.index_type, (3,))])
    face["n"], face["i"] = 3, mesh.faces
    header = ["ply", "format binary_little_endian 1.0", *[f"comment {c}" for c in (*mesh.comments, *comments)],
              f"element vertex {len(vertex)}", *props, f"element face {len(face)}",
              f"property list {_NAMES[mesh.count_type]} {_NAMES[mesh.index_type]} {mesh.index_name}", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vertex.tobytes() + face.tobytes()
