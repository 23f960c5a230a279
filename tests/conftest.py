import hashlib
import os
from pathlib import Path

import pytest

# Tests read only what the repository carries (tests/data, each folder with its PROVENANCE), never ../shared.
DATA = Path(__file__).resolve().parent / "data"
WILLSON = DATA / "tsai-willson"
MIDDLEBURY = DATA / "middlebury" / "dinoSparseRing"
CONES = DATA / "middlebury-cones"
# 8 of the ring's 16 views at half size (320x240), with their K/R/t file (metres)
DINO = DATA / "dinoSparseRing"
# Willson's files do not give the image height; the calibration points span rows 67-438 of a 576-pixel-wide frame.
WILLSON_HEIGHT = 480


@pytest.fixture(scope="session")
def small_capture(tmp_path_factory) -> Path:
    """A six-camera face rig at 640x512 (ellipsoid subject, exact Tsai distortion)."""
    from samples.synthetic import synthesize_capture

    return synthesize_capture(tmp_path_factory.mktemp("capture") / "cap", width=640, height=512)


@pytest.fixture(scope="session")
def small_workspace(small_capture, tmp_path_factory):
    from colmap_bridge import import_rig

    return import_rig(small_capture, tmp_path_factory.mktemp("ws") / "workspace")


def tree_digest(root: Path) -> str:
    """Hash of every file's path, size, mtime and content under root."""
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        if p.is_file():
            st = p.stat()
            h.update(f"{p.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}".encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def copy_tree(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


os.environ.setdefault("GLOG_minloglevel", "2")
