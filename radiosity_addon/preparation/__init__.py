"""Scene input made ready to bake: checks, materials' albedo rule, winding and orientation, centring.
May import the scene model, settings, geometry and transport's visibility; not elements, solvers or lightmaps."""
