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
    """RADIOSITY_SOLVE=hierarchical runs every test with the node links wherever "auto" would
    assemble the dense matrix (solver.DENSE_UP_TO = 0): the hierarchy checked on every scene the
    tests use. Tests that assert which method ran fail by design under it."""
    if os.environ.get("RADIOSITY_SOLVE") == "hierarchical":
        from radiosity_addon.solvers import solver

        monkeypatch.setattr(solver, "DENSE_UP_TO", 0)


_EXIT_STATUS = pytest.StashKey[int]()


def pytest_sessionfinish(session, exitstatus):
    session.config.stash[_EXIT_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """With bpy loaded, the process ends here with pytest's own exit status, once pytest has said
    everything: the bpy 4.2 module can crash while Python tears it down after every test has passed
    (a segmentation fault in its exit, seen in CI after 395 passed), which would fail the run for no
    test's sake. The benches' child processes end the same way (os._exit)."""
    if "bpy" in sys.modules and _EXIT_STATUS in config.stash:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(config.stash[_EXIT_STATUS])
