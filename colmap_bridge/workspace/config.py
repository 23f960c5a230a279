"""``stereo/patch-match.cfg`` and ``stereo/fusion.cfg``, as COLMAP's dense tools read them.

patch-match.cfg holds pairs of lines: a reference image, then its source images separated by
commas (or COLMAP's ``__auto__, N``); fusion.cfg one image to fuse per line.
"""
from __future__ import annotations

from pathlib import Path

from .. import atomic
from ..errors import WorkspaceError

PATCH_MATCH_CFG = Path("stereo") / "patch-match.cfg"
FUSION_CFG = Path("stereo") / "fusion.cfg"


def _lines(path: Path, what: str) -> list[str]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise WorkspaceError(f"not a COLMAP dense workspace (no stereo/{path.name}, the {what})",
                             file=path.parents[1]) from None
    return [ln.strip() for ln in text.splitlines() if ln.strip()]


def read_patch_match_cfg(workspace: str | Path) -> dict[str, list[str]]:
    """Reference image -> its source images, in file order."""
    path = Path(workspace) / PATCH_MATCH_CFG
    lines = _lines(path, "PatchMatch configuration")
    if len(lines) % 2:
        raise WorkspaceError(f"reference image {lines[-1]!r} has no line of source images", file=path)
    return {lines[i]: [s.strip() for s in lines[i + 1].split(",")] for i in range(0, len(lines), 2)}


def read_fusion_cfg(workspace: str | Path) -> list[str]:
    """The images to fuse, in file order."""
    return _lines(Path(workspace) / FUSION_CFG, "list of images to fuse")


def patch_match_cfg_text(sources: dict[str, list[str]]) -> str:
    return "".join(f"{ref}\n{', '.join(srcs)}\n" for ref, srcs in sources.items())


def fusion_cfg_text(images: list[str]) -> str:
    return "".join(f"{name}\n" for name in images)


def write_patch_match_cfg(workspace: str | Path, sources: dict[str, list[str]]) -> Path:
    return atomic.write_text(Path(workspace) / PATCH_MATCH_CFG, patch_match_cfg_text(sources))


def write_fusion_cfg(workspace: str | Path, images: list[str]) -> Path:
    return atomic.write_text(Path(workspace) / FUSION_CFG, fusion_cfg_text(images))
