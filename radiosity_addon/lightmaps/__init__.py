"""Lightmaps: the atlas (xatlas in its own process), texels and their light, seams, the float images.
May import the scene model, settings, geometry, child_process, elements, preparation, transport and solvers' block runner."""
