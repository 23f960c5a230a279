"""Every options object's validate(): a bad value fails before any work, naming the field and
what it expects; "automatic" is None everywhere and COLMAP's -1 is turned into it at the edges."""
from dataclasses import replace

import pytest

from colmap_bridge import CaptureOptions, ImportOptions, ReaderOptions, SparseOptions
from colmap_bridge.cli import main
from colmap_bridge.errors import OptionsError
from colmap_bridge.evaluate import EvaluateOptions
from colmap_bridge.fusion import CleanupOptions, CombineOptions, FusionOptions
from colmap_bridge.meshing import MeshingOptions
from colmap_bridge.mvs.patchmatch import PatchMatchOptions
from colmap_bridge.mvs.seedgrow import SeedGrowOptions, read_parameter_file
from colmap_bridge.pipeline import ReconstructOptions
from colmap_bridge.report import ReportOptions

BAD = [
    (PatchMatchOptions(window_radius=0), "window_radius", "positive"),
    (PatchMatchOptions(window_radius=4.5), "window_radius", "integer"),
    (PatchMatchOptions(window_step=6), "window_step", "window_radius"),
    (PatchMatchOptions(depth_min=500.0), "depth_min", "both"),
    (PatchMatchOptions(depth_min=900.0, depth_max=500.0), "depth_max", "above depth_min"),
    (PatchMatchOptions(max_image_size=-1), "max_image_size", "None"),
    (PatchMatchOptions(filter_min_ncc=2.0), "filter_min_ncc", "from -1 to 1"),
    (SeedGrowOptions(seed_xmin=400.0), "seed_xmin", "below seed_xmax"),
    (SeedGrowOptions(seedspacing=0.0), "seedspacing", "positive"),
    (SeedGrowOptions(fixedpatchdiameter=40), "fixedpatchdiameter", "maxpatchdiameter"),
    (SeedGrowOptions(cross_check="yes"), "cross_check", "true/false"),
    (FusionOptions(min_num_pixels=0), "min_num_pixels", "positive"),
    (FusionOptions(min_num_pixels=20, max_num_pixels=10), "min_num_pixels", "max_num_pixels"),
    (FusionOptions(combine=CombineOptions(min_confidence=1.5)), "combine.min_confidence", "from 0 to 1"),
    (CleanupOptions(normal_neighbours=2), "normal_neighbours", "at least 3"),
    (CleanupOptions(voxel_mm=-1.0), "voxel_mm", "at least 0"),
    (MeshingOptions(depth=0), "depth", "None"),
    (MeshingOptions(min_depth=12), "min_depth", "max_depth"),
    (MeshingOptions(trim_distance_mm=0.0), "trim_distance_mm", "positive"),
    (ReportOptions(cloud_tolerance_mm=0.0), "cloud_tolerance_mm", "positive"),
    (SparseOptions(num_threads=-1), "num_threads", "positive"),
    (ImportOptions(working_radius_mm=-5.0), "working_radius_mm", "positive"),
    (ImportOptions(capture=CaptureOptions(reader=ReaderOptions(pixel_centre="middle"))), "capture.reader.pixel_centre",
     "'integer'"),
    (CaptureOptions(frames=()), "frames", "None for all"),
    (ReconstructOptions(matchers=("patchmatch", "sgm")), "matchers", "sgm"),
    (ReconstructOptions(max_image_size=8), "max_image_size", "at least 16"),
    (ReconstructOptions(force=("mesh", "texture")), "force", "texture"),
    (ReconstructOptions(seedgrow=SeedGrowOptions(min_ncc_grow=3.0)), "seedgrow.min_ncc_grow", "from -1 to 1"),
    (ReconstructOptions(patchmatch=PatchMatchOptions(num_iterations=0)), "patchmatch.num_iterations", "positive"),
    (EvaluateOptions(outlier_mm=0.0), "outlier_mm", "positive"),
]


@pytest.mark.parametrize("options, field, expected", BAD, ids=[f"{type(o).__name__}.{f}" for o, f, _ in BAD])
def test_a_bad_option_names_its_field_and_what_it_expects(options, field, expected):
    with pytest.raises(OptionsError) as err:
        options.validate()
    assert err.value.field == field and expected in str(err.value), str(err.value)


@pytest.mark.parametrize("options", [PatchMatchOptions(), SeedGrowOptions(), FusionOptions(), CleanupOptions(),
                                     MeshingOptions(), ReportOptions(), SparseOptions(), ImportOptions(),
                                     ReconstructOptions(), EvaluateOptions(), CaptureOptions(frames=["000"]),
                                     PatchMatchOptions(depth_min=500, depth_max=900, max_image_size=640)])
def test_defaults_and_good_values_pass(options):
    assert options.validate() is options


def test_automatic_is_none_and_colmaps_minus_one_is_converted_at_the_edges(tmp_path):
    pm = PatchMatchOptions()
    assert pm.max_image_size is None and pm.depth_min is None and pm.sigma_spatial is None
    po = pm.colmap()
    assert po.max_image_size == -1 and po.depth_min == -1 and po.sigma_spatial == -1  # COLMAP's spelling
    assert replace(pm, max_image_size=640).colmap().max_image_size == 640
    assert FusionOptions().colmap().max_image_size == -1
    par = tmp_path / "sg.par"
    par.write_text("max_image_size -1\nseedspacing 40\n")
    assert read_parameter_file(par).max_image_size is None
    resolved = ReconstructOptions(max_image_size=320).resolved()
    assert resolved.patchmatch.max_image_size == resolved.seedgrow.max_image_size == resolved.fusion.max_image_size == 320


def test_cli_bad_option_exits_2_before_any_work(tmp_path, capsys):
    ws = tmp_path / "not-even-a-workspace"  # the option is checked first
    assert main(["patch-match", str(ws), "-q", "--window-radius", "0"]) == 2
    err = capsys.readouterr().err
    assert "window_radius" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert main(["seed-grow", str(ws), "-q", "--set", "seed_xmin=500"]) == 2
    assert "seed_xmin" in capsys.readouterr().err
    assert main(["reconstruct", str(ws), "-o", str(tmp_path / "out"), "-q", "--max-image-size", "4"]) == 2
    assert "max_image_size" in capsys.readouterr().err and not (tmp_path / "out").exists()
