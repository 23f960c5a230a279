"""PatchMatch multi-view stereo over a COLMAP workspace: our CPU kernel, or COLMAP's CUDA one.

Reads ``stereo/patch-match.cfg`` and the undistorted model, writes
``stereo/{depth,normal}_maps/<image>.{photometric,geometric}.bin`` exactly as COLMAP does, so
``pycolmap.stereo_fusion`` and every tool downstream reads them unchanged. Finished maps are
kept, so an interrupted run resumes where it stopped.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from enum import StrEnum
from pathlib import Path

import cv2
import numpy as np

from ..cancel import CancelToken
from ..errors import WorkspaceError
from ..progress import Progress, Steps
from ..validation import at_least, check_fields, image_size, positive, require, within
from ..workspace import DenseWorkspace, View, shift_half_pixel
from ..workspace.config import PATCH_MATCH_CFG
from . import kernel
from .bounds import hull_bounds
from .noise import bright_level, image_noise


class Backend(StrEnum):
    AUTO = "auto"
    CPU = "cpu"
    CUDA = "cuda"


@dataclass(frozen=True, kw_only=True)
class PatchMatchOptions:
    """Named like COLMAP's PatchMatchOptions; defaults chosen by benchmarks/bench_patchmatch.py for the CPU."""

    window_radius: int = 4
    window_step: int = 2
    sigma_spatial: float | None = None  # None: the window radius
    # the bilateral weights' intensity scale, as a fraction of the image's bright level (its 99.5th
    # percentile) rather than of full scale, so a dark exposure weighs its window as a bright one does;
    # an image that reaches full scale gets COLMAP's meaning
    sigma_color: float = 0.2
    num_iterations: int = 5
    geom_consistency: bool = True
    geom_iterations: int = 1
    geom_consistency_regularizer: float = 0.3
    geom_consistency_max_cost: float = 3.0
    filter: bool = True
    filter_min_ncc: float = 0.1
    filter_min_triangulation_angle: float = 3.0
    # one consistent source keeps surface that only the vertical partner sees (COLMAP's default is 2)
    filter_min_num_consistent: int = 1
    filter_geom_consistency_max_cost: float = 1.5
    depth_min: float | None = None  # mm; None (both): from the sparse points
    depth_max: float | None = None
    max_image_size: int | None = None  # longest side (px) to match at; None: full size
    # windows whose intensity std is below this many times the image's own noise std are not matched
    # (a multiple of the noise keeps its meaning at any exposure): the std of pure noise in a 25-sample
    # window spreads by about sigma / sqrt(2 * 25), so white noise passes 1.5 sigma about once in a
    # thousand windows; real cameras' noise is partly correlated (demosaicing, compression), which the
    # estimate (second differences) under-reads, hence 3
    min_texture_snr: float = 3.0
    # final sub-step depth refinement with every pixel of the window (0 = off); relative depth step
    polish_step: float = 0.0002
    polish_radius: int = 3  # the dense window of the polish (every pixel, so smaller than window_radius)
    # drop pixels whose depth differs from their 5x5 median by more than this (mm; 0 = off): isolated
    # wrong matches, which no single-pixel test catches
    filter_median_max_diff: float = 2.0
    # photometric iterations run first at half resolution (4x cheaper), then refined at full size
    coarse_iterations: int = 3
    coarse_min_size: int = 600  # images smaller than this (longest side) start at full size
    seed: int = 0

    @property
    def spatial_sigma(self) -> float:
        return self.sigma_spatial if self.sigma_spatial is not None else float(self.window_radius)

    def validate(self) -> "PatchMatchOptions":
        check_fields(self)
        positive(self, "window_radius", "window_step", "sigma_spatial", "sigma_color", "num_iterations",
                 "geom_consistency_max_cost", "filter_geom_consistency_max_cost", "polish_radius", "coarse_min_size")
        at_least(self, 0, "geom_iterations", "geom_consistency_regularizer", "filter_min_triangulation_angle",
                 "filter_min_num_consistent", "min_texture_snr", "polish_step", "filter_median_max_diff",
                 "coarse_iterations", "seed")
        within(self, "filter_min_ncc", -1.0, 1.0)
        require(self.window_step <= self.window_radius, "window_step", f"at most window_radius ({self.window_radius})",
                self.window_step)
        require((self.depth_min is None) == (self.depth_max is None), "depth_min",
                "depth_min and depth_max both given, or both None (from the sparse points)", self.depth_min)
        if self.depth_min is not None:
            require(0 < self.depth_min < self.depth_max, "depth_max", f"above depth_min ({self.depth_min:g}) > 0",
                    self.depth_max)
        image_size(self)
        return self

    def colmap(self):
        """As pycolmap.PatchMatchOptions (COLMAP spells "automatic" -1)."""
        import pycolmap

        po = pycolmap.PatchMatchOptions()
        auto = {"sigma_spatial": -1.0, "depth_min": -1.0, "depth_max": -1.0, "max_image_size": -1}
        for key, value in asdict(self).items():
            if hasattr(po, key) and key != "seed":
                setattr(po, key, auto[key] if value is None else value)
        return po


@dataclass
class ImageTiming:
    name: str
    photometric_s: float = 0.0
    geometric_s: float = 0.0
    valid_pixels: int = 0


def _relative(ref: View, srcs: list[View]):
    Rs = np.stack([s.R @ ref.R.T for s in srcs])
    ts = np.stack([s.t - R @ ref.t for s, R in zip(srcs, Rs)])
    R_invs = np.transpose(Rs, (0, 2, 1)).copy()
    t_invs = np.stack([-Ri @ t for Ri, t in zip(R_invs, ts)])
    return Rs, ts, R_invs, t_invs


def _depth_range(rec, view: View, options: PatchMatchOptions, ws: DenseWorkspace | None = None) -> tuple[float, float]:
    """The options' range, else workspace.json's for this image (import-rig writes one for every image, from
    its sparse points or, where they are few, the working volume), else the sparse points'."""
    if options.depth_min is not None:
        return options.depth_min, options.depth_max
    if ws is not None and (known := ws.depth_range(view.name)) is not None:
        return known
    image = next(im for im in rec.images.values() if im.name == view.name)
    ids = [p.point3D_id for p in image.points2D if p.has_point3D()]
    if len(ids) < 10:
        raise WorkspaceError(f"image {view.name} sees {len(ids)} sparse points; give depth_min/depth_max",
                             field="depth range")
    xyz = np.array([rec.points3D[i].xyz for i in ids])
    z = (xyz @ view.R.T + view.t)[:, 2]
    lo, hi = np.percentile(z, [1, 99])
    margin = 0.25 * (hi - lo) + 0.02 * hi
    return max(lo - margin, 1e-3), hi + margin


class CpuPatchMatch:
    def __init__(self, workspace: Path, options: PatchMatchOptions, *, _finer: "CpuPatchMatch | None" = None):
        """``_finer``: build the coarse level of that matcher, sharing its model and configuration."""
        self.ws = _finer.ws if _finer else DenseWorkspace(workspace)
        self.workspace = self.ws.path
        self.options = options
        self.config = self.ws.sources
        self.rec = self.ws.reconstruction
        self._views: dict[str, View] = {}
        self._noise: dict[str, float] = {}
        self._bright: dict[str, float] = {}
        self._coarse_pm: CpuPatchMatch | None = None

    def view(self, name: str) -> View:
        """The view as matched: at the matching size, grey 0..1, shifted by half a pixel (see workspace.images)."""
        if name not in self._views:
            v = self.ws.load(name, self.options.max_image_size)
            full = self.ws.load(name).image / 255.0
            self._noise[name] = self._matched_noise(full, v.width)
            self._bright[name] = bright_level(full)
            self._views[name] = replace(v, image=shift_half_pixel(v.image / 255.0))
        return self._views[name]

    @staticmethod
    def _matched_noise(full: np.ndarray, width: int) -> float:
        """The pixel noise of the image as matched. Measured at full size, where the sensor's noise is
        white and texture is smoother than it (a downscaled image's texture would pass for noise),
        then carried through the downscaling (area averages of (full / width)^2 pixels divide it by
        full / width) and the half-pixel shift (four pixels averaged with equal weights: halved)."""
        return image_noise(full) * min(width / full.shape[1], 1.0) * 0.5

    def noise(self, name: str) -> float:
        """Std of the pixel noise in the view's matched image (see :func:`.noise.image_noise`)."""
        self.view(name)
        return self._noise[name]

    def sigma_color(self, name: str) -> float:
        """The bilateral intensity scale for the view (see PatchMatchOptions.sigma_color)."""
        self.view(name)
        return self.options.sigma_color * self._bright[name]

    def _setup(self, ref_name: str):
        o = self.options
        ref = self.view(ref_name)
        srcs = [self.view(n) for n in self.config[ref_name]]
        stats, coef, active = kernel.reference_stats(ref.image, o.window_radius, o.window_step, self.sigma_color(ref_name),
                                                     o.spatial_sigma, o.min_texture_snr * self.noise(ref_name))
        Rs, ts, R_invs, t_invs = _relative(ref, srcs)
        shape = ref.image.shape
        srcs_img = np.zeros((len(srcs),) + shape, dtype=np.float32)
        for i, s in enumerate(srcs):  # sources may differ in size; pad to the reference's
            h, w = min(shape[0], s.image.shape[0]), min(shape[1], s.image.shape[1])
            srcs_img[i, :h, :w] = s.image[:h, :w]
        # C order (stacking COLMAP's Fortran-order full-size K gives neither): one compiled kernel for every size
        Ks = np.ascontiguousarray(np.stack([s.K for s in srcs]))
        return ref, srcs, (stats, coef), active, Rs, ts, R_invs, t_invs, srcs_img, Ks

    def _coarse(self, size: int) -> "CpuPatchMatch":
        if self._coarse_pm is None:
            o = self.options
            coarse = replace(o, max_image_size=(size + 1) // 2, num_iterations=o.coarse_iterations, coarse_iterations=0,
                             filter=False, polish_step=0.0, geom_consistency=False)
            self._coarse_pm = CpuPatchMatch(self.workspace, coarse, _finer=self)
        return self._coarse_pm

    def run_image(self, ref_name: str, geometric: bool, raw: bool = False):
        """(depth (H, W), normal (H, W, 3), valid pixels); with ``raw`` the unfiltered planes
        ((H, W) depth, (3, H, W) normal, K) for seeding a finer level."""
        o = self.options
        ref, srcs, window, active, Rs, ts, R_invs, t_invs, srcs_img, Ks = self._setup(ref_name)
        # C order whatever the model gives (a full-size view's K comes from COLMAP in Fortran order): one
        # compiled kernel instead of one per memory layout
        K_ref = np.ascontiguousarray(ref.K, dtype=np.float64)
        Kinv = np.ascontiguousarray(np.linalg.inv(K_ref))
        h, w = ref.image.shape
        bounds = hull_bounds(self.ws, ref_name, (h, w))  # the visual hull's per-pixel range, if any
        # the hull's range replaces the sparse points' (a textureless subject may have none)
        dmin, dmax = (0.0, 0.0) if bounds is not None and o.depth_min is None else _depth_range(self.rec, ref, o, self.ws)
        if bounds is not None:
            active, dmin, dmax = bounds.narrow(active, dmin, dmax, fixed=o.depth_min is not None)
        src_depths = np.zeros((len(srcs), h, w), dtype=np.float32)
        if geometric:
            for i, s in enumerate(srcs):
                d = self.ws.read_map(s.name, "photometric")
                src_depths[i, :min(h, d.shape[0]), :min(w, d.shape[1])] = d[:h, :w]
            depth = self.ws.read_map(ref_name, "photometric").astype(np.float64)
            normal = np.transpose(self.ws.read_map(ref_name, "photometric", "normal"), (2, 0, 1)).astype(np.float64)
            # pixels the photometric pass dropped start again from a random plane
            seeded = depth > 0
            d0 = np.zeros((h, w))
            n0 = np.zeros((3, h, w))
            kernel.initialise(o.seed + 1, h, w, active & ~seeded, Kinv, dmin, dmax, d0, n0)
            if bounds is not None:
                bounds.spread(d0, dmin, dmax)
            depth = np.where(seeded, depth, d0)
            normal = np.where(seeded[None], normal, n0)
            iterations, first_it = o.geom_iterations, o.num_iterations
        else:
            depth = np.zeros((h, w))
            normal = np.zeros((3, h, w))
            kernel.initialise(o.seed, h, w, active, Kinv, dmin, dmax, depth, normal)
            if bounds is not None:
                bounds.spread(depth, dmin, dmax)
            iterations, first_it = o.num_iterations, 0
            if o.coarse_iterations > 0 and max(h, w) >= o.coarse_min_size:
                coarse = self._coarse(max(h, w))
                cd, cn, ck = coarse.run_image(ref_name, geometric=False, raw=True)
                kernel.upsample_planes(cd, cn, np.ascontiguousarray(np.linalg.inv(ck)), cd.shape[1] / w, Kinv, active, depth, normal)
                iterations, first_it = max(o.num_iterations - o.coarse_iterations, 1), o.coarse_iterations
        cost = np.empty((h, w))
        view_costs = np.empty((len(srcs), h, w))
        cams = (K_ref, Kinv, Ks, Rs, ts, o.window_radius, o.window_step)
        geo = (geometric, src_depths, R_invs, t_invs, o.geom_consistency_regularizer, o.geom_consistency_max_cost)
        kernel.evaluate_all(ref.image, srcs_img, *window, active, depth, normal, *cams, *geo, cost, view_costs)
        for it in range(first_it, first_it + iterations):
            perturb = 0.5 ** it
            for parity in (0, 1):
                kernel.sweep(parity, it, o.seed, ref.image, srcs_img, *window, active, depth, normal, cost, view_costs,
                             *cams, dmin, dmax, perturb, *geo)
        if raw:
            return depth, normal, K_ref
        if o.polish_step > 0 and geometric == o.geom_consistency:  # only the pass whose maps are the result
            kernel.polish(ref.image, srcs_img, active, depth, normal, view_costs, K_ref, Kinv, Ks, Rs, ts,
                          o.polish_radius, self.sigma_color(ref_name), o.spatial_sigma, o.polish_step)
        if bounds is not None:
            depth = bounds.clip(depth)
        if o.filter:
            depth = self._filter(ref, Kinv, srcs_img, window, active, depth, normal, Ks, Rs, ts, R_invs, t_invs,
                                 src_depths if geometric else None)
        normal_hw = np.transpose(normal, (1, 2, 0))
        normal_hw[depth <= 0] = 0
        return depth.astype(np.float32), normal_hw.astype(np.float32), int((depth > 0).sum())

    def _filter(self, ref, Kinv, srcs_img, window, active, depth, normal, Ks, Rs, ts, R_invs, t_invs, src_depths):
        o = self.options
        h, w = depth.shape
        n_src = len(srcs_img)
        keep = np.empty((h, w), dtype=np.bool_)
        geom = src_depths is not None
        K_ref = np.ascontiguousarray(ref.K, dtype=np.float64)
        kernel.consistent(srcs_img, *window, active, depth, normal, K_ref, Kinv, Ks, Rs, ts, o.window_radius,
                          o.window_step, o.filter_min_ncc, t_invs, np.cos(np.radians(o.filter_min_triangulation_angle)),
                          geom, src_depths if geom else np.zeros((n_src, 1, 1), dtype=np.float32), R_invs, t_invs,
                          o.filter_geom_consistency_max_cost, o.filter_min_num_consistent, keep)
        depth = np.where(keep, depth, 0.0)
        final = src_depths is not None or not o.geom_consistency  # the photometric maps feed the geometric pass
        if o.filter_median_max_diff > 0 and final:
            med = cv2.medianBlur(depth.astype(np.float32), 5)
            depth = np.where((med > 0) & (np.abs(depth - med) > o.filter_median_max_diff), 0.0, depth)
        return depth


def cuda_available() -> bool:
    import pycolmap

    if not getattr(pycolmap, "has_cuda", False):
        return False
    try:
        return pycolmap.get_num_cuda_devices() > 0
    except AttributeError:
        return True


def _run_cuda(workspace: Path, options: PatchMatchOptions) -> None:
    import pycolmap

    pycolmap.patch_match_stereo(str(workspace), options=options.colmap())


def patch_match(workspace: str | Path, options: PatchMatchOptions = PatchMatchOptions(), *,
                backend: Backend | str = Backend.AUTO, images: list[str] | None = None, force: bool = False,
                progress: Progress | None = None, cancel: CancelToken | None = None) -> list[ImageTiming]:
    """Depth and normal maps for every reference image of ``patch-match.cfg`` (or ``images``).

    Photometric maps for all images first (the geometric pass needs its sources'), then the
    geometric pass. Maps that already exist are reused unless ``force``.
    """
    options.validate()
    workspace = Path(workspace)
    backend = Backend(backend)
    if not (workspace / PATCH_MATCH_CFG).is_file():
        raise WorkspaceError("not a COLMAP dense workspace (no stereo/patch-match.cfg)", file=workspace)
    if backend is Backend.CUDA or (backend is Backend.AUTO and cuda_available()):
        if not cuda_available():
            raise WorkspaceError("the CUDA backend needs the pycolmap CUDA build and a GPU", file=workspace, field="backend")
        _run_cuda(workspace, options)
        return []
    cancel = cancel or CancelToken()
    pm = CpuPatchMatch(workspace, options)
    names = images or list(pm.config)
    unknown = [n for n in names if n not in pm.config]
    if unknown:
        raise WorkspaceError(f"image {unknown[0]!r} is not a reference image of patch-match.cfg", file=workspace, field="images")
    needed = set(names) | {s for n in names for s in pm.config[n]} if options.geom_consistency else set(names)
    timings = {n: ImageTiming(n) for n in names}
    kinds = ["photometric"] + (["geometric"] if options.geom_consistency else [])
    todo = {kind: [n for n in pm.config if n in (needed if kind == "photometric" else names)] for kind in kinds}
    steps = Steps(progress, "patch-match", sum(map(len, todo.values())), "map")
    for kind in kinds:
        for name in todo[kind]:
            if not force and pm.ws.map_path(name, kind).is_file() and pm.ws.map_path(name, kind, "normal").is_file():
                steps.advance()
                continue
            cancel.check()
            steps.start(f"{kind} {Path(name).stem}")
            t = time.perf_counter()
            depth, normal, valid = pm.run_image(name, geometric=(kind == "geometric"))
            # normal first: the depth map's presence marks the pair complete
            pm.ws.write_map(name, kind, normal, "normal")
            pm.ws.write_map(name, kind, depth)
            steps.advance()
            if name in timings:
                setattr(timings[name], f"{kind}_s", time.perf_counter() - t)
                timings[name].valid_pixels = valid
    return list(timings.values())
