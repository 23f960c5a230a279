"""The accuracy matrix at a quarter of the pixels (samples/matrix.py; the full one is
benchmarks/bench_matrix.py): two variants generated with ground truth, reconstructed, and every
stage's figures, the loss waterfall and the foreground shares checked against what they measured.

At 320 x 256 a pixel covers 1.2-1.4 mm of skin, so the bounds are a quarter-size run's, not the
issue's targets; they sit a margin beyond the measured figures, so that a regression in a matcher,
fusion, cleanup or meshing, or in the generator's ground truth, shows up here.
"""
import numpy as np
import pytest

from colmap_bridge.pipeline import ReconstructOptions
from colmap_bridge.report.build import ReportOptions
from samples.matrix import margins, run_variant, variant_settings

SCALE = 0.25
OPTIONS = ReconstructOptions(report=ReportOptions(sample_spacing_mm=0.5))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cache = tmp_path_factory.mktemp("matrix")
    out = tmp_path_factory.mktemp("recon")
    runs = {name: run_variant(name, out / name, scale=SCALE, cache=cache, options=OPTIONS) for name in ("sample", "issue")}
    for name, r in runs.items():  # shown with -s, to compare with BOUNDS
        print(name, {k: round(v, 3) for k, v in r["figures"].items()}, f"{r['seconds_per_frame']:.1f} s")
    return runs


# (figure, lowest, highest) per variant; measured at load 15 (figures do not depend on it):
# sample PM 0.231 mm / 84.1 % / 4.8 %, SG 0.288 / 79.7 %, fused 0.237 mm / 76.1 % / F1 40.4 %, mesh 0.316 mm / 95.1 %;
# issue PM 0.291 / 78.6 % / 7.3 %, SG 0.350 / 73.2 %, fused 0.336 / 70.7 % / 30.4 %, mesh 0.498 / 87.5 %
BOUNDS = {
    "sample": {"pm_median_mm": (0, 0.30), "pm_within_1mm_pct": (79, 100), "pm_over_2mm_pct": (0, 7),
               "sg_median_mm": (0, 0.36), "sg_within_1mm_pct": (74, 100), "fused_accuracy_mm": (0, 0.30),
               "fused_completeness_1mm_pct": (71, 100), "fused_f1_05_pct": (35, 100),
               "mesh_accuracy_mm": (0, 0.40), "mesh_completeness_1mm_pct": (91, 100)},
    "issue": {"pm_median_mm": (0, 0.36), "pm_within_1mm_pct": (73, 100), "pm_over_2mm_pct": (0, 10),
              "sg_median_mm": (0, 0.43), "sg_within_1mm_pct": (68, 100), "fused_accuracy_mm": (0, 0.41),
              "fused_completeness_1mm_pct": (65, 100), "fused_f1_05_pct": (25, 100),
              "mesh_accuracy_mm": (0, 0.60), "mesh_completeness_1mm_pct": (82, 100)},
}


@pytest.mark.parametrize("name", list(BOUNDS))
def test_every_stage_figure_within_its_bounds(runs, name):
    figures = runs[name]["figures"]
    out = {k: (figures[k], lo, hi) for k, (lo, hi) in BOUNDS[name].items() if not lo <= figures[k] <= hi}
    assert not out, out
    assert set(margins(figures)) == set(BOUNDS[name])  # every target has a figure


def test_the_variants_are_what_they_say():
    s, v = variant_settings("sample", SCALE), variant_settings("issue", SCALE)
    assert (s.width, s.height) == (320, 256) and s.subject == "face" and v.subject == "face_hard"
    assert v.distance_mm == 1050 and v.corner_distortion_px == 10
    # the speckle keeps its size in pixels at reduced size
    assert variant_settings("issue", 1.0).speckle_camera_px() == pytest.approx(v.speckle_camera_px())


@pytest.mark.parametrize("name", list(BOUNDS))
def test_the_waterfall_adds_up(runs, name):
    w = runs[name]["waterfall"]
    c = w["completeness_pct"]
    assert list(c) == ["matcher patchmatch", "matcher seedgrow", "matchers", "fusion", "cleanup", "mesh"]
    assert c["matchers"] >= max(c["matcher patchmatch"], c["matcher seedgrow"]) - 1e-9
    previous = "matchers"
    for stage in ("fusion", "cleanup", "mesh"):
        row = w["stages"][stage]
        assert c[stage] == pytest.approx(c[previous] - row["lost_pct"] + row["gained_pct"], abs=1e-6)
        previous = stage
    # fusion is where this rig loses surface: more than cleanup does
    assert w["stages"]["fusion"]["lost_pct"] > w["stages"]["cleanup"]["lost_pct"]
    # the scored truth is seen by 2, 3 or 4 stereo cameras, and each group is reported
    assert {g for g in w["stages"]["mesh"] if g.startswith("seen_by_")} <= {f"seen_by_{k}_stereo_cameras" for k in (2, 3, 4)}
    # the cleaned cloud's completeness is the fused cloud's figure in the table
    assert runs[name]["figures"]["fused_completeness_1mm_pct"] == c["cleanup"]


@pytest.mark.parametrize("name", list(BOUNDS))
def test_foreground_shares_without_truth(runs, name):
    fg = runs[name]["foreground"]
    assert len(fg) == 4  # the four stereo images
    for shares in fg.values():
        assert 5 < shares["foreground_pct_of_image"] < 60
        assert 80 < shares["matched_pct_of_foreground"] <= 100
        assert 85 < shares["meshed_pct_of_foreground"] <= 100
        assert shares["meshed_and_matched_pct_of_foreground"] <= min(shares["meshed_pct_of_foreground"],
                                                                     shares["matched_pct_of_foreground"]) + 1e-9
