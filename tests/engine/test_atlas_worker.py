"""xatlas runs in a child process under a deadline (radiosity_addon/lightmaps/atlas_worker.py): a hang there,
injected, costs one deadline and a retry in a fresh child; two in a row fail with one line naming
the object. The bake's own process never makes an atlas."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.lightmaps.atlas import parametrize
from radiosity_addon.lightmaps.atlas_worker import AtlasFailed, AtlasWorker
from radiosity_addon.settings import BakeSettings

DEADLINE = 3.0  # seconds; the child starts and charts a box's wall well within it


def _fixed(seconds: float):
    return lambda _triangles: seconds


def test_a_hung_atlas_is_made_again_in_a_fresh_child():
    wall = scenes.cornell_box().surfaces[0]
    with AtlasWorker() as worker:
        expected = parametrize(wall, 0.1, 2, worker)
    began = time.monotonic()
    with AtlasWorker(hangs=1, deadline=_fixed(DEADLINE)) as worker:
        uv, size = parametrize(wall, 0.1, 2, worker)
        assert worker.retries == 1
    assert DEADLINE <= time.monotonic() - began < DEADLINE + 30
    assert size == expected[1] and np.array_equal(uv, expected[0])


def test_two_hangs_in_a_row_fail_in_one_line_naming_the_object():
    wall = scenes.cornell_box().surfaces[0]
    began = time.monotonic()
    with AtlasWorker(hangs=2, deadline=_fixed(DEADLINE)) as worker, pytest.raises(AtlasFailed) as failure:
        parametrize(wall, 0.1, 2, worker)
    assert time.monotonic() - began < 2 * DEADLINE + 30
    message = str(failure.value)
    assert "\n" not in message and f"object '{wall.name}'" in message and "twice" in message


def test_a_bake_survives_an_injected_hang(monkeypatch):
    """The environment's hooks reach the worker a bake makes for itself, as they do in any process."""
    scene = scenes.cornell_box()
    settings = BakeSettings(spacing=0.25, threshold=1e-3)
    reference = bake(scene, settings)
    monkeypatch.setenv("RADIOSITY_ATLAS_HANGS", "1")
    monkeypatch.setenv("RADIOSITY_ATLAS_DEADLINE", str(DEADLINE))
    result = bake(scene, settings)
    for got, want in zip(result.lightmaps, reference.lightmaps):
        assert np.array_equal(got.pixels, want.pixels)


def test_the_engine_process_never_makes_an_atlas():
    """xatlas is never imported by a bake in this process (its atlases' destruction is what hangs)."""
    code = ("import sys;"
            "from radiosity_addon import scenes; from radiosity_addon.bake import bake;"
            "from radiosity_addon.settings import BakeSettings;"
            "bake(scenes.cornell_box(), BakeSettings(spacing=0.25, threshold=1e-3));"
            "print('xatlas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.stdout.strip().splitlines()[-1] == "False"
