"""Sidebar panel of the 3D viewport (tab "Radiosity")."""
from __future__ import annotations

import bpy

from . import panel

register, unregister = bpy.utils.register_classes_factory(panel.classes)
