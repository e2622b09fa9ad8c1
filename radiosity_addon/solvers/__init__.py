"""Solving the radiosity equation on the elements: their form factors, progressive shooting and the gathers that may take over.
May import the scene model, settings, geometry, elements and transport; not lightmaps."""
