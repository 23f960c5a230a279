"""The stereo pairs of a workspace (any orientation), frame by frame, as loaded views."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...workspace import DenseWorkspace, View


@dataclass
class PairJob:
    frame: str
    ref: str  # camera names
    tgt: str

    @property
    def label(self) -> str:
        return f"{self.ref}_{self.tgt}" if self.frame is None else f"{self.frame}/{self.ref}_{self.tgt}"


def pair_jobs(ws: DenseWorkspace) -> list[PairJob]:
    """Every stereo pair (workspace.json "pairs", ordered [reference, target]) of every frame that has images of both cameras."""
    return [PairJob(frame, a, b) for frame, images in sorted(ws.meta.frames.items())
            for a, b in ws.meta.pairs if a in images and b in images]


def paired_images(ws: DenseWorkspace) -> list[str]:
    """The images seed-and-grow writes maps for: both cameras of every pair job."""
    return [ws.image_name(j.frame, c) for j in pair_jobs(ws) for c in (j.ref, j.tgt)]


class WorkspaceViews:
    """A workspace's pair jobs and their views, loaded once at the matching size."""

    def __init__(self, workspace: str | Path | DenseWorkspace, max_image_size: int | None = None):
        self.ws = workspace if isinstance(workspace, DenseWorkspace) else DenseWorkspace(workspace)
        self.workspace = self.ws.path
        self.max_image_size = max_image_size
        self.ws.meta  # noqa: B018 (a workspace without workspace.json fails here, before any work)
        self.rec = self.ws.reconstruction
        self._cache: dict[tuple[str, str], View] = {}

    def jobs(self) -> list[PairJob]:
        return pair_jobs(self.ws)

    def image_name(self, frame: str, camera: str) -> str:
        return self.ws.image_name(frame, camera)

    def depth_range(self, frame: str, camera: str) -> tuple[float, float] | None:
        return self.ws.depth_range(self.image_name(frame, camera))

    def view(self, frame: str, camera: str) -> View:
        key = (frame, camera)
        if key not in self._cache:
            self._cache[key] = self.ws.load(self.image_name(frame, camera), self.max_image_size)
        return self._cache[key]


class PairViews:
    """Two loaded views as a one-pair, one-frame workspace (the matcher's Python API for a pair
    held in memory: a calibrated stereo camera, a rectified pair with a focal length and baseline)."""

    FRAME = "pair"

    def __init__(self, ref: View, tgt: View, depth_range: tuple[float, float] | None = None):
        self._depth_range = depth_range
        if ref.image is None or tgt.image is None:
            raise ValueError("PairViews needs views with their grey images loaded")
        self._views = {ref.camera or "ref": ref, tgt.camera or "tgt": tgt}
        self._jobs = [PairJob(self.FRAME, *self._views)]

    def jobs(self) -> list[PairJob]:
        return list(self._jobs)

    def image_name(self, frame: str, camera: str) -> str:
        return self._views[camera].name

    def view(self, frame: str, camera: str) -> View:
        return self._views[camera]

    def depth_range(self, frame: str, camera: str) -> tuple[float, float] | None:
        return self._depth_range
