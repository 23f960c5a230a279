"""Fused cloud -> trimmed Poisson surface (seed step 14).

``pycolmap.poisson_meshing`` closes the surface everywhere, also where no camera looked (the
back of the head) and across gaps. What no fused point supports is cut away: faces farther
than ``trim_distance_mm`` from the cloud, faces no stereo camera sees from their front side,
and small disconnected parts (bubbles around outlier clusters). The octree depth follows the
cloud's point spacing, so a finer capture gets a finer mesh.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..errors import WorkspaceError
from ..fusion.cleanup import voxel_representatives
from ..fusion.cloud import FusedCloud, read_fused, write_fused
from ..meshio import read_ply, write_ply
from ..validation import at_least, check_fields, positive, require, within
from ..workspace import View
from .refine import refine_to_points, vertex_normals
from .topology import check_topology, clean_faces, compact, make_manifold, remove_small_parts

# PoissonRecon fits its grid to the points' bounding box enlarged by this factor
POISSON_BOX_SCALE = 1.1


@dataclass(frozen=True, kw_only=True)
class MeshingOptions:
    depth: int | None = None  # Poisson octree depth; None = from the point spacing
    # wanted finest cell over the cloud's median point spacing. Poisson places a smooth surface well
    # inside a cell, but where it bridges a hole or runs past the cloud's border (up to the trim distance,
    # in cells) its error grows with the cell: on the issue variant at full size (0.32 mm spacing,
    # benchmarks/bench_matrix.py) the mesh within 0.25 mm of a fused point measured 0.038 mm, 0.5-1 mm
    # away 0.19 mm, 2-3 mm away 0.39 mm. A ratio of 5 gave depth 7 (2.25 mm cells): mesh accuracy 0.059 mm,
    # completeness 98.7 %; 3 gives depth 8 (1.13 mm cells): 0.048 mm / 97.95 %, and on the sample 0.039 ->
    # 0.034 mm, 98.2 -> 97.0 %, with 3-4 % fewer faces (the refinement splits one level less), Poisson
    # about 1.6x the time
    cell_spacing_ratio: float = 3.0
    # Poisson gets one point per this share of a cell (the rest adds time, not accuracy); 0 = all
    points_per_cell_voxel: float = 0.5
    min_depth: int = 6
    max_depth: int = 11
    point_weight: float = 1.0  # COLMAP's default: how strongly the surface is pulled through the points
    # keep faces within this of a fused point; None = 4 point spacings or 2 cells, whichever is more: the
    # Poisson surface may bridge gaps up to about twice that. On the sample (PatchMatch only) 2 cells
    # measured 0.026 mm mean error and 94.2 % completeness within 1 mm, 3 cells 0.037 mm and 96.7 %,
    # but 3 also let border lips curl away from the surface (0.10 mm on tests/test_meshing.py's cloud)
    trim_distance_mm: float | None = None
    # with the refinement (below) the kept mesh lies on the points, and what stays far from them is the
    # Poisson bridge, whose error grows with the distance (issue variant, full size: 0.04 mm within 0.25
    # mm of a point, 0.3-0.5 mm beyond 1 mm): 1.5 cells measured mesh accuracy 0.061 mm / completeness
    # 98.2 % there and 0.035 mm / 97.8 % on the sample, 2 cells 0.073 / 98.8 and 0.039 / 98.4, 1 cell
    # 0.052 / 97.3 and 0.032 / 96.8 (the sample's completeness under 97 %)
    trim_cells: float = 1.5
    trim_out_of_view: bool = True  # drop faces no stereo camera sees from the front
    min_part_share: float = 0.05  # parts smaller than this share of the largest are removed
    # PoissonRecon's OpenMP threads spin while they wait: on a shared machine two threads measured
    # 2-6x slower than one (5.5 s vs 12-34 s at depth 7), so one is the default
    num_threads: int = 1
    # refinement (meshing/refine.py): split the trimmed mesh until its median edge is at most this many
    # point spacings (at most refine_max_subdivisions times), then move each vertex along its normal onto a
    # quadratic fit of its refine_neighbours nearest fused points within one Poisson cell
    refine: bool = True
    refine_edge_spacings: float = 4.0
    refine_max_subdivisions: int = 2
    refine_neighbours: int = 24
    refine_radius_cells: float = 1.0  # the neighbours lie within this many Poisson cells
    refine_min_points: int = 10  # fewer supporting points than this: the vertex stays (a quadratic has 6 terms)
    refine_max_normal_angle_deg: float = 60.0  # points facing farther away belong to another surface
    refine_iterations: int = 1  # a second round moved vertices 0.0001 mm on average (issue variant)

    def validate(self) -> "MeshingOptions":
        check_fields(self)
        positive(self, "cell_spacing_ratio", "point_weight", "trim_distance_mm", "num_threads", "refine_edge_spacings",
                 "trim_cells", "refine_radius_cells")
        at_least(self, 0, "refine_max_subdivisions", "refine_iterations")
        at_least(self, 6, "refine_min_points")
        require(self.refine_neighbours >= self.refine_min_points, "refine_neighbours",
                f"at least refine_min_points ({self.refine_min_points})", self.refine_neighbours)
        within(self, "refine_max_normal_angle_deg", 0.0, 90.0)
        require(self.refine_max_subdivisions <= 4, "refine_max_subdivisions", "at most 4 (each split 4x the faces)",
                self.refine_max_subdivisions)
        at_least(self, 1, "min_depth")
        at_least(self, 0, "points_per_cell_voxel")
        within(self, "min_part_share", 0.0, 1.0)
        require(self.min_depth <= self.max_depth, "min_depth", f"at most max_depth ({self.max_depth})", self.min_depth)
        require(self.depth is None or 1 <= self.depth <= 16, "depth", "an octree depth from 1 to 16, or None (from "
                "the point spacing)", self.depth)
        return self

    def to_dict(self) -> dict:
        return asdict(self)


def median_spacing(points: np.ndarray, tree: cKDTree | None = None, sample: int = 20000) -> float:
    """Median distance from a point to its nearest neighbour (on a fixed subsample)."""
    tree = tree or cKDTree(points)
    step = max(1, len(points) // sample)
    d, _ = tree.query(points[::step], k=2)
    return float(np.median(d[:, 1]))


def poisson_depth(points: np.ndarray, spacing_mm: float, options: MeshingOptions) -> int:
    """Octree depth whose finest cell is about ``cell_spacing_ratio`` point spacings."""
    if options.depth is not None:
        return options.depth
    extent = float(np.max(points.max(axis=0) - points.min(axis=0))) * POISSON_BOX_SCALE
    depth = round(math.log2(max(extent / (options.cell_spacing_ratio * spacing_mm), 2.0)))
    return int(np.clip(depth, options.min_depth, options.max_depth))


def seen_from_front(vertices: np.ndarray, faces: np.ndarray, cameras: list[View]) -> np.ndarray:
    """(F,) bool: the face centre lies inside some camera's image, in front of it, facing it."""
    tri = vertices[faces]
    centre = tri.mean(axis=1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    seen = np.zeros(len(faces), dtype=bool)
    for cam in cameras:
        uv, z = cam.project(centre)
        inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] < cam.height)
        seen |= inside & (np.einsum("ij,ij->i", normal, cam.centre - centre) > 0)
    return seen


@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3) mm
    faces: np.ndarray  # (F, 3)
    normals: np.ndarray  # (V, 3)
    colors: np.ndarray  # (V, 3) uint8


def run_poisson(cloud: FusedCloud, scratch_dir: Path, depth: int, options: MeshingOptions) -> tuple[np.ndarray, np.ndarray]:
    """Untrimmed Poisson surface of an oriented cloud: (vertices, faces)."""
    import pycolmap

    po = pycolmap.PoissonMeshingOptions()
    po.depth = depth
    po.point_weight = options.point_weight
    po.trim = 0  # trimmed here, with the cameras and the cloud at hand
    po.color = 0  # colours come from the nearest fused point: interpolating them costs Poisson 3x the time
    po.num_threads = options.num_threads
    with tempfile.TemporaryDirectory(prefix=".tmp-poisson-", dir=scratch_dir) as tmp:
        points, mesh = Path(tmp) / "points.ply", Path(tmp) / "mesh.ply"
        write_fused(points, cloud)
        pycolmap.poisson_meshing(str(points), str(mesh), po)
        ply = read_ply(mesh) if mesh.is_file() else {}
    if "face" not in ply or len(ply["face"]["vertex_indices"]) == 0:
        raise WorkspaceError("Poisson meshing produced no surface", field="poisson")
    v = ply["vertex"]
    return np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64), ply["face"]["vertex_indices"].astype(np.int64)


def trim_surface(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, tree: cKDTree, trim_mm: float,
                 cameras: list[View], options: MeshingOptions) -> tuple[np.ndarray, dict]:
    """Faces of the observed surface; and how many each rule removed."""
    removed = {}
    support, _ = tree.query(vertices, k=1, distance_upper_bound=trim_mm * 1.001, workers=-1)
    keep = np.all(np.isfinite(support)[faces], axis=1)
    removed["unsupported"] = int((~keep).sum())
    faces = faces[keep]
    if options.trim_out_of_view and cameras:
        view = seen_from_front(vertices, faces, cameras)
        removed["out_of_view"] = int((~view).sum())
        faces = faces[view]
    faces = clean_faces(faces)
    n = len(faces)
    faces = remove_small_parts(faces, len(vertices), options.min_part_share)
    removed["small_parts"] = n - len(faces)
    faces, removed["nonmanifold"] = make_manifold(faces, len(vertices))
    n = len(faces)
    faces = remove_small_parts(faces, len(vertices), options.min_part_share)  # repairs can split off slivers
    removed["small_parts"] += n - len(faces)
    return faces, removed


def mesh_cloud(fused_ply: str | Path, out_ply: str | Path, cameras: list[View],
               options: MeshingOptions = MeshingOptions()) -> dict:
    """Poisson-mesh ``fused_ply`` (oriented normals), trim it and write ``out_ply``; returns statistics.
    ``cameras``: the stereo views (faces none of them sees from the front are trimmed)."""
    options.validate()
    fused_ply, out_ply = Path(fused_ply), Path(out_ply)
    cloud = read_fused(fused_ply)
    if len(cloud) < 100:
        raise WorkspaceError(f"only {len(cloud)} fused points, too few to mesh", file=fused_ply)
    tree = cKDTree(cloud.xyz)
    spacing = median_spacing(cloud.xyz, tree)
    depth = poisson_depth(cloud.xyz, spacing, options)
    cell = float(np.max(np.ptp(cloud.xyz, axis=0))) * POISSON_BOX_SCALE / 2**depth
    sparse = cloud
    if options.points_per_cell_voxel > 0 and options.points_per_cell_voxel * cell > spacing:
        sparse = cloud.select(voxel_representatives(cloud.xyz, options.points_per_cell_voxel * cell))
    vertices, faces = run_poisson(sparse, out_ply.parent, depth, options)
    raw_faces = len(faces)
    trim_mm = options.trim_distance_mm if options.trim_distance_mm is not None else max(4.0 * spacing, options.trim_cells * cell)
    faces, removed = trim_surface(vertices, faces, cloud.xyz, tree, trim_mm, cameras, options)
    if len(faces) == 0:
        raise WorkspaceError("trimming left no surface (no Poisson face lies near the fused points)", file=fused_ply)
    vertices, faces, _ = compact(vertices, faces)
    refined = {}
    if options.refine:
        vertices, faces, refined = refine_to_points(vertices, faces, cloud.xyz, cloud.normals, tree, cell_mm=cell,
                                                    spacing_mm=spacing, options=options)
        # split edges put midpoints up to half an edge past the trim distance: the same rules once more
        faces, again = trim_surface(vertices, faces, cloud.xyz, tree, trim_mm, cameras, options)
        refined["removed_faces"] = again
        vertices, faces, _ = compact(vertices, faces)
    normals = vertex_normals(vertices, faces)
    _, nearest = tree.query(vertices, k=1)
    if np.mean(np.einsum("ij,ij->i", normals, cloud.normals[nearest])) < 0:  # winding against the cameras
        faces = faces[:, ::-1].copy()
        normals = -normals
    mesh = Mesh(vertices, faces, normals, cloud.colors[nearest])
    write_mesh(out_ply, mesh)
    topo = check_topology(vertices, faces)
    return {"points": len(cloud), "poisson_points": len(sparse), "point_spacing_mm": spacing, "poisson_depth": depth,
            "poisson_cell_mm": cell,
            "trim_distance_mm": trim_mm, "raw_faces": raw_faces, "removed_faces": removed,
            "refine": refined, "topology": topo.to_dict()}


def write_mesh(path: str | Path, mesh: Mesh) -> Path:
    props = {f"n{k}": mesh.normals[:, i].astype(np.float32) for i, k in enumerate("xyz")}
    props |= {k: mesh.colors[:, i].astype(np.uint8) for i, k in enumerate(("red", "green", "blue"))}
    return write_ply(path, mesh.vertices, mesh.faces, vertex_props=props, comments=("colmap-bridge mesh, mm",))
