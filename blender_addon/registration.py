"""Registers the add-on's Blender classes (filled in as operators and panels land)."""

CLASSES: list = []


def register():
    import bpy

    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    import bpy

    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
