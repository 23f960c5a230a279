"""colmap-bridge for Blender: import calibrated-rig reconstructions, fill holes, bake textures, export.

Importable without Blender: `bpy` is imported only by the modules that talk to Blender, so the
geometry and texturing code can be tested with plain numpy.
"""


def register():
    from . import registration

    registration.register()


def unregister():
    from . import registration

    registration.unregister()
