"""The files the bridge writes for others to read (the Blender add-on above all), one module each,
versioned: ``manifest.py`` (OUT/manifest.json), ``workspace_meta.py`` (WORKSPACE/workspace.json),
``image_names.py`` (how capture images are named). The fields are listed in each module and in
README.md's layout section."""
