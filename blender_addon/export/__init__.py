"""File writers that need no Blender: textures, OBJ+MTL, PLY, and the deliverable folder.

- ``images.write_texture(path, linear)``: ``.png`` 8-bit sRGB (own zlib encoder), ``.exr`` linear
  half float (OpenEXR); ``write_png``, ``encode_png``, ``write_exr``.
- ``obj.write_obj(path, vertices, faces, uv, uv_faces, texture=..., normals=None)`` (+ .mtl).
- ``ply.write_ply(path, vertices, faces, normals=None, colors=None)`` (binary, uint8 colours).
- ``transform.ExportTransform(scale=0.001, up=(0,1,0), up_axis="Y", front=None)``: mm -> m and axes,
  one rotation for every file (``matrix()``: the 4x4 file_from_world the metadata records);
  ``facing_direction(vertices, camera_centres)`` gives ``front``.
- ``deliverable.open_deliverable(out)`` (models/ textures/ metadata/ logs/, atomic as a whole),
  ``write_textured_model``, ``write_json``, ``vertex_colours``.
Every file is written atomically (temporary file in the same folder, then os.replace) by
``atomic``, the add-on's one atomic writer: ``write_bytes``, ``write_text``, ``write_json``,
``write_atomically(path, writer)`` for writers that open the file themselves, ``atomic_dir``.
GLB/glTF come from Blender's exporter: ``blender_addon.blender.export.export_deliverable``.
"""
