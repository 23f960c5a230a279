"""Frame keys and output folder names read the same whatever the capture calls its instants."""
import shutil

import pytest

from colmap_bridge.pipeline.frame import frame_folder
from colmap_bridge.rig import load_capture
from colmap_bridge.rig.frame_keys import folder_key

from .conftest import DINO


@pytest.mark.parametrize("folder, key", [
    ("frame_000", "000"), ("Frame-012", "012"), ("frame000", "000"), ("frames_7", "7"), ("frame.3", "3"),
    ("take7", "take7"), ("framework", "framework"), ("2024-05-01", "2024-05-01"), ("frame", "frame"),
])
def test_folder_keys(folder, key):
    assert folder_key(folder) == key


def test_camera_named_images_in_frame_folders(tmp_path):
    # <camera>.png in one folder per instant (a machine-vision ring's layout), calibration beside the folders
    for folder in ("frame_000", "Frame-001", "take7"):
        (tmp_path / folder).mkdir()
        for image in DINO.glob("*.png"):
            shutil.copy(image, tmp_path / folder / image.name)
    shutil.copy(DINO / "dinoSR_par.txt", tmp_path)
    capture = load_capture(tmp_path)
    assert [f.key for f in capture.frames] == ["000", "001", "take7"]
    assert [frame_folder(f.key) for f in capture.frames] == ["frame_000", "frame_001", "frame_take7"]
    assert all(len(f.images) == 8 for f in capture.frames)


def test_images_in_the_capture_folder_are_frame_000():
    assert [f.key for f in load_capture(DINO).frames] == ["000"]
