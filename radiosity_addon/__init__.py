"""The radiosity engine: scene -> preparation -> elements -> transport -> solvers -> lightmaps, run by bake.py.
Pure Python and numpy (with embreex and xatlas); it never imports bpy, and nothing outside it is imported."""
