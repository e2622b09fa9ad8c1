"""A bake as the modal operator runs it (the engine in a child process): previews arrive, direct light
first, then the bounces; the bar fills monotonically to 1; the main thread stays free; Esc during a
preview and a closed file leave everything as it was.

In the bpy module there is no window, so timers and modal operators never run by themselves; these
tests drive the operator's own `modal` with stand-in timer events, as Blender's event loop would.
"""
from __future__ import annotations

import sys
import time
from types import SimpleNamespace

import bpy
import numpy as np
import pytest

from scripts.demo_scene import build_demo_scene
from test_bake_operator import IMAGE, bake, snapshot

MODULE = "bl_ext.radiosity_test.radiosity_baker"
SPACING = 0.1  # the demo box at about 3,000 points: a few seconds, so previews come after the direct light
# The main thread's loop sleeps this long between looks at the job, as a 100 ms timer would wait.
SLEEP = 0.01
# A look never comes a second late. What the engine does cannot take the main thread's lock in a
# child process; what is left is this process's own work (the pipe thread unpickling progress and
# previews, the timer's work) and the OS scheduler, which on a loaded machine alone can delay a look
# by a tenth of a second. How free the main thread stays is measured by bench/preview_bench.py; this
# bound catches the main thread waiting on the bake, which no load explains.
WORST_GAP = 1.0


def ops():
    return sys.modules[f"{MODULE}.operators"]


class Modal:
    """Blender's event loop for one modal bake: the operator's own invoke set-up, then its `modal`
    with a TIMER event every `SLEEP` seconds (Esc when asked)."""

    def __init__(self, spacing: float = SPACING) -> None:
        props = bpy.context.scene.radiosity
        props.quality = "CUSTOM"
        props.spacing = spacing
        if props.spacing > 0:
            props.resolution = 1 / props.spacing  # one lightmap texel per point
        props.threshold = 0.001
        operator_class = bpy.types.RADIOSITY_OT_bake
        self.reports: list[tuple[set, str]] = []
        self.operator = SimpleNamespace(cancel_after_checks=-1, cancel_at="", _timer=None, _shown=0,
                                        report=lambda kind, text: self.reports.append((set(kind), text)))
        self.operator._end = lambda context: operator_class._end(self.operator, context)
        self.job = ops().bake._prepare(bpy.context, self.operator, previews=True)
        self.operator._job = self.job
        props.is_baking = True
        ops().bake.bakes.running = self.job
        self.modal = operator_class.modal
        self.job.start()

    def tick(self, event: str = "TIMER") -> set[str]:
        return self.modal(self.operator, bpy.context, SimpleNamespace(type=event, value="PRESS"))


@pytest.fixture(scope="module")
def watched_bake(extension):
    """One modal bake of the demo box, watched from the main thread: every progress the job received
    (in the pipe thread), every preview frame the operator put on screen, and the gaps between the
    main thread's looks."""
    bpy.ops.wm.read_homefile(app_template="")
    build_demo_scene()
    received = []
    ops().bake.bakes.progress_listeners.append(received.append)
    try:
        modal = Modal()
        frames, gaps, bars = [], [], []
        preview = sys.modules[f"{MODULE}.operators.preview"]
        last = time.perf_counter()
        outcome = {"RUNNING_MODAL"}
        while outcome == {"RUNNING_MODAL"}:
            time.sleep(SLEEP)
            now = time.perf_counter()
            gaps.append(now - last - SLEEP)
            outcome = modal.tick()
            last = time.perf_counter()
            shown = preview.current()
            if shown is not None and (not frames or frames[-1].number != shown.number):
                frames.append(shown)
            if modal.job.latest is not None:
                bars.append((modal.job.latest.fraction, modal.job.words()[0], modal.job.status()))
        return SimpleNamespace(outcome=outcome, frames=frames, gaps=np.array(gaps), bars=bars, received=received,
                               job=modal.job, reports=modal.reports, after=preview.current())
    finally:
        ops().bake.bakes.progress_listeners.remove(received.append)


def test_previews_show_the_direct_light_first_then_the_bounces(watched_bake):
    watched = watched_bake
    assert watched.outcome == {"FINISHED"}, watched.reports
    phases = [frame.phase for frame in watched.frames]
    assert phases[0] == "Direct light" and "Bounces" in phases and set(phases) == {"Direct light", "Bounces"}, phases
    assert phases == sorted(phases, key=["Direct light", "Bounces"].index)
    assert watched.after is None  # the preview is gone once the bake is written
    names = [s.name for s in watched.job.read.scene.surfaces]
    direct = watched.frames[0]
    assert {layer.surface for layer in direct.layers} == set(range(len(names)))  # every demo surface has a lightmap
    # each layer's triangles carry UVs inside the lightmap
    for layer in watched.frames[-1].layers:
        assert layer.corners.shape[0] == layer.uv.shape[0] and np.all((layer.uv >= 0) & (layer.uv <= 1))
        assert layer.pixels.dtype == np.float32 and np.isfinite(layer.pixels).all()


def test_previews_shade_as_the_baked_material(watched_bake):
    """A texel of light arriving shows times the face's albedo plus its own emission, as the material
    shows it: the red wall's albedo is red, the lamp glows (it would draw black on light alone)."""
    watched = watched_bake
    surfaces = watched.job.read.scene.surfaces
    names = [s.name for s in surfaces]
    assert watched.job.settings.store == "irradiance"
    layers = {names[layer.surface]: layer for layer in watched.frames[0].layers}
    for name in ("Left Wall", "Light"):
        layer, surface = layers[name], surfaces[names.index(name)]
        _, patch_of_tri = surface.triangles()
        np.testing.assert_allclose(layer.albedo, np.repeat(surface.reflectance[patch_of_tri], 3, axis=0), rtol=1e-6)
        np.testing.assert_allclose(layer.emission, np.repeat(surface.emission[patch_of_tri], 3, axis=0) / np.pi,
                                   rtol=1e-6)
        assert layer.albedo.shape == layer.emission.shape == layer.corners.shape
    red = layers["Left Wall"].albedo
    assert np.all(red[:, 0] > 2 * red[:, 1])
    assert layers["Light"].emission.min() > 0 and layers["Left Wall"].emission.max() == 0
    preview = sys.modules[f"{MODULE}.operators.preview"]
    as_is = preview.Surfaces.of(watched.job.read.scene, "radiosity")  # the texel is the radiance already
    assert all(np.all(a == 1) for a in as_is.albedo) and all(np.all(e == 0) for e in as_is.emission)


def _mean_brightness(watched, frame, name: str) -> float:
    index = [s.name for s in watched.job.read.scene.surfaces].index(name)
    layer = next(layer for layer in frame.layers if layer.surface == index)
    pixels = layer.pixels.reshape(layer.height, layer.width, 4)
    return float(pixels[..., :3][pixels[..., 3] > 0].mean())


def test_each_preview_adds_light_to_the_one_before(watched_bake):
    """The first preview is the direct light alone: each later one, and the bake, only add bounced light."""
    watched = watched_bake
    preview = sys.modules[f"{MODULE}.operators.preview"]
    names = [s.name for s in watched.job.read.scene.surfaces]
    for name in ("Floor", "Ceiling", "Back Wall", "Tall Block"):
        final = watched.job.result.lightmaps[names.index(name)].pixels
        shown = preview.texel_values(final[..., :3])[final[..., 3] > 0].mean()
        assert shown > _mean_brightness(watched, watched.frames[0], name) + 0.02, name
    # 2% for the iterates' wobble and the direct light's ray noise
    for before, after in zip(watched.frames, watched.frames[1:]):
        for name in names:
            assert _mean_brightness(watched, after, name) >= 0.98 * _mean_brightness(watched, before, name), name


def test_the_bar_fills_monotonically_to_the_end(watched_bake):
    received = [p.fraction for p in watched_bake.received]
    assert received[0] < 0.05 and received[-1] == 1.0
    assert np.all(np.diff(received) >= 0), received
    phases = [p.phase for p in watched_bake.received]
    order = sys.modules[f"{MODULE}.radiosity_addon.progress"].PHASES
    assert [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p] == list(order)
    seen = [fraction for fraction, _, _ in watched_bake.bars]
    assert np.all(np.diff(seen) >= 0) and seen[-1] == 1.0
    for fraction, bar, status in watched_bake.bars:  # the panel and the status bar say the same
        assert bar.endswith(f"{100 * fraction:.0f}%") and bar in status


def test_the_main_thread_is_never_blocked(watched_bake):
    """The worst gap between two looks of the main thread during the whole bake (module docstring)."""
    gaps = watched_bake.gaps
    assert len(gaps) > 100  # a bake of more than a second
    assert gaps.max() < WORST_GAP, (gaps.max(), np.percentile(gaps, [50, 99]))


def test_esc_during_a_preview_leaves_the_file_as_it_was():
    build_demo_scene()
    assert bake(spacing=0.25) == {"FINISHED"}  # an earlier bake must survive untouched
    before = snapshot()
    image = bpy.data.images[IMAGE]
    pixels = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(pixels)
    preview = sys.modules[f"{MODULE}.operators.preview"]

    modal = Modal()
    outcome = {"RUNNING_MODAL"}
    while preview.current() is None and outcome == {"RUNNING_MODAL"}:
        time.sleep(SLEEP)
        outcome = modal.tick()
    assert outcome == {"RUNNING_MODAL"}, "the bake ended before its first preview"
    modal.tick("ESC")
    while outcome == {"RUNNING_MODAL"}:
        time.sleep(SLEEP)
        outcome = modal.tick()
    assert outcome == {"CANCELLED"} and "cancelled" in modal.reports[-1][1]
    assert modal.job.process.process.returncode is not None  # the child is gone
    assert preview.current() is None and ops().bake.bakes.running is None
    assert not bpy.context.scene.radiosity.is_baking
    assert snapshot() == before
    again = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(again)
    np.testing.assert_array_equal(pixels, again)


def test_a_closed_file_stops_the_bake():
    build_demo_scene()
    modal = Modal()
    assert modal.tick() == {"RUNNING_MODAL"}
    bpy.ops.wm.read_homefile(app_template="")  # load_pre: the bake belonged to the old file
    assert modal.job.abandoned and ops().bake.bakes.running is None
    assert modal.job.wait(timeout=30) and modal.job.result is None
    assert modal.tick() == {"CANCELLED"}
    assert IMAGE not in bpy.data.images


def test_a_child_that_dies_is_a_failure_in_one_line():
    build_demo_scene()
    modal = Modal()
    while modal.job.latest is None:
        time.sleep(SLEEP)
    modal.job.process.process.kill()  # SIGKILL, as the system's out-of-memory killer sends
    outcome = {"RUNNING_MODAL"}
    while outcome == {"RUNNING_MODAL"}:
        time.sleep(SLEEP)
        outcome = modal.tick()
    assert outcome == {"CANCELLED"}
    kind, text = modal.reports[-1]
    assert kind == {"ERROR"} and "\n" not in text and "memory" in text, text


@pytest.mark.parametrize("quality", ["DRAFT", "MEDIUM"])
def test_the_panels_point_estimate_is_within_30_percent_on_the_demo(extension, quality):
    """What the sidebar says before the bake (scene_extent, estimate_counts) against what the bake placed."""
    build_demo_scene()
    bpy.context.view_layer.update()
    props = bpy.context.scene.radiosity
    props.quality = quality
    resolved = props.resolve(bpy.context.view_layer)
    stats = extension.operators.properties.extent(bpy.context.view_layer)[2]
    counts = extension.radiosity_addon.estimates.estimate_counts(stats, resolved.spacing, resolved.texel_size)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    placed, texels = bpy.context.scene.radiosity.last_elements, bpy.context.scene.radiosity.last_texels
    assert counts.elements == pytest.approx(placed, rel=0.3), (counts, placed)
    assert counts.texels == pytest.approx(texels, rel=0.3), (counts, texels)
    assert extension.operators.bake.last_report(bpy.context.scene)["two_level"]


def test_without_an_interpreter_for_a_child_the_bake_runs_in_a_thread(monkeypatch):
    build_demo_scene()
    monkeypatch.setattr(ops().bake, "python_executable", lambda: None)
    modal = Modal(spacing=0.25)
    assert modal.job.process is None
    outcome = {"RUNNING_MODAL"}
    while outcome == {"RUNNING_MODAL"}:
        time.sleep(SLEEP)
        outcome = modal.tick()
    assert outcome == {"FINISHED"} and IMAGE in bpy.data.images
