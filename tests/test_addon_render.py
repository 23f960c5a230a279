"""A Cycles render of the imported true mesh from each imported camera overlays the undistorted photo."""
import pytest

pytest.importorskip("bpy")

from tests.fixtures import addon_support  # noqa: E402

MIN_IOU = 0.98


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    # Own process: renders change global Blender state (engine, film, colour management).
    return addon_support.run_script("silhouette.py", addon_support.sample_output(), tmp_path_factory.mktemp("renders"))


def test_mesh_silhouette_matches_every_undistorted_photo(measured):
    assert sorted(measured["iou"]) == ["1A", "1B", "1C", "2A", "2B", "2C"]
    assert min(measured["iou"].values()) >= MIN_IOU, measured["iou"]
    # Aligned, not just overlapping: no whole-pixel shift of the render beats it by more than a tie at 1 px.
    assert all(max(abs(dx), abs(dy)) <= 1 for dx, dy in measured["best_shift_px"].values()), measured["best_shift_px"]


def test_points_render_in_cycles_with_their_colours(measured):
    assert measured["points_pixels"] > 100_000
    assert measured["points_inside_photo_silhouette"] > 0.98
    assert measured["points_median_colour_error"] <= 3.0  # 8-bit levels: the colours are the photo's
    assert measured["points_coverage_of_silhouette"] > 0.5
