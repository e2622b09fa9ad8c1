"""The headless bake (bake.py and its child, bake_worker.py), the demo scene and the extension
build. bake.py, bake_worker.py and build_extension.py are run as files (Blender runs the first two
with --python); the tests and the benchmarks import these modules as `scripts.NAME`."""
