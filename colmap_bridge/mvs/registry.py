"""The dense matchers, one entry each: its name, options, the maps it writes and the images it covers.

Stages downstream (fusion, the report, the pipeline) look matchers up here instead of naming
them; ``ReconstructOptions`` holds each matcher's options in a field named as the matcher. A matcher writes, for every image it covers,
``stereo/{depth,normal}_maps/<image>.<map_kind>.bin`` (and ``confidence_maps/`` if
``writes_confidence``: 0..1 per pixel, 0 = none) in COLMAP's dense-map layout.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..cancel import CancelToken
from ..errors import OptionsError
from ..progress import Progress
from ..workspace import DenseWorkspace
from .bounds import clip_to_hull
from .patchmatch import PatchMatchOptions, patch_match
from .seedgrow import SeedGrowOptions, seed_grow
from .seedgrow.outputs import KIND as SEEDGROW_KIND
from .seedgrow.views import paired_images
from ..volume.matcher import KIND as CARVE_KIND, CarveMatcherOptions, run_carve

PATCHMATCH = "patchmatch"
SEEDGROW = "seedgrow"
CARVE = "carve"


@dataclass(frozen=True)
class Matcher:
    name: str
    options_type: type
    map_kind: str  # the <kind> of its map files
    writes_confidence: bool
    # the images it writes maps for in a workspace
    covers: Callable[[DenseWorkspace], list[str]]
    # (workspace, options, *, resume, progress, cancel) -> statistics; ``resume`` keeps finished pieces
    run: Callable[..., dict]
    # files beyond its maps that a run writes (the stage runner digests them)
    extra_outputs: Callable[[DenseWorkspace], list[Path]] = lambda ws: []
    # files beyond the workspace's images, model and stereo config that a run reads
    extra_inputs: Callable[[DenseWorkspace], list[Path]] = lambda ws: []
    # run when no matchers are named (an optional matcher runs only when asked for)
    default: bool = True
    # a last resort: fusion keeps its pixel only where no other matcher gave that pixel a depth
    fallback: bool = False

    def map_files(self, ws: DenseWorkspace, image: str) -> list[Path]:
        """Depth, normal (and confidence) map of ``image``."""
        what = ("depth", "normal") + (("confidence",) if self.writes_confidence else ())
        return [ws.map_path(image, self.map_kind, w) for w in what]

    def outputs(self, ws: DenseWorkspace) -> list[Path]:
        return [p for image in self.covers(ws) for p in self.map_files(ws, image)] + self.extra_outputs(ws)


def _run_patchmatch(workspace: Path, options: PatchMatchOptions, *, resume: bool, progress: Progress | None,
                    cancel: CancelToken) -> dict:
    timings = patch_match(workspace, options, force=not resume, progress=progress, cancel=cancel)
    return {"images": {t.name: {"photometric_s": t.photometric_s, "geometric_s": t.geometric_s,
                                "valid_pixels": t.valid_pixels} for t in timings}}


def _run_seedgrow(workspace: Path, options: SeedGrowOptions, *, resume: bool, progress: Progress | None,
                  cancel: CancelToken) -> dict:
    # seed-and-grow keeps finished frames by its own record (same options), so resume needs nothing more
    seed_grow(workspace, options, progress=progress, cancel=cancel)
    # with a visual hull, what grew outside it goes (the hull stage's depth bounds, if any)
    ws = DenseWorkspace(workspace)
    return {"outside_hull": clip_to_hull(ws, paired_images(ws), SEEDGROW_KIND)}


def _run_carve(workspace: Path, options: CarveMatcherOptions, *, resume: bool, progress: Progress | None,
               cancel: CancelToken) -> dict:
    return run_carve(workspace, options, resume=resume, progress=progress, cancel=cancel)


MATCHERS: dict[str, Matcher] = {
    PATCHMATCH: Matcher(PATCHMATCH, PatchMatchOptions, "geometric", False,
                        covers=lambda ws: list(ws.sources), run=_run_patchmatch),
    SEEDGROW: Matcher(SEEDGROW, SeedGrowOptions, SEEDGROW_KIND, True, covers=paired_images, run=_run_seedgrow,
                      extra_outputs=lambda ws: sorted((ws.path / "stereo" / SEEDGROW_KIND).glob("*.ply"))),
    # space carving inside the visual hull (volume/matcher.py): every stereo image, low confidence
    CARVE: Matcher(CARVE, CarveMatcherOptions, CARVE_KIND, True, covers=lambda ws: list(ws.stereo_images),
                   run=_run_carve, extra_inputs=lambda ws: [ws.path / "hull"], default=False, fallback=True),
}
MATCHER_NAMES = tuple(MATCHERS)
DEFAULT_MATCHERS = tuple(n for n, m in MATCHERS.items() if m.default)


def matcher(name: str) -> Matcher:
    try:
        return MATCHERS[name]
    except KeyError:
        raise OptionsError(f"unknown matcher {name!r}, expected one of {', '.join(MATCHER_NAMES)}",
                           field="matchers") from None


def parse_matchers(text: str | tuple[str, ...] | list[str] | None) -> tuple[str, ...]:
    """'patchmatch,seedgrow' (or a sequence) -> a checked tuple; None = every default matcher."""
    if text is None:
        return DEFAULT_MATCHERS
    names = tuple(n.strip() for n in (text.split(",") if isinstance(text, str) else text) if n.strip())
    unknown = [n for n in names if n not in MATCHERS]
    if unknown or not names:
        raise OptionsError(f"unknown matcher {unknown[0] if unknown else '(none)'!r}, expected a comma list of "
                           f"{', '.join(MATCHER_NAMES)}", field="matchers")
    if len(set(names)) != len(names):
        raise OptionsError(f"matcher listed twice in {','.join(names)!r}", field="matchers")
    return names


def covered(ws: DenseWorkspace, matchers: tuple[str, ...]) -> list[tuple[str, str]]:
    """(image, matcher) for every image each matcher covers, matcher by matcher."""
    return [(image, m) for m in matchers for image in MATCHERS[m].covers(ws)]
