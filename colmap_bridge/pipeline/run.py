"""``reconstruct``: a capture folder -> OUT/ with one folder per frame and a manifest.json."""
from __future__ import annotations

import datetime
import json
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import __version__
from ..cancel import CancelToken
from ..errors import BridgeError
from ..rig.capture import Capture, CaptureOptions, load_capture
from .frame import FrameResult, frame_folder, run_frame
from ..contract import manifest
from ..mvs.registry import parse_matchers
from ..progress import Progress
from .options import ReconstructOptions
from .stages import RECORD_DIR
from .preflight import check_before_work

GT_FOLDER = "ground_truth"


@dataclass
class ReconstructResult:
    out: Path
    manifest: Path
    frames: list[FrameResult] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the capture check converted or left out


def rig_up(capture: Capture) -> np.ndarray:
    """World "up": the mean of the cameras' image-up directions (image y points down)."""
    up = -np.mean([c.rotation[1] for c in capture.rig.cameras], axis=0)
    return up / np.linalg.norm(up)


def ground_truth_for(gt, capture: Capture, key: str) -> Path | None:
    """A frame's ground-truth mesh: the given mesh, ``<folder>/frame_<key>/mesh.ply``, or with
    "auto" the capture's own ``ground_truth/`` folder if it has one."""
    if gt is None:
        return None
    if str(gt) == "auto":
        folder = capture.root / GT_FOLDER
        candidate = folder / frame_folder(key) / "mesh.ply"
        return candidate if candidate.is_file() else None
    gt = Path(gt)
    if gt.is_dir():
        candidate = gt / frame_folder(key) / "mesh.ply"
        if not candidate.is_file():
            raise BridgeError(f"ground-truth folder has no mesh for frame {key} (expected {candidate})", file=gt, field="gt")
        return candidate
    if not gt.is_file():
        raise BridgeError("ground-truth mesh does not exist", file=gt, field="gt")
    if len(capture.frames) > 1:
        raise BridgeError("one ground-truth mesh for several frames; give a folder with frame_<key>/mesh.ply",
                          file=gt, field="gt")
    return gt


def manifest_entry(result: FrameResult, out: Path) -> dict:
    return manifest.frame_entry(out, result.key, workspace=result.workspace, fused=result.fused, mesh=result.mesh,
                                report=result.report, quality=result.quality)


def write_manifest(out: Path, capture: Capture, frames: list, matchers: tuple[str, ...], *,
                   failures: list[dict] | None = None) -> Path:
    """OUT/manifest.json (contract/manifest.py). ``frames``: FrameResults or ready entries (dicts). Frames of
    earlier runs whose folders are still there stay listed; ``failures`` (records with a "name") go to
    "failed", and an earlier run's entry of a frame that fails now is dropped (its outputs are stale), as
    is an earlier failure of a frame given in ``frames``."""
    fresh = {e["name"]: e for e in (manifest_entry(r, out) if isinstance(r, FrameResult) else r for r in frames)}
    failed = {k: f for k, f in manifest.earlier_failures(out).items() if k not in fresh}
    failed |= {f["name"]: f for f in failures or ()}
    entries = {k: e for k, e in manifest.earlier_frames(out, lambda name: (out / frame_folder(name)).is_dir()).items()
               if k not in failed} | fresh
    rig = capture.rig
    return manifest.write_manifest(out, up=rig_up(capture),
                                   roles={c.name: rig.roles[c.name].value for c in rig.cameras},
                                   pairs=[(p.reference, p.source) for p in rig.pairs], frames=entries, matchers=matchers,
                                   capture=capture.root, bridge_version=__version__, failed=failed)


def reconstruct(capture: str | Path, out: str | Path, options: ReconstructOptions = ReconstructOptions(), *,
                progress: Progress | None = None, cancel: CancelToken | None = None, log=None) -> ReconstructResult:
    """Capture folder -> OUT/frame_<key>/{workspace/, fused.ply(.vis), mesh.ply, report.json/html, params.json,
    timings.json, logs/} and OUT/manifest.json. Stages whose inputs and parameters did not change are skipped
    (``options.force`` redoes them). Bad input raises a BridgeError naming the file and field."""
    cancel = cancel or CancelToken()
    out = Path(out)
    cap, options, matchers = prepare(capture, options, workers=1)
    gts = {f.key: ground_truth_for(options.gt, cap, f.key) for f in cap.frames}
    out_is_new = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    result = ReconstructResult(out, out / manifest.FILE, notes=list(cap.check_notes))
    for frame in cap.frames:
        cancel.check()
        folder = out / frame_folder(frame.key)
        folder_is_new = not folder.exists()
        try:
            result.frames.append(_reconstruct_frame(cap, frame, out, options, matchers, gts[frame.key],
                                                    progress=progress, cancel=cancel, log=log))
        except BaseException:
            if folder_is_new:
                drop_unfinished(folder, out if out_is_new else None)
            raise
    ran = {m for fr in result.frames for m in fr.matchers}
    write_manifest(out, cap, result.frames, tuple(m for m in matchers if m in ran) or matchers)
    return result


def prepare(capture: str | Path, options: ReconstructOptions, *,
            workers: int | None = None) -> tuple[Capture, ReconstructOptions, tuple[str, ...]]:
    """The capture (its selected frames) at its absolute path, so that files recording it are the same from
    any working folder or machine; the checked, resolved options; the matchers. The capture's images, the
    matchers' needs and (for ``workers`` frames at once on this machine; None: not here) the memory are
    checked first (preflight.py); the capture check's notes land in ``Capture.check_notes``."""
    options = options.validate().resolved()
    matchers = parse_matchers(options.matchers)
    cap = load_capture(Path(capture).absolute(), CaptureOptions(reader=options.reader, frames=options.frames,
                                                                 missing=options.missing))
    cap.check_notes = check_before_work(cap, options, matchers, workers=workers).notes
    return cap, options, matchers


def reconstruct_frame(capture: str | Path, out: str | Path, key: str,
                      options: ReconstructOptions = ReconstructOptions(), *, progress: Progress | None = None,
                      cancel: CancelToken | None = None, log=None) -> FrameResult:
    """One frame of a capture into OUT/frame_<key>/, the same files ``reconstruct`` writes for it, and its
    result; writes no OUT/manifest.json (whoever runs the frames writes that once, for all)."""
    cap, options, matchers = prepare(capture, replace(options, frames=(key,)))
    (frame,) = cap.frames
    return _reconstruct_frame(cap, frame, Path(out), options, matchers, ground_truth_for(options.gt, cap, key),
                              progress=progress, cancel=cancel or CancelToken(), log=log)


def _reconstruct_frame(cap: Capture, frame, out: Path, options: ReconstructOptions, matchers, gt, *,
                       progress: Progress | None, cancel: CancelToken, log) -> FrameResult:
    logger = FrameLog(out / frame_folder(frame.key) / "logs" / "reconstruct.log", log)
    logger(f"reconstruct {cap.root} frame {frame.key} with "
           f"{', '.join(matchers) if options.matchers is not None else 'auto matchers'} (colmap-bridge {__version__})")
    # None (auto): the frame's workspace decides (pipeline/matchers.py)
    return run_frame(cap, frame, out, options, options.matchers, gt_mesh=gt, up=rig_up(cap), cancel=cancel, progress=progress,
                     log=logger)


def drop_unfinished(folder: Path, out: Path | None) -> None:
    """Remove a frame folder this run made if no stage in it finished (only a log and a "running"
    record: nothing a rerun could use), and ``out`` too if that leaves it empty."""
    for record in (folder / RECORD_DIR).glob("*.json"):
        try:
            if json.loads(record.read_text()).get("status") == "done":
                return
        except (OSError, ValueError):
            continue
    shutil.rmtree(folder, ignore_errors=True)
    if out is not None and out.is_dir() and not any(out.iterdir()):
        out.rmdir()


class FrameLog:
    """Appends timestamped lines to a frame's log (a log may end mid-run; it is a log)."""

    def __init__(self, path: Path, echo=None):
        self.path = path
        self.echo = echo
        path.parent.mkdir(parents=True, exist_ok=True)

    def __call__(self, message: str) -> None:
        stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(f"{stamp} {message}\n")
        if self.echo:
            self.echo(message)
