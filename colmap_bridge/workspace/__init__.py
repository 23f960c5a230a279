"""The dense workspace: views, image loading and scaling, the .cfg files, workspace.json and the maps.

    from colmap_bridge.workspace import DenseWorkspace
    ws = DenseWorkspace("frame_000/workspace")
    view = ws.load(ws.stereo_images[0], max_image_size=640)   # View with K at that size and its pixels
    depth = ws.read_map(view.name, "geometric")
"""
from ..contract.workspace_meta import WorkingVolume, WorkspaceMeta, read_workspace_meta, write_workspace_meta
from .config import read_fusion_cfg, read_patch_match_cfg, write_fusion_cfg, write_patch_match_cfg
from .dense import DenseWorkspace
from .images import load_view, matching_size, read_grey, resize_grey, shift_half_pixel
from .maps import map_path, read_map, write_map
from .view import View

__all__ = ["DenseWorkspace", "View", "WorkingVolume", "WorkspaceMeta", "load_view", "map_path", "matching_size",
           "read_fusion_cfg", "read_grey", "read_map", "read_patch_match_cfg", "read_workspace_meta", "resize_grey",
           "shift_half_pixel", "write_fusion_cfg", "write_map", "write_patch_match_cfg", "write_workspace_meta"]
