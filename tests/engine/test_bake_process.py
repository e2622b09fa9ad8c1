"""A bake in a child process (radiosity_addon/bake_process.py) gives what the bake in this process
gives, with its progress and previews; errors, cancels and a killed child come back as one outcome.
And the previews the engine sends have the final result's layout, direct light first."""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from radiosity_addon.bake import bake
from radiosity_addon.bake_process import BakeProcess
from radiosity_addon.progress import PHASES
from radiosity_addon.scene import Scene, Surface
from radiosity_addon.scenes import cornell_box
from radiosity_addon.settings import BakeCancelled, BakeInputError, BakeSettings

SETTINGS = BakeSettings(spacing=0.2, threshold=1e-3)


def with_a_flat_object(scene: Scene) -> Scene:
    """The scene with an object of no area first (the bake skips it: its lightmap is None)."""
    flat = Surface("Flat", np.zeros((4, 3)), [[0, 1, 2, 3]], reflectance=0.5, emission=0.0)
    return Scene([flat, *scene.surfaces], scene.lamps, scene.sky)


@pytest.mark.parametrize("two_level", ["off", "on"])
def test_previews_have_the_results_layout_and_the_direct_light_comes_first(two_level):
    scene = with_a_flat_object(cornell_box())
    previews = []
    settings = replace(SETTINGS, spacing=0.14, two_level=two_level)
    result = bake(scene, settings, preview=lambda lightmaps, phase: previews.append((lightmaps, phase)))
    assert previews and previews[0][1] == "Direct light"
    assert {phase for _, phase in previews} <= {"Direct light", "Bounces"}
    for lightmaps, _ in previews:
        assert len(lightmaps) == len(scene.surfaces) and lightmaps[0] is None and result.lightmaps[0] is None
        for shown, final in zip(lightmaps[1:], result.lightmaps[1:]):
            assert (shown.width, shown.height) == (final.width, final.height)
            np.testing.assert_array_equal(shown.uv, final.uv)
            assert np.isfinite(shown.pixels).all()
    # The first preview holds the direct light only: the bounces still to come add light.
    room = previews[0][0][1].pixels
    lit = room[..., 3] > 0
    assert room[..., :3][lit].max() > 1.0  # the light itself, and the walls and floor it shines on
    final = result.lightmaps[1].pixels
    assert final[..., :3][lit].mean() > room[..., :3][lit].mean()  # bounces add light


def watch(job: BakeProcess) -> list:
    seen = []
    job.progress_listeners.append(seen.append)
    job.start()
    assert job.wait(timeout=300)
    return seen


def test_a_bake_in_a_child_process_gives_the_bake_of_this_one():
    scene = cornell_box()
    here = bake(scene, SETTINGS)
    job = BakeProcess(scene, SETTINGS, previews=True)
    seen = watch(job)
    assert job.error is None and job.cancelled_in is None
    for there, mine in zip(job.result.lightmaps, here.lightmaps):
        np.testing.assert_allclose(there.pixels, mine.pixels, rtol=1e-6, atol=1e-9)
    assert job.result.report.vpl_count == here.report.vpl_count
    assert job.preview is not None and job.preview.number == job.result.report.previews
    fractions = [p.fraction for p in seen]
    assert np.all(np.diff(fractions) >= 0) and fractions[-1] == 1.0
    assert [p for i, p in enumerate([s.phase for s in seen]) if i == 0 or seen[i - 1].phase != p] == list(PHASES)
    assert job.process.returncode == 0


def test_bad_input_comes_back_as_its_own_error():
    dark = Scene([replace(s, emission=np.zeros_like(s.emission)) for s in cornell_box().surfaces])
    job = BakeProcess(dark, SETTINGS)
    watch(job)
    assert isinstance(job.error, BakeInputError) and "no light" in str(job.error)


def test_cancels_stop_the_child():
    settings = replace(SETTINGS, spacing=0.04, threshold=1e-6)  # ~40,000 points: far longer than the waits here
    job = BakeProcess(cornell_box(), settings)
    job.start()
    while job.progress is None or job.progress.phase == "Preparing":
        time.sleep(0.01)
    job.cancel()
    assert job.wait(timeout=60)
    assert isinstance(job.error, BakeCancelled) and job.cancelled_in and job.result is None

    hooked = BakeProcess(cornell_box(), settings, after_checks=3)  # the tests' hook, counted in the child
    watch(hooked)
    assert isinstance(hooked.error, BakeCancelled) and hooked.cancelled_in

    early = BakeProcess(cornell_box(), settings)  # a cancel before the child has had its inputs
    early.start()
    early.cancel()
    assert early.wait(timeout=60) and isinstance(early.error, BakeCancelled)

    killed = BakeProcess(cornell_box(), settings)
    killed.start()
    while killed.progress is None:
        time.sleep(0.01)
    killed.kill()
    assert killed.wait(timeout=60) and isinstance(killed.error, BakeCancelled)
    assert killed.process.returncode < 0


def test_the_child_runs_in_a_python_interpreter(monkeypatch, tmp_path):
    """Where `sys.executable` names Blender itself, the interpreter of this Python's prefix; none: None."""
    import sys

    from radiosity_addon import child_process

    assert child_process.python_executable() == sys.executable
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    (tmp_path / "bin").mkdir()
    python = tmp_path / "bin" / f"python{version}"
    python.write_text("")
    monkeypatch.setattr(sys, "executable", str(tmp_path / "blender"))
    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    assert child_process.python_executable() == str(python)
    python.unlink()
    assert child_process.python_executable() is None
