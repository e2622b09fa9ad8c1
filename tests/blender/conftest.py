"""Fixtures for the tests that run inside the bpy module.

The extension is installed the way a user gets it: the linux-x64 zip is built with
scripts/build_extension.py, installed into a temporary extension repo (under the temporary
BLENDER_USER_RESOURCES set in tests/conftest.py) with Blender's own `package_install_files`, and
enabled. Each test starts from a fresh home file.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
REPO_MODULE = "radiosity_test"
EXTENSION_MODULE = f"bl_ext.{REPO_MODULE}.radiosity_baker"


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, str(REPO / "scripts" / "build_extension.py"),
                    "--platform", "linux-x64", "--python", "3.11", "--output-dir", str(out)],
                   check=True, stdout=subprocess.DEVNULL)
    zips = sorted(out.glob("radiosity_baker-*-linux_x64.zip"))
    assert zips, f"no zip built in {out}"
    return zips[0]


@pytest.fixture(scope="session")
def extension(extension_zip, tmp_path_factory):
    """The installed, enabled extension package (bl_ext.radiosity_test.radiosity_baker)."""
    import bpy

    directory = tmp_path_factory.mktemp("extensions")
    repo = bpy.context.preferences.extensions.repos.new(
        name=REPO_MODULE, module=REPO_MODULE, custom_directory=str(directory), source="USER")
    result = bpy.ops.extensions.package_install_files(
        filepath=str(extension_zip), repo=repo.module, enable_on_install=True)
    assert result == {"FINISHED"}, result
    assert EXTENSION_MODULE in bpy.context.preferences.addons, "extension not enabled after install"
    assert (directory / "radiosity_baker" / "blender_manifest.toml").exists()
    return sys.modules[EXTENSION_MODULE]


@pytest.fixture(autouse=True)
def fresh_file(extension):
    import bpy

    bpy.ops.wm.read_homefile(app_template="")
    assert EXTENSION_MODULE in bpy.context.preferences.addons
    yield
    bpy.ops.wm.read_homefile(app_template="")
