"""Light transport between elements: form factors, visibility, direct light, the hierarchy's links, effect decisions.
May import the scene model, settings, geometry and elements; not solvers or lightmaps."""
