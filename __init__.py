"""Radiosity Baker: bake point-based progressive radiosity into lightmaps from Blender's sidebar.

The engine (radiosity_addon/) is pure Python + numpy and knows nothing of Blender; operators/ reads the
scene into it and writes its lightmaps back; ui/ draws the sidebar panel.
"""
from __future__ import annotations


def _blender_side():
    """operators/ and ui/, imported when Blender registers the extension, not when the package is
    imported: the package (and the engine inside it) then also imports where there is no bpy, as
    in the engine's tests and a bake's child process."""
    from . import operators, ui

    return operators, ui


def register() -> None:
    for module in _blender_side():
        module.register()


def unregister() -> None:
    for module in reversed(_blender_side()):
        module.unregister()
