"""The rig: cameras with roles and pairs, read from a capture folder and checked."""
from .capture import Capture, CaptureFrame, CaptureOptions, load_capture
from .model import Rig, Role, StereoPair
from .pairs import detect_pairs
from .rig_file import read_rig, write_rig
from .validate import RigReport, validate_rig

__all__ = ["Capture", "CaptureFrame", "CaptureOptions", "Rig", "RigReport", "Role", "StereoPair",
           "detect_pairs", "load_capture", "read_rig", "validate_rig", "write_rig"]
