"""Hole filling that keeps an open scan open: the outer border stays, holes inside are closed
by Liepa's triangulate-refine-fair method.

Pipeline per hole: minimum-weight triangulation of its loop (``triangulate``), refinement to the
boundary's edge density with Delaunay edge swaps (``refine``), then a bi-Laplacian fairing
solve with the surrounding one-ring fixed (``fairing``) so the patch continues the surface's
tangent planes. Refinement and fairing run on all holes at once.
"""
from __future__ import annotations

from dataclasses import dataclass, field, asdict
from enum import Enum

import numpy as np

from ..progress import Progress, checked
from . import topology
from .boundary import LoopStats, find_boundary_loops, loop_stats
from .fairing import WEIGHTS, fair
from .height_patch import height_problem, hole_frame, is_height_field, lift
from .rim import RimEdits, edit_rims
from .refine import (DENSITY, _rekey, delaunay_flips, improve_patches, refine_patches, relocate_for_angles,
                     tangential_relaxation)
from .triangulate import triangulate_holes

PLANAR_RELAXATION_ROUNDS = 4  # in-plane smoothing and Delaunay swaps after the planar remeshing


class OuterBorder(str, Enum):
    """Which boundary loops count as the scan's outer border (never filled)."""

    LARGEST = "largest"  # the single largest loop of the mesh (legacy behaviour)
    PER_ISLAND = "per_island"  # the largest loop of every connected piece
    NONE = "none"  # no border: every loop is a hole candidate (closed objects)


@dataclass(kw_only=True)
class HoleOptions:
    """What to fill and how (lengths in mm)."""

    max_edges: int = 600  # holes with more boundary edges are skipped
    max_diameter_mm: float = 40.0  # holes wider than this are skipped
    # legacy ``maxedgelen``: new edges aim at no more than this length; holes whose boundary has a
    # longer edge are skipped (they are gaps between far-apart samples, not holes)
    maxedgelen: float | None = None
    outer_border: OuterBorder | str = OuterBorder.LARGEST
    border_measure: str = "perimeter"  # or "diameter": how "largest" is decided
    refine: bool = True
    density: float = DENSITY
    fairing_order: int = 2  # 0 none, 1 Laplacian (C0), 2 bi-Laplacian (C1)
    fairing_weights: str = "cotangent"  # or "uniform" (spatial patches; planar ones use the plane's cotangents)
    quality_rounds: int = 2  # remesh-and-fair rounds after the first fairing
    # patch holes whose surroundings are a height field in their plane (most scan holes; the
    # others are patched in space)
    planar: bool = True
    # merge, split and trim rims where the rim's own shape rules out good triangles (.rim); the
    # scanned surface stays (splits lie in their faces, merges within 0.2 % of the edge length,
    # trimmed faces are covered by the fill)
    edit_rims: bool = True
    max_triangulation_loop: int = 120  # longer loops are first cut by chords

    def __post_init__(self):
        choices = [b.value for b in OuterBorder]
        if self.outer_border not in choices:
            raise ValueError(f"outer_border={self.outer_border!r} but expected one of {choices}")
        self.outer_border = OuterBorder(self.outer_border)
        if self.border_measure not in ("perimeter", "diameter"):
            raise ValueError(f"border_measure={self.border_measure!r} but expected 'perimeter' or 'diameter'")
        if self.fairing_order not in (0, 1, 2):
            raise ValueError(f"fairing_order={self.fairing_order} but expected 0, 1 or 2")
        if self.fairing_weights not in WEIGHTS:
            raise ValueError(f"fairing_weights={self.fairing_weights!r} but expected one of {WEIGHTS}")
        if self.max_edges < 3:
            raise ValueError(f"max_edges={self.max_edges} but expected at least 3")


@dataclass(kw_only=True)
class HoleRecord:
    index: int
    stats: LoopStats
    filled: bool = False
    reason: str = ""  # why it was skipped
    method: str = ""  # "planar" (a height field over its plane) or "spatial"
    # the hole's new vertices and faces are the ranges [first, first + count) of the output arrays
    first_vertex: int = 0
    new_vertices: int = 0
    first_face: int = 0
    new_faces: int = 0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["stats"] = self.stats.to_dict()
        return d


@dataclass(kw_only=True)
class HoleReport:
    """What :func:`fill_holes` found and did."""

    loops_found: int = 0
    borders: list[LoopStats] = field(default_factory=list)
    holes: list[HoleRecord] = field(default_factory=list)
    fairing_iterations: int = 0
    rim: RimEdits = field(default_factory=RimEdits)  # the rim edits before filling (.rim)

    @property
    def holes_found(self) -> int:
        return len(self.holes)

    @property
    def filled(self) -> list[HoleRecord]:
        return [h for h in self.holes if h.filled]

    @property
    def skipped(self) -> list[HoleRecord]:
        return [h for h in self.holes if not h.filled]

    def to_dict(self) -> dict:
        return {"loops_found": self.loops_found, "holes_found": self.holes_found,
                "filled": len(self.filled), "skipped": len(self.skipped),
                "new_vertices": sum(h.new_vertices for h in self.holes),
                "new_faces": sum(h.new_faces for h in self.holes),
                "fairing_iterations": self.fairing_iterations, "rim": self.rim.to_dict(),
                "borders": [b.to_dict() for b in self.borders],
                "holes": [h.to_dict() for h in self.holes]}

    def summary(self) -> str:
        lines = [f"{self.holes_found} holes found, {len(self.filled)} filled, {len(self.skipped)} skipped; "
                 f"{len(self.borders)} outer border loop(s) left open"]
        reasons: dict[str, int] = {}
        for h in self.skipped:
            reasons[h.reason] = reasons.get(h.reason, 0) + 1
        lines += [f"  skipped {count}: {reason}" for reason, count in sorted(reasons.items())]
        if self.filled:
            lines.append(f"  added {sum(h.new_vertices for h in self.holes)} vertices, "
                         f"{sum(h.new_faces for h in self.holes)} triangles")
        return "\n".join(lines)


def _borders(loops, stats, faces, n_vertices, options: HoleOptions) -> set[int]:
    if not loops or options.outer_border is OuterBorder.NONE:
        return set()
    size = np.array([getattr(s, options.border_measure) for s in stats])
    if options.outer_border is OuterBorder.LARGEST:
        return {int(np.argmax(size))}
    island_of_face = topology.face_components(faces, n_vertices)
    island_of_vertex = np.full(n_vertices, -1, np.int64)
    island_of_vertex[faces.ravel()] = np.repeat(island_of_face, 3)
    island = island_of_vertex[[int(l[0]) for l in loops]]
    order = np.lexsort((-size, island))
    first = np.r_[True, island[order][1:] != island[order][:-1]]
    return {int(i) for i in order[first]}


def _skip_reason(s: LoopStats, options: HoleOptions) -> str:
    if s.area <= 1e-9 * s.perimeter ** 2:
        return "no area (a crack along collinear or coincident edges; merge its vertices instead)"
    if s.edge_count > options.max_edges:
        return f"more than {options.max_edges} boundary edges"
    if s.diameter > options.max_diameter_mm:
        return f"wider than {options.max_diameter_mm:g} mm"
    if options.maxedgelen is not None and s.max_edge_length > options.maxedgelen:
        return f"a boundary edge is longer than maxedgelen {options.maxedgelen:g} mm"
    return ""


class _MeshIndex:
    """Lookups into the original mesh shared by all holes."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        n = len(vertices)
        self.n = n
        a, b = topology.half_edges(faces)
        d = topology.directed_keys(a, b, n)
        self.directed_order = np.argsort(d)
        self.directed_sorted = d[self.directed_order]
        self.face_normal = topology.face_normals(vertices, faces)
        edges = topology.unique_edges(faces)
        self.edge_sorted = np.sort(topology.edge_keys(edges[:, 0], edges[:, 1], n))
        length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
        count = np.bincount(edges.ravel(), minlength=n)
        total = np.bincount(edges.ravel(), weights=np.repeat(length, 2), minlength=n)
        self.mean_edge = total / np.maximum(count, 1)

    def outside_normals(self, loop: np.ndarray) -> np.ndarray:
        """Normal of the mesh face owning each loop edge (l[j], l[j+1]) (which it runs as l[j+1] -> l[j])."""
        key = topology.directed_keys(np.roll(loop, -1), loop, self.n)
        pos = np.minimum(np.searchsorted(self.directed_sorted, key), len(self.directed_sorted) - 1)
        hit = self.directed_sorted[pos] == key
        normals = np.zeros((len(loop), 3))
        normals[hit] = self.face_normal[self.directed_order[pos[hit]] // 3]
        return normals

    def existing_chords(self, loop: np.ndarray) -> np.ndarray:
        """(L, L) bool: loop vertex pairs joined by a mesh edge (the loop's own edges excluded)."""
        L = len(loop)
        key = topology.edge_keys(loop[:, None], loop[None, :], self.n)
        pos = np.minimum(np.searchsorted(self.edge_sorted, key), len(self.edge_sorted) - 1)
        exists = self.edge_sorted[pos] == key
        idx = np.arange(L)
        exists[idx, (idx + 1) % L] = exists[(idx + 1) % L, idx] = False
        exists[idx, idx] = False
        return exists


def _holes_to_fill(vertices, faces, options: HoleOptions, report: HoleReport):
    """Boundary loops, the outer border(s) and the holes to fill: (loops, [(record, loop)])."""
    n = len(vertices)
    loops = find_boundary_loops(faces, n)
    report.loops_found = len(loops)
    report.holes, report.borders = [], []
    if not loops:
        return loops, []
    stats = [loop_stats(vertices, l) for l in loops]
    borders = _borders(loops, stats, faces, n, options)
    report.borders = [stats[i] for i in sorted(borders)]
    todo = []
    for i, (loop, s) in enumerate(zip(loops, stats)):
        if i in borders:
            continue
        record = HoleRecord(index=len(report.holes), stats=s, reason=_skip_reason(s, options))
        report.holes.append(record)
        if not record.reason:
            todo.append((record, loop))
    return loops, todo


def _target_lengths(index: "_MeshIndex", options: HoleOptions) -> np.ndarray:
    target = index.mean_edge
    return target if options.maxedgelen is None else np.minimum(target, options.maxedgelen)


def fill_holes(vertices, faces, options: HoleOptions | None = None, progress: Progress | None = None,
               editable_faces=None):
    """Fill the holes of a triangle mesh, leaving its outer border open.

    vertices : (n, 3) float, mm. faces : (m, 3) int triangles.
    progress : optional callable(fraction 0..1, message) called between stages; returning False
        stops the work with :class:`~..errors.Cancelled` (nothing is changed, inputs are never modified).
    editable_faces : optional (m,) bool, the faces the rim edits may touch (default all; with
        ``options.edit_rims`` False none).
    Returns (vertices, faces, HoleReport); inputs are not modified. The scanned surface is kept:
    the input's vertices are the first n rows, unmoved (merged-away and trimmed ones stay there,
    unused: ``report.rim.unused_vertices``). Faces are the input's in order, except where the
    rims were edited (``report.rim``, :mod:`.rim`): faces dropped by a merge or a trim
    (:mod:`.rim_trim`; the fill covers those) are left out, merged or split faces are rewritten
    in place, further pieces of split faces follow; then the split vertices follow the input's.
    Edits are made only where the hole stays within the size limits. The holes' new vertices and
    triangles come last, one contiguous range per hole (HoleRecord.first_vertex / first_face).
    Without rim edits (``report.rim.edited`` False) the input's faces are an unchanged prefix.
    """
    options = options or HoleOptions()
    step = checked(progress, "hole filling")
    vertices, faces = topology.as_mesh(vertices, faces)
    report = HoleReport()
    step(0.0, "finding boundary loops")
    loops, todo = _holes_to_fill(vertices, faces, options, report)
    report.rim = RimEdits(n_vertices=len(vertices), n_faces=len(faces))
    if not todo:
        return vertices, faces, report
    index = _MeshIndex(vertices, faces)
    if options.edit_rims:
        step(0.05, "editing rims")
        editable = np.ones(len(faces), bool) if editable_faces is None else np.asarray(editable_faces, bool)
        if editable.shape != (len(faces),):
            raise ValueError(f"editable_faces has shape {editable.shape} but expected ({len(faces)},)")
        edit_loops = [l for _, l in todo]
        while edit_loops:
            edited_v, edited_f, edits = edit_rims(vertices, faces, edit_loops, loops, _target_lengths(index, options),
                                                  editable, options.density)
            if not edits.edited:
                break
            check = HoleReport()
            _, edited_todo = _holes_to_fill(edited_v, edited_f, options, check)
            on_filled = np.zeros(len(edited_v), bool)
            for _, l in edited_todo:
                on_filled[l] = True
            # a hole the edits grew past the size limits would stay open, wider than it was: edit the others only
            still = [bool(on_filled[l].any()) for l in edit_loops]
            if all(still):
                report.rim = edits
                vertices, faces = edited_v, edited_f
                loops, todo = _holes_to_fill(vertices, faces, options, report)
                if not todo:
                    return vertices, faces, report
                index = _MeshIndex(vertices, faces)
                break
            edit_loops = [l for l, ok in zip(edit_loops, still) if ok]
    return _fill(vertices, faces, index, todo, options, step, report)


def _fill(vertices, faces, index: "_MeshIndex", todo, options: HoleOptions, step, report: HoleReport):
    n = len(vertices)
    step(0.1, f"triangulating {len(todo)} holes")
    in_any_loop = np.zeros(n, bool)
    for _, loop in todo:
        in_any_loop[loop] = True
    near_faces = faces[in_any_loop[faces].any(axis=1)]
    frames, planar = [], []
    for _, loop in todo:
        ring = _faces_touching(near_faces, loop, n)
        frame = hole_frame(vertices, loop, ring)
        frames.append(frame)
        planar.append(options.planar and is_height_field(frame, vertices, loop, ring))
    batches = []
    for kind in (True, False):
        members = [h for h in range(len(todo)) if planar[h] == kind]
        if members:
            batches.append((members, _patch_batch(vertices, faces, index, [todo[h][1] for h in members],
                                                  [frames[h] for h in members] if kind else None, options, step,
                                                  report)))
    # loop copies of every batch first, then every batch's new vertices
    n_loop = sum(len(b.loop_vertices) for _, b in batches)
    points = [b.points[:len(b.loop_vertices)] for _, b in batches] + [b.points[len(b.loop_vertices):]
                                                                     for _, b in batches]
    points = np.vstack(points)
    patch_faces, global_of_loop, hole_of_vertex = [], [], []
    loop_at, new_at = 0, n_loop
    for members, b in batches:
        k = len(b.loop_vertices)
        remap = np.concatenate([loop_at + np.arange(k), new_at + np.arange(len(b.points) - k)])
        patch_faces.append(remap[b.faces])
        global_of_loop.append(b.loop_vertices)
        hole_of_vertex.append(np.asarray(members)[b.hole_of_loop_vertex])
        loop_at += k
        new_at += len(b.points) - k
    patch_faces = np.vstack(patch_faces)
    global_of_loop = np.concatenate(global_of_loop)
    hole_of_vertex = np.concatenate(hole_of_vertex)
    for h, (record, _) in enumerate(todo):
        record.method = "planar" if planar[h] else "spatial"
    step(0.95, "writing patches")
    n_new = len(points) - n_loop
    to_global = np.concatenate([global_of_loop, n + np.arange(n_new)])
    new_vertices = np.vstack([vertices, points[n_loop:]])
    # group the appended vertices and faces by hole so each hole owns one contiguous range
    face_hole, new_vertex_hole = _hole_of_patch_elements(patch_faces, hole_of_vertex, len(points))
    vertex_order = np.argsort(new_vertex_hole, kind="stable")
    renumber = np.arange(len(to_global))
    renumber[n_loop + vertex_order] = n_loop + np.arange(n_new)
    face_order = np.argsort(face_hole, kind="stable")
    new_faces = to_global[renumber[patch_faces[face_order]]]
    new_vertices[n:] = new_vertices[n + vertex_order]
    counts_f = np.bincount(face_hole, minlength=len(todo))
    counts_v = np.bincount(new_vertex_hole, minlength=len(todo))
    first_f = len(faces) + np.r_[0, np.cumsum(counts_f)[:-1]]
    first_v = n + np.r_[0, np.cumsum(counts_v)[:-1]]
    for h, (record, _) in enumerate(todo):
        record.filled = True
        record.new_faces, record.first_face = int(counts_f[h]), int(first_f[h])
        record.new_vertices, record.first_vertex = int(counts_v[h]), int(first_v[h])
    return new_vertices, np.vstack([faces, new_faces]), report


def _faces_touching(faces: np.ndarray, loop: np.ndarray, n: int) -> np.ndarray:
    mark = np.zeros(n, bool)
    mark[loop] = True
    return faces[mark[faces].any(axis=1)]


@dataclass
class _Batch:
    """Patches of some holes: points (p,3) world, loop copies first (loop_vertices (k,) their mesh
    vertices), faces (f,3) into points, hole_of_loop_vertex (k,) index into the batch's holes."""

    points: np.ndarray
    faces: np.ndarray
    loop_vertices: np.ndarray
    hole_of_loop_vertex: np.ndarray


def _patch_batch(vertices, faces, index: "_MeshIndex", loops, frames, options: HoleOptions, step,
                 report: HoleReport) -> _Batch:
    """Triangulate, refine and shape the patches of ``loops``: in each hole's plane when ``frames``
    are given (:mod:`.height_patch`), else in space (refinement and fairing of 3D positions)."""
    n = len(vertices)
    points, sigma, patch_faces, locked, hole_of_vertex = [], [], [], [], []
    offset = 0
    chords = [index.existing_chords(loop) for loop in loops]
    if frames is not None:
        # in the plane every face around the hole faces +height: the triangulation's dihedral term
        # then only keeps new triangles from folding over
        inputs = [(frame.to_plane(vertices[loop]) * [1.0, 1.0, 0.0], np.tile([0.0, 0.0, 1.0], (len(loop), 1)), c)
                  for loop, frame, c in zip(loops, frames, chords)]
    else:
        inputs = [(vertices[loop], index.outside_normals(loop), c) for loop, c in zip(loops, chords)]
    triangulations = triangulate_holes(inputs, options.max_triangulation_loop)
    for h, (loop, tris) in enumerate(zip(loops, triangulations)):
        points.append(inputs[h][0])
        target = _target_lengths(index, options)[loop]
        sigma.append(target)
        patch_faces.append(tris + offset)
        i, k = np.nonzero(np.triu(chords[h]))
        locked.append(np.stack([i, k], 1) + offset)
        hole_of_vertex.append(np.full(len(loop), h))
        offset += len(loop)
    n_loop = offset
    points, sigma = np.vstack(points), np.concatenate(sigma)
    patch_faces, locked = np.vstack(patch_faces), np.vstack(locked)
    global_of_loop, hole_of_vertex = np.concatenate(loops), np.concatenate(hole_of_vertex)
    locked_keys = topology.edge_keys(locked[:, 0], locked[:, 1], n_loop)
    step(0.3, "refining patches")
    if options.refine:
        points, sigma, patch_faces = refine_patches(points, sigma, patch_faces, locked_keys, options.density)
    if frames is not None:
        if options.refine:
            for _ in range(options.quality_rounds):
                points, sigma, patch_faces = improve_patches(points, sigma, patch_faces, n_loop, locked_keys,
                                                             planar=True)
            for _ in range(PLANAR_RELAXATION_ROUNDS):
                points = tangential_relaxation(points, patch_faces, n_loop)
                patch_faces, _ = delaunay_flips(points, patch_faces, _rekey(locked_keys, n_loop, len(points)))
            points, patch_faces = relocate_for_angles(points, patch_faces, n_loop)
            patch_faces, _ = delaunay_flips(points, patch_faces, _rekey(locked_keys, n_loop, len(points)))
        if options.fairing_order and len(points) > n_loop:
            step(0.5, "fairing patches")
            problem = height_problem(vertices, faces, loops, frames)
            points, its = lift(problem, points, patch_faces, options.fairing_order)
            report.fairing_iterations += its
        # each point in its hole's frame: back to the world
        face_hole, new_hole = _hole_of_patch_elements(patch_faces, hole_of_vertex, len(points))
        owner = np.concatenate([hole_of_vertex, new_hole])
        world = np.empty_like(points)
        for h, frame in enumerate(frames):
            at = owner == h
            world[at] = frame.to_world(points[at])
        world[:n_loop] = vertices[global_of_loop]  # exactly the mesh's own loop vertices
        points = world
    elif options.fairing_order and len(points) > n_loop:
        in_loop = np.zeros(n, bool)
        in_loop[global_of_loop] = True
        ring_faces = faces[in_loop[faces].any(axis=1)]
        fairing = _PatchFairing(vertices, ring_faces, global_of_loop, options.fairing_order, options.fairing_weights)
        step(0.5, "fairing patches")
        points, its = fairing(points, patch_faces)
        report.fairing_iterations += its
        for _ in range(options.quality_rounds if options.refine else 0):
            # remesh on the faired shape, whose edges decide the final triangle quality, and fair again
            points, sigma, patch_faces = improve_patches(points, sigma, patch_faces, n_loop, locked_keys)
            points, its = fairing(points, patch_faces)
            report.fairing_iterations += its
            points = tangential_relaxation(points, patch_faces, n_loop)
    return _Batch(points=points, faces=patch_faces, loop_vertices=global_of_loop, hole_of_loop_vertex=hole_of_vertex)


class _PatchFairing:
    """Fairs the new vertices of all patches, with the loops and their one-ring held fixed."""

    def __init__(self, vertices, ring_faces, global_of_loop, order, weights):
        self.vertices, self.ring_faces, self.order, self.weights = vertices, ring_faces, order, weights
        self.global_of_loop = global_of_loop

    def __call__(self, points, patch_faces):
        n, n_loop = len(self.vertices), len(self.global_of_loop)
        to_global = np.concatenate([self.global_of_loop, n + np.arange(len(points) - n_loop)])
        merged = np.vstack([self.vertices, points[n_loop:]])
        faired, its = fair(merged, np.vstack([self.ring_faces, to_global[patch_faces]]),
                           n + np.arange(len(points) - n_loop), self.order, weights=self.weights)
        points = points.copy()
        points[n_loop:] = faired[n:]
        return points, its


def _hole_of_patch_elements(patch_faces, hole_of_loop_vertex, n_points):
    """Hole index of every patch face and every new vertex (each hole's patch is one piece)."""
    m = len(patch_faces)
    label = topology.face_components(patch_faces, n_points)
    vertex_label = np.zeros(n_points, np.int64)
    vertex_label[patch_faces.ravel()] = np.repeat(label, 3)
    n_loop = len(hole_of_loop_vertex)
    hole_of_label = np.zeros(m + n_points, np.int64)
    hole_of_label[vertex_label[:n_loop]] = hole_of_loop_vertex
    return hole_of_label[label], hole_of_label[vertex_label[n_loop:]]
