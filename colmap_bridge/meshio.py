"""Binary little-endian PLY for meshes and point clouds (mm), with optional per-element properties."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import atomic
from .errors import BridgeError

_TYPES = {"f4": "float", "f8": "double", "u1": "uchar", "i4": "int", "u4": "uint", "i1": "char", "u2": "ushort", "i2": "short"}
_DTYPES = {v: k for k, v in _TYPES.items()} | {"float32": "f4", "float64": "f8", "uint8": "u1", "int32": "i4", "uint32": "u4"}


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray | None = None, *,
              vertex_props: dict[str, np.ndarray] | None = None, face_props: dict[str, np.ndarray] | None = None,
              comments: tuple[str, ...] = ()) -> Path:
    """Write vertices (N, 3) as doubles, faces (F, 3); extra props are named 1-D arrays
    (``red green blue`` uchar for colours, ``nx ny nz`` for normals, anything else)."""
    v = np.asarray(vertices, dtype="<f8")
    vprops = {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2]} | {k: np.asarray(a) for k, a in (vertex_props or {}).items()}
    vdtype = np.dtype([(k, a.dtype.newbyteorder("<")) for k, a in vprops.items()])
    vrec = np.empty(len(v), dtype=vdtype)
    for k, a in vprops.items():
        vrec[k] = a
    head = ["ply", "format binary_little_endian 1.0"] + [f"comment {c}" for c in comments]
    head += [f"element vertex {len(v)}"] + [f"property {_TYPES[vdtype[k].str[1:]]} {k}" for k in vprops]
    body = [vrec.tobytes()]
    if faces is not None:
        f = np.asarray(faces, dtype="<i4")
        fprops = {k: np.asarray(a) for k, a in (face_props or {}).items()}
        fdtype = np.dtype([("n", "u1"), ("idx", "<i4", (3,))] + [(k, a.dtype.newbyteorder("<")) for k, a in fprops.items()])
        frec = np.empty(len(f), dtype=fdtype)
        frec["n"], frec["idx"] = 3, f
        for k, a in fprops.items():
            frec[k] = a
        head += [f"element face {len(f)}", "property list uchar int vertex_indices"]
        head += [f"property {_TYPES[fdtype[k].str[1:]]} {k}" for k in fprops]
        body.append(frec.tobytes())
    return atomic.write_bytes(path, ("\n".join(head) + "\nend_header\n").encode("ascii") + b"".join(body))


def read_ply(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """{'vertex': {prop: array}, 'face': {'vertex_indices': (F, 3), prop: array}} from a binary
    little-endian PLY with triangle faces (as :func:`write_ply` and COLMAP write them)."""
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise BridgeError("not a PLY file", file=path)
    lines = data[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise BridgeError("only binary little-endian PLY is read here", file=path, field="format")
    elements, current = [], None
    for number, ln in enumerate(lines, 1):
        tok = ln.split()
        if tok[:1] == ["element"]:
            if len(tok) != 3 or not tok[2].isdigit():
                raise BridgeError(f"header line {number}: {ln!r}, expected 'element NAME COUNT'", file=path,
                                  field="element")
            current = (tok[1], int(tok[2]), [])
            elements.append(current)
        elif tok[:1] == ["property"] and current is not None:
            if len(tok) == 5 and tok[1] == "list":
                # COLMAP's Poisson mesher counts with int, most writers with uchar
                if tok[2] not in ("uchar", "int", "uint") or tok[3] not in ("int", "uint"):
                    raise BridgeError(f"unsupported list property {ln!r}", file=path, field=tok[-1])
                prop = (tok[-1], _DTYPES[tok[2]], _DTYPES[tok[3]])
            elif len(tok) == 3 and tok[1] in _DTYPES:
                prop = (tok[2], None, _DTYPES[tok[1]])
            else:
                raise BridgeError(f"header line {number}: {ln!r}, expected 'property TYPE NAME' or 'property list "
                                  f"COUNT_TYPE ITEM_TYPE NAME'", file=path, field="property")
            if prop[0] in {p[0] for p in current[2]} | {"_n"}:
                raise BridgeError(f"header line {number}: property {prop[0]!r} of element {current[0]!r} given "
                                  f"twice", file=path, field="property")
            current[2].append(prop)
    pos = end + len(b"end_header\n")
    out = {}
    for name, count, props in elements:
        fields = []
        for pname, kind, dt in props:
            fields += [("_n", "<" + kind), (pname, "<" + dt, (3,))] if kind else [(pname, "<" + dt)]
        dtype = np.dtype(fields)
        if count * dtype.itemsize > len(data) - pos:
            raise BridgeError(f"{count} {name} records need {count * dtype.itemsize} bytes, the file has "
                              f"{len(data) - pos} after the header before them (file truncated)", file=path,
                              field=name)
        rec = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
        if "_n" in dtype.names and np.any(rec["_n"] != 3):
            raise BridgeError("only triangle faces are supported", file=path, field="face")
        pos += dtype.itemsize * count
        out[name] = {p: rec[p].copy() for p in dtype.names if p != "_n"}
    return out


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (N, 3) float64, faces (F, 3) int64)."""
    ply = read_ply(path)
    v = ply.get("vertex", {})
    if not {"x", "y", "z"} <= set(v):
        raise BridgeError("expected a 'vertex' element with x, y and z properties", file=path, field="vertex")
    verts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    faces = ply.get("face", {}).get("vertex_indices", np.zeros((0, 3))).astype(np.int64)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(verts)):
        raise BridgeError(f"vertex indices span {faces.min()}..{faces.max()} for {len(verts)} vertices", file=path,
                          field="face")
    return verts, faces
