"""`python -m blender_addon SUBCOMMAND ...` with the `bpy` module (pip install bpy): batch jobs without Blender."""
import sys

try:
    import bpy  # noqa: F401  (the Blender module must be importable before anything else runs)
except ImportError:
    print("python -m blender_addon needs Blender's Python module: pip install bpy (matching your Python)",
          file=sys.stderr)
    sys.exit(2)

from .cli import main

sys.exit(main())
