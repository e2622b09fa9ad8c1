"""Shared test setup: a private Blender user folder (pyproject.toml puts the repository's root on
sys.path, so the engine, scripts.* and bench.* import as they do everywhere).

BLENDER_USER_RESOURCES must be set before bpy is first imported, so it is set here, at import time:
the Blender tests then install the extension into this temporary folder, never the user's own.
"""
from __future__ import annotations

import os
import sys
import tempfile

import pytest

if "bpy" not in sys.modules:
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="radiosity_blender_user_")


@pytest.fixture(autouse=True)
def _solve_on_cluster_links_when_asked(monkeypatch):
    """RADIOSITY_SOLVE=hierarchical runs every test with the cluster links wherever "auto" would
    assemble the dense matrix (solver.DENSE_UP_TO = 0): the hierarchy checked on every scene the
    tests use. Tests that assert which method ran fail by design under it."""
    if os.environ.get("RADIOSITY_SOLVE") == "hierarchical":
        from radiosity_addon import solver

        monkeypatch.setattr(solver, "DENSE_UP_TO", 0)
