"""Rig + frames -> COLMAP: the fixed-pose reconstruction, sparse points and dense workspace."""
from .importer import ImportOptions, ImportResult, import_rig
from .reconstruction import build_reconstruction
from .sparse import SparseOptions, reprojection_errors, triangulate_sparse
from .workspace import source_views, stereo_config

__all__ = ["ImportOptions", "ImportResult", "SparseOptions", "build_reconstruction", "import_rig",
           "reprojection_errors", "source_views", "stereo_config", "triangulate_sparse"]
