"""A fusion workspace in which every stereo image appears once per matcher.

COLMAP fuses one depth map per image. To fuse two matchers in one ``stereo_fusion`` call each
image gets a "virtual" twin per extra matcher: same camera, same pose, same sparse tracks, its
own name (``seedgrow/<image>``) and that matcher's maps. Fusion then checks every depth against
every other map of every camera, across matchers as well as across views.

The sparse tracks only tell fusion which images overlap (``GetMaxOverlappingImages``). On a rig
of vertical pairs SIFT rarely matches across pairs, so the tracks would keep the pairs apart
and the face centre, which both pairs see, would come out twice, once per pair. One extra
track through every image says "all of these overlap"; fusion's own depth, normal and
reprojection tests then decide per pixel.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import WorkspaceError
from ..mvs.registry import matcher as registered, parse_matchers
from ..workspace import DenseWorkspace, write_fusion_cfg, write_patch_match_cfg
from ..workspace.config import FUSION_CFG
from ..workspace.maps import map_path, write_map
from .sources import CombineOptions, combine, load_source


@dataclass
class FusionWorkspace:
    path: Path
    names: list[str]  # fusion image names, in fusion.cfg order
    real_name: dict[str, str]  # fusion image name -> workspace image name
    matcher_of: dict[str, str]  # fusion image name -> matcher
    indexed: list[str]  # fusion image names in COLMAP's index order (by image id)
    index_map: np.ndarray  # fusion image index -> workspace image index
    stats: dict = field(default_factory=dict)


def virtual_name(image: str, matcher: str, first: str) -> str:
    return image if matcher == first else f"{matcher}/{image}"


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.symlink(src.resolve(), dst)
    except OSError:  # file systems without symlinks
        os.link(src, dst)


def _model_text(rec, images: list[tuple[int, object, str]], link_all: bool) -> tuple[str, str, str]:
    """cameras.txt, images.txt, points3D.txt for ``images`` = [(new id, workspace image, name)].

    No rigs or frames: COLMAP then gives each image a trivial rig and frame of its own, which
    is what a twin sharing another image's pose needs.
    """
    cams = sorted({im.camera_id for _, im, _ in images})
    cam_lines = []
    for cid in cams:
        c = rec.cameras[cid]
        cam_lines.append(f"{cid} {c.model.name} {c.width} {c.height} " + " ".join(repr(float(p)) for p in c.params))
    tracks: dict[int, list[tuple[int, int]]] = {}
    img_lines = []
    link_id = max(rec.points3D, default=0) + 1
    for new_id, im, name in images:
        pose = im.cam_from_world()
        qx, qy, qz, qw = pose.rotation.quat
        tx, ty, tz = pose.translation
        obs = [(p.xy, p.point3D_id) for p in im.points2D if p.has_point3D()]
        if link_all:
            c = rec.cameras[im.camera_id]
            obs.append((np.array([c.width / 2, c.height / 2]), link_id))
        for idx, (_, pid) in enumerate(obs):
            tracks.setdefault(pid, []).append((new_id, idx))
        img_lines.append(f"{new_id} {qw!r} {qx!r} {qy!r} {qz!r} {tx!r} {ty!r} {tz!r} {im.camera_id} {name}")
        img_lines.append(" ".join(f"{xy[0]!r} {xy[1]!r} {pid}" for xy, pid in obs))
    pt_lines = []
    for pid, track in tracks.items():
        xyz = rec.points3D[pid].xyz if pid in rec.points3D else np.zeros(3)
        pt_lines.append(f"{pid} {xyz[0]!r} {xyz[1]!r} {xyz[2]!r} 128 128 128 0 " + " ".join(f"{i} {j}" for i, j in track))
    return "\n".join(cam_lines) + "\n", "\n".join(img_lines) + "\n", "\n".join(pt_lines) + "\n"


def fused_maps(ws: DenseWorkspace, matchers: tuple[str, ...],
               images: list[str] | None = None) -> list[tuple[str, str]]:
    """(image, matcher) of every map fusion takes, matcher by matcher, over ``images`` (default fusion.cfg's).

    The maps each matcher covers (mvs/registry.py): seed-and-grow covers the paired cameras only, and a
    camera in no pair is fused from PatchMatch's map alone. A covered map that is missing is an error.
    """
    stereo = images or ws.stereo_images
    cover = {m: set(registered(m).covers(ws)) for m in matchers}
    return [(name, m) for m in matchers for name in stereo if name in cover[m]]


def build_fusion_workspace(workspace: str | Path | DenseWorkspace, out: str | Path, matchers: tuple[str, ...],
                           combine_options: CombineOptions = CombineOptions(), *, link_all_views: bool = True,
                           images: list[str] | None = None) -> FusionWorkspace:
    """Write a fusion workspace under ``out`` from ``workspace``'s stereo images and matchers' maps."""
    ws = workspace if isinstance(workspace, DenseWorkspace) else DenseWorkspace(workspace)
    out = Path(out)
    matchers = parse_matchers(matchers)
    stereo = images or ws.stereo_images
    rec = ws.reconstruction
    by_name = {im.name: im for im in rec.images.values()}
    missing = [n for n in stereo if n not in by_name]
    if missing:
        raise WorkspaceError(f"image {missing[0]!r} of fusion.cfg is not in the sparse model",
                             file=ws.path / FUSION_CFG)
    real_order = {v.name: i for i, v in enumerate(ws.views())}
    sources = fused_maps(ws, matchers, stereo)

    next_id = max(rec.images) + 1
    entries, real_name, matcher_of = [], {}, {}
    for name, m in sources:
        vname = virtual_name(name, m, matchers[0])
        im = by_name[name]
        new_id = im.image_id if m == matchers[0] else next_id
        next_id += m != matchers[0]
        entries.append((new_id, im, vname))
        real_name[vname], matcher_of[vname] = name, m
    entries.sort(key=lambda e: e[0])

    def prepare(name: str) -> dict[str, int]:
        maps, s = combine({m: load_source(ws, name, m) for n, m in sources if n == name}, combine_options)
        for m, sm in maps.items():
            vname = virtual_name(name, m, matchers[0])
            write_map(map_path(out, vname, "geometric"), sm.depth)
            write_map(map_path(out, vname, "geometric", "normal"), sm.normal)
            _link(ws.image_path(name), out / "images" / vname)
        return s

    # Each image's maps are read, combined and written on their own (numpy and file I/O, without the
    # GIL): in threads, so the single-threaded fusion stage does this part on every core. The counts
    # are summed in image order, as one loop would.
    names = list(dict.fromkeys(n for n, _ in sources))
    stats: dict[str, int] = {}
    with ThreadPoolExecutor(max_workers=max(1, min(len(names), os.cpu_count() or 1))) as pool:
        for s in pool.map(prepare, names):
            for k, v in s.items():
                stats[k] = stats.get(k, 0) + v
    cameras, images_txt, points = _model_text(rec, entries, link_all_views)
    for fname, text in (("cameras.txt", cameras), ("images.txt", images_txt), ("points3D.txt", points)):
        atomic.write_text(out / "sparse" / fname, text)
    order = {p: i for i, p in enumerate(sources)}
    names = [e[2] for e in sorted(entries, key=lambda e: order[(real_name[e[2]], matcher_of[e[2]])])]
    write_fusion_cfg(out, names)
    write_patch_match_cfg(out, {n: ["__auto__", "1"] for n in names})
    index_map = np.array([real_order[real_name[e[2]]] for e in entries], dtype=np.uint32)
    return FusionWorkspace(out, names, real_name, matcher_of, [e[2] for e in entries], index_map, stats)
