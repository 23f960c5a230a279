"""The folder a user receives: models/, textures/, metadata/, logs/ (written whole or not at all).

    OUT/models/<name>.obj + .mtl     textured mesh (texture path ../textures/<name>_albedo.png)
    OUT/models/<name>.ply            mesh with per-vertex colours (sRGB) and normals
    OUT/models/<name>.glb, .gltf     added by the Blender layer (blender/export.py)
    OUT/textures/<name>_albedo.png   8-bit sRGB rendition of the bake;  <name>_albedo.exr  the bake
                                     itself, linear half float
    OUT/textures/<name>_source.png   per texel: which camera it came from (1, 2, ...), 255 filled
                                     (no camera saw it), 0 no surface; the legend is in quality.json
    OUT/metadata/calibration.json    the cameras the texture was baked from
    OUT/metadata/parameters.json     every option used
    OUT/metadata/quality.json        coverage, levelling, seam and re-projection figures
    OUT/logs/process.log             what was done, in order, with times
"""
from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..texturing.atlas import Atlas
from ..texturing.image import bilinear, srgb_to_uint8
from ..texturing.surface import vertex_normals
from . import atomic
from .images import write_png, write_texture
from .obj import write_obj
from .ply import write_ply
from .transform import ExportTransform

FOLDERS = ("models", "textures", "metadata", "logs")


@dataclass
class Deliverable:
    """An output folder being written (``root`` is a temporary folder until the block ends)."""

    root: Path
    log_lines: list[str] = field(default_factory=list)
    started: float = field(default_factory=time.monotonic)

    def folder(self, name: str) -> Path:
        return self.root / name

    def log(self, message: str) -> None:
        self.log_lines.append(f"[{time.monotonic() - self.started:8.2f} s] {message}")


@contextlib.contextmanager
def open_deliverable(out_dir: str | Path) -> Iterator[Deliverable]:
    """Create the layout in a temporary folder beside ``out_dir``; it replaces ``out_dir`` only if
    the block succeeds (an interrupted export leaves no half-written deliverable)."""
    with atomic.atomic_dir(out_dir) as tmp:
        for name in FOLDERS:
            (tmp / name).mkdir()
        d = Deliverable(root=tmp)
        yield d
        atomic.write_text(tmp / "logs" / "process.log", "\n".join(d.log_lines) + "\n")


def check_deliverable_path(path: str | Path, sources: list[Path], field: str = "out") -> Path:
    """The resolved deliverable folder ``path`` once it is a folder name outside every input in
    ``sources`` (inputs are never modified) with an existing parent; else UsageError naming ``field``."""
    out = Path(path).resolve()
    if not out.parent.is_dir():
        raise UsageError(f"the folder {out.parent} does not exist", file=path, field=field)
    if out.is_file():
        raise UsageError("is a file; expected a folder name for the deliverable", file=path, field=field)
    for source in sources:
        source = Path(source).resolve()
        if out == source or out in source.parents or source in out.parents:
            raise UsageError(f"overlaps the input {source}; inputs are never modified, choose a folder outside it",
                             file=path, field=field)
    return out


def vertex_colours(atlas: Atlas, image: np.ndarray, n_vertices: int) -> np.ndarray:
    """(n,3) per-vertex colour of a baked atlas: the texture at each vertex's UVs, averaged over
    the vertex's copies at seams."""
    r = atlas.resolution
    uv = atlas.uv.astype(np.float64)
    c = bilinear(image, np.stack([uv[:, 0] * r, (1.0 - uv[:, 1]) * r], axis=1))
    count = np.bincount(atlas.vertex_map, minlength=n_vertices)
    out = np.stack([np.bincount(atlas.vertex_map, weights=c[:, ch], minlength=n_vertices) for ch in range(3)], axis=1)
    return (out / np.maximum(count, 1)[:, None]).astype(np.float32)


def write_textured_model(d: Deliverable, name: str, vertices: np.ndarray, faces: np.ndarray, atlas: Atlas,
                         image: np.ndarray, *, transform: ExportTransform = ExportTransform(),
                         formats: tuple[str, ...] = ("obj", "ply"), textures: tuple[str, ...] = ("png", "exr"),
                         source: np.ndarray | None = None, encoded: dict[str, bytes] | None = None) -> dict[str, Path]:
    """Textures (linear float (R,R,3) ``image``: the EXR holds it as is, the PNG its 8-bit sRGB
    rendition), the source map (R,R) uint8 if given, and the OBJ/PLY models of a baked mesh into ``d``.
    ``encoded``: files already encoded from exactly these arrays ("png", "exr", "source" -> bytes,
    e.g. the images a bake packed), written as they are instead of encoding them again."""
    encoded = encoded or {}
    written: dict[str, Path] = {}
    for ext in textures:
        path = d.folder("textures") / f"{name}_albedo.{ext}"
        written[f"texture_{ext}"] = atomic.write_bytes(path, encoded[ext]) if ext in encoded else \
            write_texture(path, image)
        d.log(f"texture {written[f'texture_{ext}'].name}: {image.shape[1]}x{image.shape[0]}")
    if source is not None:
        path = d.folder("textures") / f"{name}_source.png"
        written["source_map"] = atomic.write_bytes(path, encoded["source"]) if "source" in encoded else \
            write_png(path, np.asarray(source, np.uint8))
        d.log(f"source map {written['source_map'].name}: the camera each texel came from, 255 where none saw it")
    v = transform.points(vertices)
    normals = transform.directions(vertex_normals(vertices, faces))
    matrix = f"file_from_world (row-major 4x4, world mm) {' '.join(f'{x:.9g}' for x in transform.matrix().ravel())}"
    if "obj" in formats:
        texture = f"../textures/{name}_albedo.png" if "png" in textures else f"../textures/{name}_albedo.exr"
        obj, mtl = write_obj(d.folder("models") / f"{name}.obj", v, faces, atlas.uv, atlas.faces,
                             texture=texture, normals=normals, comments=(matrix,))
        written["obj"], written["mtl"] = obj, mtl
        d.log(f"model {obj.name}: {len(v)} vertices, {len(atlas.uv)} texture coordinates, {len(faces)} triangles")
    if "ply" in formats:
        colours = srgb_to_uint8(vertex_colours(atlas, image, len(v)))
        written["ply"] = write_ply(d.folder("models") / f"{name}.ply", v, faces, normals=normals, colors=colours,
                                   comments=("colmap-bridge textured mesh, vertex colours sRGB",
                                             f"scale {transform.scale} per world unit, up axis {transform.up_axis}",
                                             matrix))
        d.log(f"model {written['ply'].name}: {len(v)} vertices with colours")
    return written


def with_timings(quality: dict, steps: dict[str, float], export_seconds: float, total_seconds: float) -> dict:
    """quality.json with its "seconds" section: the steps before the bake, the bake's own total
    (atlas, sampling ... quality re-render: its stages are under bake.seconds), the export, and the
    whole command (wall seconds on a possibly shared machine)."""
    bake = quality.get("bake", {}).get("seconds", {})
    seconds = {**{k: round(float(v), 3) for k, v in steps.items()}}
    if bake:
        seconds["bake"] = bake.get("total", round(sum(bake.values()), 3))
        seconds["of which atlas"] = bake.get("atlas", 0.0)
        seconds["of which quality re-render"] = bake.get("quality re-render", 0.0)
    seconds["export"] = round(export_seconds, 3)
    seconds["total"] = round(total_seconds, 3)
    return {**quality, "seconds": seconds}


def write_json(d: Deliverable, name: str, doc: dict) -> Path:
    path = atomic.write_text(d.folder("metadata") / name, json.dumps(doc, indent=2, default=_jsonable) + "\n")
    d.log(f"metadata {name}")
    return path


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def metadata_documents(cameras, parameters: dict, quality: dict, transform: ExportTransform,
                       *, units: str = "mm") -> dict[str, dict]:
    """The three metadata files: calibration.json (each camera's K, pose, image), parameters.json
    (the options used and the export transform), quality.json (the bake's quality report)."""
    return {
        "calibration.json": {"units": units, "convention": "x_cam = R x_world + t; COLMAP pixels (top-left centre 0.5)",
                             "cameras": [c.to_dict() for c in cameras]},
        "parameters.json": {"texturing": parameters, "export": transform.to_dict()},
        "quality.json": quality,
    }
