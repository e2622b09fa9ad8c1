"""Elements, the solve's unit (the elements users read of): placement through the lightmap UVs, merging, coincident layers.
May import the scene model, settings, geometry and lightmaps' atlas; not transport or solvers."""
