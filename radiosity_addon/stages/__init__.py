"""The bake's stages, in the order bake.py runs them: each a function of named inputs returning a small dataclass.
May import every engine package; only bake.py imports it."""
