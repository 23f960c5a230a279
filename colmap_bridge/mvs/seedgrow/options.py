"""Seed-and-grow options, named as the legacy face system's parameter file names them.

The legacy names keep their meaning and defaults; the remaining fields are ours and say what the
legacy description leaves open (thresholds it did not print, the noise model of its chi-squared).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from ...errors import BridgeError
from ...validation import at_least, check_fields, image_size, positive, require, size_or_none, within

LEGACY_NAMES = ("seed_xmin", "seed_xmax", "seed_ymin", "seed_ymax", "seed_zmin", "seed_zmax", "seedspacing",
                "fixedpatchdiameter", "adaptive", "precisionlimit", "maxskewerror", "seedchi2sigmalimit",
                "growchi2sigmalimit")
# Keys of the legacy file that belong to later stages (meshing, holes, smoothing): accepted, not used here.
OTHER_STAGE_NAMES = ("maxedgelen", "ftype", "maxpatchdiameter")
BOX_NAMES = ("seed_xmin", "seed_xmax", "seed_ymin", "seed_ymax", "seed_zmin", "seed_zmax")
LEGACY_BOX_MM = 300.0  # the legacy system's seed volume, +- this on each axis


@dataclass(frozen=True, kw_only=True)
class SeedGrowOptions:
    # Seed volume (world mm, the calibration's frame) and the spacing of its regular grid. All six
    # None (the default): no box; seeds on the pixel lattice, each searched over its image's depth
    # range in workspace.json (sparse points, else the rig's working volume), so any rig at any
    # distance seeds. Any one given: a box, the others at the legacy system's +-300 mm.
    seed_xmin: float | None = None
    seed_xmax: float | None = None
    seed_ymin: float | None = None
    seed_ymax: float | None = None
    seed_zmin: float | None = None
    seed_zmax: float | None = None
    seedspacing: float = 80.0
    # (ours) seed candidates also on a lattice of reference pixels this far apart (px; 0 = the
    # legacy grid alone), each searched over the seed volume's depths along its ray
    seed_pixel_step: int = 16
    # Correlation patch (pixels) and the NCC below which a larger patch is tried.
    fixedpatchdiameter: int = 16
    adaptive: float = 0.85
    # Two stereo pairs' points for the same surface must agree within this (mm).
    precisionlimit: float = 0.35
    # Largest disparity gradient (pixels of disparity per pixel) of the patch warp: beyond it the
    # surface is too oblique for the two views' patches to be compared.
    maxskewerror: float = 0.35
    seedchi2sigmalimit: float = 200.0
    growchi2sigmalimit: float = 1000.0

    # --- ours ---
    maxpatchdiameter: int = 32  # adaptive enlargement stops here
    # image noise sigma (grey levels of 255) of the chi-squared's photometric term and the texture
    # floor; 0 = measured per pair (noise.py): the texture floor from the images' noise, the
    # chi-squared unit from the residual the pair's seeds leave, so thresholds follow the images
    pixelnoise: float = 0.0
    pixelsigma: float = 0.1  # reprojection sigma (px) of the chi-squared's geometric term
    min_ncc_seed: float = 0.9
    seed_uniqueness: float = 0.9  # the second-best peak must stay below this share of the best
    min_ncc_grow: float = 0.6
    grow_search: int = 1  # integer disparities tried either side of the neighbour's
    max_disparity_step: float = 1.0  # largest disparity change between 8-neighbours (px)
    # growth runs in tiles of this size (px) on every core, carried across tile borders round by
    # round (0 = one best-first growth over the whole image, one core per pair): several of the
    # largest patch across, so that few pixels meet a border, and tens of tiles in an image for
    # an even load (measured: the accuracy of one growth on the sample and on cones)
    grow_tile: int = 192
    # grey level at or below which a pixel is the dark backdrop and stays out of correlation
    # windows (patches on the silhouette then match the subject alone); 0 = off
    background_level: float = 8.0
    min_texture: float = 2.0  # patches flatter than this many noise sigmas (grey-level std) are not matched
    lsm_iterations: int = 3
    # Gauss-Newton iterations of the growth's fits: they start from a neighbour's prediction,
    # usually within a tenth of a pixel, and the polish refits the disparity after (measured on
    # the sample: 2 gives the accuracy of 3 at 3/4 of the growth's time)
    grow_iterations: int = 2
    # the last fit of every point uses a small dense patch (px; 0 = off): measured on the sample,
    # 11 px gives a third less disparity error than the 16 px matching patch
    polish_diameter: int = 11
    polish_iterations: int = 2  # it starts from the growth fit, so fewer than lsm_iterations do
    median_max_diff: float = 2.0  # mm from the 5x5 median depth (0 = off), as PatchMatch's filter
    median_min_disparity: float = 1.0  # ... and px from the median's disparity: both must be exceeded
    min_ncc_confirm: float = 0.8  # a fit in the other pair below this neither confirms nor refutes a point
    max_image_size: int | None = None  # match downscaled images (longest side, px; None = full size), as PatchMatch
    cross_check: bool = True
    chi2_check: bool = True
    # (ours) each pair is matched the other way round too, and a point whose disparity the reverse
    # map contradicts by more than this (px) goes: a match of surface the other view cannot see
    # (occluded) or a wrong one (0 = off)
    left_right_max_diff: float = 1.0
    occlusion_margin: float = 3.0  # mm: the other pair's surface this much nearer means it cannot see the point
    # (ours) adaptive support weights in the matching cost (correlation and the growth's least-
    # squares fits; the final polish stays unweighted): a sample counts less the more its grey
    # level differs from the patch centre's, in both views, on a scale of this many noise sigmas
    # (0 = off, every sample counts alike), so a patch across a depth edge matches the surface its
    # centre lies on. Measured: on the cones pair smaller scales cut bad-2 further (8: 0.8 % at
    # half size) but on the face rig's smooth skin they select too few samples (coverage -2.6
    # points); 24 leaves the face rig as it was and adds density on the cones pair.
    support_contrast: float = 24.0
    # (ours) pixels by a depth edge of the grown map decide between the surfaces on either side
    # of it, each judged by its best window of this width that contains the pixel (px; 0 = off;
    # edges.py): growth's wide patch spills the nearer surface over the edge, a window this small
    # straddles it by a pixel or two. Measured on the cones pair (full size): bad-2 0.015 -> 0.010
    # at the same density; 3 and 7 did worse at half size; face rig: accuracy the same, coverage
    # 96.2 -> 96.1 % on one pair, 95.4 on the other as before.
    edge_window: int = 5

    def seed_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lower, upper) corners of the seed volume (world mm), or None: no box (the default)."""
        given = [getattr(self, n) for n in BOX_NAMES]
        if all(v is None for v in given):
            return None
        full = [LEGACY_BOX_MM * (1 if n.endswith("max") else -1) if v is None else v for n, v in zip(BOX_NAMES, given)]
        return np.array(full[0::2], float), np.array(full[1::2], float)

    def validate(self) -> "SeedGrowOptions":
        check_fields(self)
        box = self.seed_box()
        if box is not None:
            for axis, name in enumerate("xyz"):
                require(box[0][axis] < box[1][axis], f"seed_{name}min", f"a value below seed_{name}max ({box[1][axis]:g})",
                        box[0][axis])
        else:
            require(self.seed_pixel_step > 0, "seed_pixel_step",
                    "a lattice step > 0 px when no seed volume (seed_xmin..seed_zmax) is given", self.seed_pixel_step)
        positive(self, "seedspacing", "precisionlimit", "maxskewerror", "seedchi2sigmalimit", "growchi2sigmalimit",
                 "pixelsigma", "lsm_iterations", "grow_iterations")
        require(4 <= self.fixedpatchdiameter <= self.maxpatchdiameter, "fixedpatchdiameter",
                f"a diameter from 4 to maxpatchdiameter ({self.maxpatchdiameter})", self.fixedpatchdiameter)
        for name in ("adaptive", "min_ncc_seed", "seed_uniqueness", "min_ncc_grow", "min_ncc_confirm"):
            within(self, name, -1.0, 1.0)
        at_least(self, 0, "seed_pixel_step", "grow_search", "grow_tile", "max_disparity_step", "background_level", "min_texture", "polish_diameter",
                 "polish_iterations", "median_max_diff", "pixelnoise", "left_right_max_diff", "median_min_disparity",
                 "occlusion_margin", "support_contrast", "edge_window")
        image_size(self)
        return self

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _convert(name: str, kind: str, raw: str, *, file: Path | None = None):
    if kind == "int | None":  # a size; the legacy spelling of "no limit" is -1
        return size_or_none(_convert(name, "int", raw, file=file))
    if kind == "float | None":
        return _convert(name, "float", raw, file=file)
    try:
        if kind == "bool":
            if raw.lower() not in ("0", "1", "true", "false", "yes", "no", "on", "off"):
                raise ValueError
            return raw.lower() in ("1", "true", "yes", "on")
        return int(float(raw)) if kind == "int" else float(raw)
    except ValueError:
        raise BridgeError(f"expected {'true/false' if kind == 'bool' else 'a number'}, got {raw!r}", file=file,
                          field=name) from None


def parse_assignments(items: list[str]) -> dict:
    """``["seedspacing=40", ...]`` (the command line's --set) -> typed option values."""
    known = {f.name: f.type for f in fields(SeedGrowOptions)}
    out = {}
    for item in items:
        name, sep, raw = item.partition("=")
        name = name.strip().lower()
        if not sep or name not in known:
            raise BridgeError(f"expected NAME=VALUE with a seed-and-grow option name, got {item!r}", field="--set")
        out[name] = _convert(name, known[name], raw.strip())
    return out


_LINE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*[=:\s]\s*([^#;]+?)\s*(?:[#;].*)?$")


def read_parameter_file(path: str | Path, base: SeedGrowOptions = SeedGrowOptions()) -> SeedGrowOptions:
    """Options from a ``name value`` / ``name = value`` file as the legacy system wrote them."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise BridgeError(f"cannot read: {e.strerror}", file=path) from None
    known = {f.name: f.type for f in fields(SeedGrowOptions)}
    values = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip()[0] in "#;[":
            continue
        m = _LINE.match(line)
        if not m:
            raise BridgeError(f"line {number}: expected 'name value'", file=path)
        name, raw = m.group(1).lower(), m.group(2)
        if name in OTHER_STAGE_NAMES and name not in known:
            continue
        if name not in known:
            raise BridgeError(f"unknown parameter (seed-and-grow knows {', '.join(LEGACY_NAMES)} and more)",
                              file=path, field=name)
        values[name] = _convert(name, known[name], raw, file=path)
    try:
        return replace(base, **values).validate()
    except BridgeError as e:
        raise BridgeError(e.message, file=path, field=e.field) from None
