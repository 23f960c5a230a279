"""The frames of a capture scheduled on Dask: a LocalCluster on this machine, or any scheduler's workers.

``batch`` runs each frame's stage chain as one task (and the add-on's headless process after it, with a
deliverable folder), retries what fails, records what keeps failing, and writes OUT/manifest.json once.
Dask is imported only here: the rest of the bridge, and the add-on, run without it.
"""
from .options import BatchOptions, select_frames
from .run import BatchSummary, batch

__all__ = ["BatchOptions", "BatchSummary", "batch", "select_frames"]
