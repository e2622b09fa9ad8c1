"""Operators, scene properties and the Blender side of reading and writing a bake."""
from __future__ import annotations

import bpy

from . import bake, properties, views

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(
    properties.classes + bake.classes + views.classes
)


def register() -> None:
    _register_classes()
    properties.register()
    views.register()
    bake.register()


def unregister() -> None:
    bake.unregister()
    views.unregister()
    properties.unregister()
    _unregister_classes()
