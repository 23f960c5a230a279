"""The stage runner and ``reconstruct``: capture -> per-frame workspace, fused cloud, mesh, report."""
from .options import STAGES, ReconstructOptions
from .run import ReconstructResult, reconstruct
from .stages import StageRunner

__all__ = ["STAGES", "ReconstructOptions", "ReconstructResult", "StageRunner", "reconstruct"]
