"""Depth maps of one or two matchers -> one fused, cleaned, oriented point cloud."""
from .cleanup import CleanupOptions, clean_cloud
from .cloud import FusedCloud, read_fused, write_fused
from .fuse import FusionOptions, fuse, fuse_and_clean
from .sources import CombineOptions

__all__ = ["CleanupOptions", "CombineOptions", "FusedCloud", "FusionOptions", "clean_cloud", "fuse", "fuse_and_clean",
           "read_fused", "write_fused"]
