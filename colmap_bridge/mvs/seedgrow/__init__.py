"""Seed-and-grow stereo for calibrated pairs of any orientation (the legacy face system's matcher, rebuilt).

    from colmap_bridge.mvs.seedgrow import seed_grow, SeedGrowOptions, read_parameter_file
    seed_grow("workspace/", read_parameter_file("legacy.par"))
"""
from .matcher import SeedGrowResult, match_frame, match_pair, seed_grow
from .options import LEGACY_NAMES, SeedGrowOptions, read_parameter_file
from .outputs import KIND

__all__ = ["KIND", "LEGACY_NAMES", "SeedGrowOptions", "SeedGrowResult", "match_frame", "match_pair", "read_parameter_file", "seed_grow"]
