"""PLY headers (checked before Blender sees a file) and COLMAP fused point clouds as numpy arrays."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ReconstructionError

_SCALARS = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER = 1 << 16


@dataclass(frozen=True)
class PlyProperty:
    name: str
    dtype: str  # numpy scalar code ("f4"); for a list, the item type
    count_dtype: str | None = None  # set for list properties


@dataclass(frozen=True)
class PlyElement:
    name: str
    count: int
    properties: tuple[PlyProperty, ...]

    def names(self) -> set[str]:
        return {p.name for p in self.properties}

    def fixed_dtype(self, order: str) -> np.dtype | None:
        """The record dtype when no property is a list, else None."""
        if any(p.count_dtype for p in self.properties):
            return None
        return np.dtype([(p.name, order + p.dtype) for p in self.properties])


@dataclass(frozen=True)
class PlyHeader:
    path: Path
    format: str
    elements: tuple[PlyElement, ...]
    data_offset: int

    def element(self, name: str) -> PlyElement | None:
        return next((e for e in self.elements if e.name == name), None)


def read_header(path: str | Path) -> PlyHeader:
    """Parse a PLY header; raise ReconstructionError naming the file and the faulty line."""
    path = Path(path)
    if not path.is_file():
        raise ReconstructionError(path, "missing: expected a PLY file")
    with open(path, "rb") as fh:
        head = fh.read(_MAX_HEADER)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise ReconstructionError(path, "not a PLY file: expected 'ply' on the first line and an 'end_header' line")
    data_offset = head.index(b"\n", end) + 1 if b"\n" in head[end:] else len(head)
    fmt, elements, current = None, [], None
    for number, line in enumerate(head[:end].decode("ascii", errors="replace").splitlines()[1:], 2):
        tokens = line.split()
        if not tokens or tokens[0] in ("comment", "obj_info"):
            continue
        if tokens[0] == "format":
            if len(tokens) != 3 or tokens[1] not in _FORMATS:
                raise ReconstructionError(path, f"header line {number}: format {line!r}, expected one of "
                                          f"{', '.join(_FORMATS)} 1.0")
            fmt = tokens[1]
        elif tokens[0] == "element" and len(tokens) == 3 and tokens[2].isdigit():
            current = [tokens[1], int(tokens[2]), []]
            elements.append(current)
        elif tokens[0] == "property" and current is not None:
            if len(tokens) == 5 and tokens[1] == "list" and tokens[2] in _SCALARS and tokens[3] in _SCALARS:
                prop = PlyProperty(tokens[4], _SCALARS[tokens[3]], _SCALARS[tokens[2]])
            elif len(tokens) == 3 and tokens[1] in _SCALARS:
                prop = PlyProperty(tokens[2], _SCALARS[tokens[1]])
            else:
                raise ReconstructionError(path, f"header line {number}: {line!r}, expected 'property TYPE NAME' "
                                          "or 'property list COUNT_TYPE ITEM_TYPE NAME'")
            if any(p.name == prop.name for p in current[2]):  # a record type cannot hold it twice
                raise ReconstructionError(path, f"header line {number}: property {prop.name!r} of element "
                                          f"{current[0]!r} given twice")
            current[2].append(prop)
        else:
            raise ReconstructionError(path, f"header line {number}: {line!r} is not a PLY header line")
    if fmt is None:
        raise ReconstructionError(path, "header: expected a 'format' line")
    return PlyHeader(path, fmt, tuple(PlyElement(n, c, tuple(p)) for n, c, p in elements), data_offset)


def check_points(path: str | Path) -> PlyHeader:
    """A point cloud: a vertex element with x, y, z; a binary file must hold all of its bytes."""
    header = read_header(path)
    vertex = _require_xyz(header)
    _check_size(header, need_faces=False)
    if vertex.fixed_dtype("<") is None:
        raise ReconstructionError(header.path, "vertex element has a list property; a point cloud expects "
                                  "scalar properties (x y z [nx ny nz] [red green blue])")
    return header


def check_mesh(path: str | Path) -> PlyHeader:
    """A mesh: vertex x, y, z and a face element with vertex_indices (or vertex_index) lists."""
    header = read_header(path)
    _require_xyz(header)
    face = header.element("face")
    if face is None or not ({"vertex_indices", "vertex_index"} & face.names()):
        raise ReconstructionError(header.path, "expected a 'face' element with a 'vertex_indices' list property "
                                  "(a mesh, not a point cloud)")
    _check_size(header, need_faces=True)
    return header


def _require_xyz(header: PlyHeader) -> PlyElement:
    vertex = header.element("vertex")
    if vertex is None or not {"x", "y", "z"} <= vertex.names():
        raise ReconstructionError(header.path, "expected a 'vertex' element with x, y and z properties")
    return vertex


def _check_size(header: PlyHeader, need_faces: bool) -> None:
    """Binary files: the bytes the header promises must be there (lists are counted at their minimum:
    triangles), so a truncated download or copy is caught before Blender reads it."""
    order = _FORMATS[header.format]
    if order is None:
        return
    need = 0
    for element in header.elements:
        fixed = element.fixed_dtype(order)
        if fixed is not None:
            need += element.count * fixed.itemsize
        else:
            per = sum(np.dtype(p.count_dtype).itemsize + 3 * np.dtype(p.dtype).itemsize if p.count_dtype
                      else np.dtype(p.dtype).itemsize for p in element.properties)
            need += element.count * per
    have = header.path.stat().st_size - header.data_offset
    if have < need:
        raise ReconstructionError(header.path, f"truncated: expected at least {need} bytes after the header for "
                                  f"{', '.join(f'{e.count} {e.name}' for e in header.elements)}, the file has {have}")


def read_points(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(n,3) float64 positions and (n,3) uint8 colours (None without red/green/blue) of a point cloud
    PLY such as COLMAP's fused.ply. Only the vertex element is read."""
    header = check_points(path)
    vertex = header.element("vertex")
    order = _FORMATS[header.format]
    if order is None:
        table = np.loadtxt(header.path, skiprows=_header_lines(header), max_rows=vertex.count, ndmin=2)
        columns = {p.name: table[:, i] for i, p in enumerate(vertex.properties)}
    else:
        offset = header.data_offset
        for element in header.elements:  # the vertex element is normally first; skip fixed ones before it
            if element.name == "vertex":
                break
            fixed = element.fixed_dtype(order)
            if fixed is None:
                raise ReconstructionError(header.path, "expected the vertex element before any list element")
            offset += element.count * fixed.itemsize
        records = np.frombuffer(header.path.read_bytes(), dtype=vertex.fixed_dtype(order), count=vertex.count,
                                offset=offset)
        columns = {name: records[name] for name in records.dtype.names}
    xyz = np.stack([columns["x"], columns["y"], columns["z"]], axis=1).astype(np.float64)
    rgb = None
    if {"red", "green", "blue"} <= set(columns):
        rgb = np.stack([columns["red"], columns["green"], columns["blue"]], axis=1).astype(np.uint8)
    return xyz, rgb


def _header_lines(header: PlyHeader) -> int:
    with open(header.path, "rb") as fh:
        return fh.read(header.data_offset).count(b"\n")
