"""Making the dense workspace (layout: colmap_bridge/workspace/dense.py): undistorted images,
PINHOLE model, and which images PatchMatch matches against which.
"""
from __future__ import annotations

from pathlib import Path

from ..rig.capture import Capture
from ..rig.model import Role
from ..rig.pairs import convergence_deg
from ..workspace.config import write_fusion_cfg, write_patch_match_cfg
from .texture_undistort import rewarp_texture_images

# Source views further apart than this see too different a surface to help PatchMatch.
MAX_SOURCE_ANGLE_DEG = 80.0
# More sources cost time linearly and add little once the nearest few are in (rings, domes).
MAX_SOURCES = 6


def source_views(capture: Capture) -> dict[str, list[str]]:
    """Per stereo camera, its useful source cameras: the pair partner first, then other
    stereo cameras by increasing angle between the optical axes."""
    rig = capture.rig
    partner = {}
    for p in rig.pairs:
        partner[p.reference], partner[p.source] = p.source, p.reference
    out = {}
    for cam in rig.stereo_cameras:
        others = [(convergence_deg(cam, o), o.name) for o in rig.stereo_cameras if o.name != cam.name]
        others = [n for a, n in sorted(others) if a <= MAX_SOURCE_ANGLE_DEG]
        if cam.name in partner:
            others = [partner[cam.name]] + [n for n in others if n != partner[cam.name]]
        out[cam.name] = others[:MAX_SOURCES]
    return out


def stereo_config(capture: Capture) -> tuple[dict[str, list[str]], list[str]]:
    """patch-match.cfg (reference image -> source images) and fusion.cfg (images to fuse); sources
    from the same frame only."""
    sources = source_views(capture)
    pm, fusion = {}, []
    for frame in capture.frames:
        name = {c: capture.image_name(p) for c, p in frame.images.items()}
        for cam in capture.rig.stereo_cameras:
            if not sources[cam.name]:
                continue
            pm[name[cam.name]] = [name[s] for s in sources[cam.name]]
            fusion.append(name[cam.name])
    return pm, fusion


def undistort_to_workspace(sparse_dir: Path, capture: Capture, out: Path, *, num_threads: int = -1, cancel=None) -> None:
    """Undistort every image of ``sparse_dir``'s model into ``out`` and write our stereo config."""
    import pycolmap

    pycolmap.undistort_images(str(out), str(sparse_dir), str(capture.root), output_type="COLMAP",
                              num_threads=num_threads, cancellation_token=cancel)
    # the texture images again, Lanczos instead of bilinear (texture_undistort.py: 1.1-1.5 dB truer)
    rewarp_texture_images(Path(sparse_dir), Path(out), capture.root, texture_image_names(capture))
    pm, fusion = stereo_config(capture)
    write_patch_match_cfg(out, pm)
    write_fusion_cfg(out, fusion)


def texture_image_names(capture: Capture) -> list[str]:
    return [capture.image_name(f.images[c.name]) for f in capture.frames for c in capture.rig.cameras
            if capture.rig.roles[c.name] is Role.TEXTURE]
