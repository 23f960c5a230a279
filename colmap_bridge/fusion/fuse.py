"""Both matchers' depth maps -> one fused cloud with ``pycolmap.stereo_fusion``."""
from __future__ import annotations

import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..cancel import CancelToken
from ..errors import WorkspaceError
from .cloud import FusedCloud, read_fused
from ..mvs.registry import MATCHER_NAMES
from ..validation import check_fields, image_size, positive, require
from ..workspace import DenseWorkspace
from .sources import CombineOptions
from .workspace import FusionWorkspace, build_fusion_workspace


@dataclass(frozen=True, kw_only=True)
class FusionOptions:
    """COLMAP's StereoFusionOptions where named alike; the defaults suit a rig of vertical pairs."""

    # 2: what one vertical pair alone sees (the sides of a face) is kept; COLMAP's 5 fuses nothing there
    min_num_pixels: int = 2
    max_num_pixels: int = 10000
    max_traversal_depth: int = 100
    max_reproj_error: float = 2.0
    max_depth_error: float = 0.01
    max_normal_error: float = 10.0
    check_num_images: int = 50
    max_image_size: int | None = None  # must match the size the depth maps were computed at; None: full size
    link_all_views: bool = True  # let fusion test every stereo view against every other (see workspace.py)
    combine: CombineOptions = field(default_factory=CombineOptions)
    # pixels a matcher that cross-checks its own pair (seed-and-grow) matched and fusion left out come
    # back as points where their neighbours agree (fusion/unfused.py): surface only one pair sees
    keep_pair_checked: bool = True
    # COLMAP fuses images in parallel tasks whose results vary in order and grouping run to run; one
    # thread makes fusion deterministic, so an unchanged rerun skips the stages after it
    num_threads: int = 1

    def validate(self) -> "FusionOptions":
        check_fields(self)
        positive(self, "min_num_pixels", "max_num_pixels", "max_traversal_depth", "max_reproj_error", "max_depth_error",
                 "max_normal_error", "check_num_images", "num_threads")
        require(self.min_num_pixels <= self.max_num_pixels, "min_num_pixels",
                f"at most max_num_pixels ({self.max_num_pixels})", self.min_num_pixels)
        image_size(self)
        return self

    def colmap(self):
        """As pycolmap.StereoFusionOptions (COLMAP spells "full size" -1)."""
        import pycolmap

        o = pycolmap.StereoFusionOptions()
        for key in ("min_num_pixels", "max_num_pixels", "max_traversal_depth", "max_reproj_error", "max_depth_error",
                    "max_normal_error", "check_num_images", "num_threads"):
            setattr(o, key, getattr(self, key))
        o.max_image_size = -1 if self.max_image_size is None else self.max_image_size
        return o

    def to_dict(self) -> dict:
        return asdict(self)


def _remap_visibility(cloud: FusedCloud, index_map: np.ndarray) -> FusedCloud:
    """Fusion-workspace image indices -> the frame workspace's, each camera once per point."""
    owner = cloud.point_of_each_view()
    real = index_map[cloud.vis_images].astype(np.int64)
    key = np.unique(owner * (int(index_map.max()) + 1) + real)
    owner, real = key // (int(index_map.max()) + 1), key % (int(index_map.max()) + 1)
    offsets = np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=len(cloud)))]).astype(np.int64)
    return FusedCloud(cloud.xyz, cloud.normals, cloud.colors, offsets, real.astype(np.uint32))


def _support(cloud: FusedCloud, fws: FusionWorkspace) -> dict[str, int]:
    """How many fused points each matcher (or both) contributed to."""
    matcher = np.array([MATCHER_NAMES.index(fws.matcher_of[n]) for n in fws.indexed])[cloud.vis_images]
    owner = cloud.point_of_each_view()
    has = np.zeros((len(cloud), len(MATCHER_NAMES)), dtype=bool)
    has[owner, matcher] = True
    out = {f"points_with_{m}": int(has[:, i].sum()) for i, m in enumerate(MATCHER_NAMES) if f"{m}_pixels" in fws.stats}
    used = [i for i in range(len(MATCHER_NAMES)) if has[:, i].any()]
    if len(used) == 2:
        out["points_with_both"] = int(has[:, used].all(axis=1).sum())
    return out


# neighbouring pixels of one visible surface differ by less than a pixel of disparity per pixel apart
# (the disparity-gradient limit of binocular matching: steeper, the surface would hide part of itself
# from one camera of the pair); a pixel whose neighbours all jump by more is a wrong match
PAIR_MATCH_ERROR_PX = 1.0


def _restore_pair_checked(workspace: Path, fws: FusionWorkspace, cloud: FusedCloud,
                          options: FusionOptions) -> tuple[FusedCloud, dict]:
    """fusion/unfused.py over the maps fusion took (after the combine rules) of the matchers that
    cross-check their own pair."""
    from ..mvs.registry import matcher as registered
    from ..mvs.seedgrow.views import pair_jobs
    from ..workspace.maps import map_path, read_map
    from .sources import SourceMaps, load_source
    from .unfused import restore_pair_checked

    ws = DenseWorkspace(workspace)
    maps = {}
    for vname in fws.names:
        m, real = fws.matcher_of[vname], fws.real_name[vname]
        if not registered(m).writes_confidence or registered(m).fallback:
            continue
        maps[(real, m)] = SourceMaps(read_map(map_path(fws.path, vname, "geometric")),
                                     read_map(map_path(fws.path, vname, "geometric", "normal")),
                                     load_source(ws, real, m).confidence)
    if not maps:
        return cloud, {}
    partners = {}
    for job in pair_jobs(ws):
        a, b = ws.image_name(job.frame, job.ref), ws.image_name(job.frame, job.tgt)
        partners[a], partners[b] = b, a
    return restore_pair_checked(ws, cloud, maps, partners, match_error_px=PAIR_MATCH_ERROR_PX,
                                min_confidence=options.combine.override_confidence)


def fuse(workspace: str | Path, matchers: tuple[str, ...], options: FusionOptions = FusionOptions(), *,
         scratch_dir: str | Path | None = None, cancel: CancelToken | None = None,
         keep_workspace: str | Path | None = None) -> tuple[FusedCloud, dict]:
    """Fuse ``matchers``' maps of ``workspace``'s stereo images; returns the cloud (visibility in the
    workspace's image indices) and statistics. The fusion workspace is built in a temporary folder
    under ``scratch_dir`` (default: the workspace) and removed, unless ``keep_workspace`` names a place."""
    options.validate()
    cancel = cancel or CancelToken()
    workspace = Path(workspace)
    scratch = Path(tempfile.mkdtemp(prefix=".tmp-fusion-", dir=scratch_dir or workspace))
    try:
        fws = build_fusion_workspace(workspace, scratch / "workspace", tuple(matchers), options.combine,
                                     link_all_views=options.link_all_views)
        cancel.check()
        import pycolmap

        raw = scratch / "raw.ply"
        pycolmap.stereo_fusion(str(raw), str(fws.path), input_type="geometric", options=options.colmap(),
                               output_type="PLY", cancellation_token=cancel.colmap())
        cancel.check()
        if not raw.is_file():
            raise WorkspaceError("stereo fusion wrote no point cloud", file=fws.path)
        cloud = read_fused(raw)
        stats = dict(fws.stats) | _support(cloud, fws) | {"fused_points": len(cloud)}
        cloud = _remap_visibility(cloud, fws.index_map)
        if options.keep_pair_checked:
            cloud, restored = _restore_pair_checked(workspace, fws, cloud, options)
            stats["pair_checked_points"] = sum(restored.values())
        if keep_workspace:
            shutil.rmtree(keep_workspace, ignore_errors=True)
            shutil.move(str(fws.path), str(keep_workspace))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return cloud, stats


def fuse_and_clean(workspace: str | Path, matchers: tuple[str, ...], options: FusionOptions = FusionOptions(),
                   cleanup=None, *, cancel: CancelToken | None = None) -> tuple[FusedCloud, dict]:
    """:func:`fuse` then :func:`~colmap_bridge.fusion.cleanup.clean_cloud`, nothing kept on disk."""
    from .cleanup import CleanupOptions, clean_cloud

    cloud, stats = fuse(workspace, matchers, options, cancel=cancel)
    centres = DenseWorkspace(workspace).centres()
    cloud, clean_stats = clean_cloud(cloud, centres, cleanup or CleanupOptions())
    return cloud, stats | {"cleanup": clean_stats}
