"""Light transport: form factors, visibility, direct light, emitters, the hierarchy's links, effect decisions.
May import the scene model, settings, geometry, the report's decisions, elements and preparation's materials."""
