"""Format code with no bpy: the bridge's manifest, COLMAP models, PLY headers, camera maths, the bridge process."""
