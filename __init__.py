"""Radiosity Baker: bake point-based progressive radiosity into lightmaps from Blender's sidebar.

The engine (radiosity_addon/) is pure Python + numpy and knows nothing of Blender; operators/ reads the
scene into it and writes its lightmaps back; ui/ draws the sidebar panel.
"""
from __future__ import annotations

from . import operators, ui

_modules = (operators, ui)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
