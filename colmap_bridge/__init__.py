"""colmap_bridge: calibrated multi-camera captures -> COLMAP reconstructions (millimetres).

A few calls do what the ``colmap-bridge`` command does::

    import colmap_bridge as cb
    capture = cb.load_capture("capture/")
    print(cb.validate_rig(capture.rig).format_text())
    result = cb.import_rig("capture/", "workspace/")
    out = cb.reconstruct("capture/", "out/", cb.ReconstructOptions(max_image_size=640))
    summary = cb.batch("capture/", "out/", cb.ReconstructOptions(max_image_size=640), frames="000-099")
"""
__version__ = "0.1.0"

from .calibration import ReaderOptions, read_calibration  # noqa: E402
from .cancel import CancelToken, Cancelled  # noqa: E402
from .colmap_model import ImportOptions, SparseOptions, import_rig  # noqa: E402
from .errors import BridgeError, CalibrationError, CaptureError, RigError, WorkspaceError  # noqa: E402
from .rig import CaptureOptions, load_capture, read_rig, validate_rig, write_rig  # noqa: E402



def __getattr__(name):
    # the pipeline pulls in every stage (numba kernels, OpenCV); load it only when asked for
    if name in ("reconstruct", "ReconstructOptions"):
        from . import pipeline

        return getattr(pipeline, name)
    if name in ("batch", "BatchOptions", "BatchSummary"):
        from . import cluster  # Dask: only for batch

        return getattr(cluster, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["BatchOptions", "BatchSummary", "BridgeError", "ReconstructOptions", "batch", "reconstruct", "CalibrationError", "CancelToken", "Cancelled", "CaptureError", "CaptureOptions",
           "ImportOptions", "ReaderOptions", "RigError", "SparseOptions", "WorkspaceError", "__version__",
           "import_rig", "load_capture", "read_calibration", "read_rig", "validate_rig", "write_rig"]
