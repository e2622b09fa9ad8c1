"""Fixtures of the fuzz suite: the input files, built once, and a workspace per test whose TMPDIR
must end empty."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bakecli import REPO, Workspace


@pytest.fixture(scope="session")
def scenes(tmp_path_factory) -> Path:
    """The input files of tests/cli/scenes.py, built once."""
    folder = tmp_path_factory.mktemp("scenes")
    subprocess.run([sys.executable, "-m", "tests.cli.scenes", str(folder)], check=True, cwd=REPO,
                   capture_output=True, timeout=300)
    return folder


@pytest.fixture
def work(tmp_path) -> Workspace:
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    space = Workspace(tmp_path, tmp)
    yield space
    leftovers = sorted(p.name for p in tmp.iterdir())
    assert leftovers == [], f"temporary files left in TMPDIR: {leftovers}"


