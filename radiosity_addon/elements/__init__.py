"""Elements, the solve's unit (the report's VPLs): placed through the lightmap UVs, merged, coincident layers shared.
May import the scene model, geometry, preparation's materials and lightmaps' atlas (elements sit on its texels)."""
