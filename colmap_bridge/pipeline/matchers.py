"""Which matchers run on a frame: ``auto`` (the default) is PatchMatch on every stereo image, and
seed-and-grow where the workspace has pairs it can match.

Cameras in no pair are normal (a ring's odd camera, a rig of singles); fusion takes the maps
that exist. Seed-and-grow rectifies each pair before matching; a pair it cannot rectify (an
orientation it does not handle) would stop the whole frame, so the pairs are tried first, on
tiny stand-in images, and seed-and-grow is left out of a frame with a warning naming them.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import OptionsError
from ..mvs.registry import MATCHER_NAMES, PATCHMATCH, SEEDGROW, parse_matchers
from ..workspace import DenseWorkspace

AUTO = "auto"
_PROBE_SIZE = 64  # px, longest side of the stand-in images a pair is rectified at


@dataclass(frozen=True)
class FrameMatchers:
    names: tuple[str, ...]
    warnings: list[str] = field(default_factory=list)


def requested(matchers: tuple[str, ...] | None) -> tuple[str, ...]:
    """The matchers a run may use: the given ones, or with None (auto) every registered one."""
    return MATCHER_NAMES if matchers is None else parse_matchers(matchers)


def refused_pairs(ws: DenseWorkspace) -> list[tuple[str, str, str]]:
    """(reference, source, reason) of the workspace's pairs that seed-and-grow's rectification rejects."""
    from ..mvs.seedgrow.rectify import rectify
    from ..mvs.seedgrow.views import pair_jobs

    out = []
    seen = set()
    for job in pair_jobs(ws):
        if (job.ref, job.tgt) in seen:
            continue
        seen.add((job.ref, job.tgt))
        views = []
        for cam in (job.ref, job.tgt):
            v = ws.matching_view(ws.image_name(job.frame, cam), _PROBE_SIZE)
            views.append(replace(v, image=np.zeros((v.height, v.width), np.float32)))
        try:
            rectify(*views)
        except ValueError as e:
            out.append((job.ref, job.tgt, str(e)))
    return out


def frame_matchers(ws: DenseWorkspace, matchers: tuple[str, ...] | None) -> FrameMatchers:
    """The matchers to run on this frame's workspace. ``matchers`` None is auto: PatchMatch, plus
    seed-and-grow when there are pairs; given explicitly, seed-and-grow without any pair it can match is
    an error only when it is the only matcher asked for (else it is left out with a warning)."""
    from ..mvs.seedgrow.views import pair_jobs

    names = requested(matchers)
    auto = matchers is None
    warnings = []
    if SEEDGROW in names:
        jobs = pair_jobs(ws)
        refused = refused_pairs(ws) if jobs else []
        reason = None
        if not jobs:
            reason = "the workspace has no stereo pair with images"
        elif refused:
            reason = ("seed-and-grow cannot rectify " + ", ".join(f"{a}/{b} ({why})" for a, b, why in refused)
                      + "; PatchMatch covers these cameras")
        if reason is not None:
            if names == (SEEDGROW,):
                raise OptionsError(f"seedgrow alone cannot run here: {reason}", field="matchers")
            names = tuple(n for n in names if n != SEEDGROW)
            if not auto or jobs:  # auto on a rig without pairs is normal, nothing to warn about
                warnings.append(f"seedgrow left out: {reason}")
    if auto and PATCHMATCH not in names:  # auto always runs PatchMatch on every stereo image
        names = (PATCHMATCH,) + names
    return FrameMatchers(names, warnings)
