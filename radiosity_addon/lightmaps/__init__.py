"""Lightmaps: the atlas (xatlas in its own process), texels and their light, seams, the float images.
May import every stage before it; the bake (bake.py) is the only module above it."""
