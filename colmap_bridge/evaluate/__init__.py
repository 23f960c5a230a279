"""Scoring against ground truth (the sample rig capture's true mesh and depth maps)."""
from .distance import MeshDistance, sample_surface
from .metrics import DepthScores, SurfaceScores, score_depth, score_mesh, score_points
from .raster import rasterize
from .run import EvaluateOptions, evaluate

__all__ = ["DepthScores", "EvaluateOptions", "evaluate", "MeshDistance", "SurfaceScores", "rasterize", "sample_surface", "score_depth",
           "score_mesh", "score_points"]
