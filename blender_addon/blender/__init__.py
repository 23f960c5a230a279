"""The only part of the add-on that talks to Blender (bpy)."""
