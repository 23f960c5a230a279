"""Registers the add-on's Blender classes, its scene settings, menu entry, handler and CLI command."""

_cli_handle = None


def _classes():
    from . import operators, panels, preferences

    return (*preferences.CLASSES, *operators.CLASSES, *panels.CLASSES)


def register():
    import bpy

    from . import cli, operators, preferences
    from .blender import cameras

    global _cli_handle
    for cls in _classes():
        bpy.utils.register_class(cls)
    bpy.types.Scene.colmap_bridge = bpy.props.PointerProperty(type=preferences.COLMAPBridgeSceneSettings)
    bpy.types.TOPBAR_MT_file_import.append(operators.menu_import)
    cameras.register_handler()
    _cli_handle = cli.register()


def unregister():
    import bpy

    from . import cli, operators
    from .blender import cameras

    global _cli_handle
    if _cli_handle is not None:
        cli.unregister(_cli_handle)
        _cli_handle = None
    cameras.unregister_handler()
    bpy.types.TOPBAR_MT_file_import.remove(operators.menu_import)
    del bpy.types.Scene.colmap_bridge
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
