"""What a run needs, checked before its first stage: images, cameras and pairs, memory.

Everything here is knowable from the capture and the options alone, so a run that would stop
after minutes of import and matching stops at second zero instead, saying what to change.
"""
from __future__ import annotations

from ..colmap_model.workspace import source_views
from ..errors import CaptureError, OptionsError
from ..mvs.registry import PATCHMATCH, SEEDGROW
from ..rig.capture import Capture
from ..rig.capture_check import CaptureCheck, check_capture
from .options import ReconstructOptions
from .resources import check_memory


def check_stage_needs(cap: Capture, matchers: tuple[str, ...], *, auto: bool = False) -> None:
    """Raise naming the cameras, pairs or option a chosen matcher lacks. ``auto`` (no --matchers): seed-and-grow
    runs only where there are pairs (pipeline/matchers.py), so a rig without any is no error."""
    rig = cap.rig
    stereo = [c.name for c in rig.stereo_cameras]
    if len(stereo) < 2:
        raise CaptureError(f"dense matching needs at least two stereo cameras, the rig has {len(stereo)}"
                           f"{' (' + ', '.join(stereo) + ')' if stereo else ''}; give more cameras the stereo role "
                           f"(STEREO_ image names or rig.toml)", file=cap.root, field="roles")
    if SEEDGROW in matchers and not rig.pairs and not auto:
        others = [m for m in matchers if m != SEEDGROW]
        fix = f"--matchers {','.join(others)}" if others else f"--matchers {PATCHMATCH}"
        raise OptionsError(f"{SEEDGROW} matches stereo pairs and this rig has none (stereo cameras "
                           f"{', '.join(stereo)}); run with {fix}, or name pairs in rig.toml", field="matchers")
    if PATCHMATCH in matchers:
        sources = source_views(cap)
        alone = [name for name in stereo if not sources.get(name)]
        if len(alone) == len(stereo):
            raise OptionsError(f"{PATCHMATCH} finds no source camera for any stereo camera ({', '.join(stereo)}); "
                               f"check the rig's poses with validate-rig", field="matchers")


def check_before_work(cap: Capture, options: ReconstructOptions, matchers: tuple[str, ...], *,
                      workers: int | None) -> CaptureCheck:
    """The capture check (every image decoded), the matchers' needs, and the memory of ``workers``
    frames at once (None: workers elsewhere, whose memory is theirs to know). Raises a BridgeError."""
    check = check_capture(cap)
    check_stage_needs(cap, matchers, auto=options.matchers is None)
    if workers is not None:
        check_memory(cap, options, matchers, workers=workers)
    return check

