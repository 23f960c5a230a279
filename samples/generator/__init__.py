"""The sample rig capture generator: procedural subjects, Blender Cycles renders, exact ground truth.

Run it with the project's environment (it needs the ``bpy`` module)::

    .venv/bin/python -m samples.generator OUT [--subject face|blob] [--frames N] [--seed S]
"""
