"""Scene input made ready to bake: checks, materials' albedo rule, winding and orientation, recentring.
May import the scene model, settings, geometry, resources and transport (orientation weighs the light on each side)."""
