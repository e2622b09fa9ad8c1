"""Shared test setup: the repo root and scripts/ on sys.path, and a private Blender user folder.

BLENDER_USER_RESOURCES must be set before bpy is first imported, so it is set here, at import time:
the Blender tests then install the extension into this temporary folder, never the user's own.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
for path in (REPO, REPO / "scripts"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

if "bpy" not in sys.modules:
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="radiosity_blender_user_")
