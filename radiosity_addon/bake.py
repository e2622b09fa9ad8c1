"""The bake: the caller's scene through the stages (stages/) to one lightmap per surface and a report.

input (checks, preparation) -> element layouts (lightmap UVs) -> elements -> transport (effects,
tracers, kernel) -> texels -> direct light -> bounces (the solve) -> textures.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .lightmaps.atlas_worker import AtlasWorker
from .lightmaps.texel_light import TexelRunner
from .lightmaps.textures import Lightmap
from .progress import Previewer, Progress, Tracker
from .report import BakeReport
from .scene import Scene
from .settings import BakeSettings
from .stages.elements import lay_out_elements, sample_elements
from .stages.inputs import read_input
from .stages.lighting import light_elements, light_texels, plan, solve_bounces
from .stages.texels import as_rgb, finished, lay_out_texels
from .stages.transport import decide_transport


@dataclass
class BakeResult:
    """lightmaps: one per scene surface, same order (None for a surface with lightmap=False).
    element_*: the elements, for the point view."""

    lightmaps: list[Lightmap | None]
    report: BakeReport
    element_positions: np.ndarray
    element_radiosity: np.ndarray
    element_surface: np.ndarray


class PhaseClock:
    """Seconds spent in each phase of the report (`report.seconds`), each phase ended by `done(name)`."""

    def __init__(self, report: BakeReport) -> None:
        self.report = report
        self.clock = time.perf_counter()

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.report.seconds[name] = self.report.seconds.get(name, 0.0) + now - self.clock
        self.clock = now


def bake(
    scene: Scene,
    settings: BakeSettings,
    progress: Callable[[Progress], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    preview: Callable[[list[Lightmap | None], str], None] | None = None,
    texel_runner: TexelRunner | None = None,
) -> BakeResult:
    """Bake the diffuse light of every surface into its lightmap. Never modifies the inputs'
    geometry; raises BakeInputError on bad input and BakeCancelled when should_cancel() says so.
    progress(Progress) follows the phases (progress.py); preview(lightmaps, phase) receives the
    lightmaps so far, about once a second, while the light is being solved. A time limit covers
    the whole bake: when it passes, the bake returns the light it has, never less than the
    direct light unless the texels' direct light alone would overrun the limit by more than two
    seconds (objects not wholly lit then keep the elements' light), and its report says so. texel_runner lights the texels' chunks (texel_light.py:
    in this process's threads by default, or on a cluster)."""
    with AtlasWorker() as atlases:  # xatlas's own process (atlas_worker.py), for the whole bake
        return _bake(scene, settings, progress, should_cancel, preview, texel_runner, atlases)


def _bake(scene: Scene, settings: BakeSettings, progress, should_cancel, preview, texel_runner,
          atlases: AtlasWorker) -> BakeResult:
    report = BakeReport()
    tracker = Tracker(progress, should_cancel, settings.time_limit)
    clock = PhaseClock(report)

    tracker.begin("Preparing")
    given = read_input(scene, settings, report)
    previews = Previewer(None if preview is None else lambda lightmaps, phase: preview(given.as_caller(lightmaps), phase),
                         tracker.started)
    clock.done("check")

    laid = lay_out_elements(given.prepared, settings, atlases, tracker, report)
    clock.done("lightmap")

    sampled = sample_elements(laid, settings, report)
    clock.done("sampling")
    tracker.tell(0.35, "effects")

    transport = decide_transport(laid, sampled, settings, report, should_cancel)
    clock.done("effects")

    texels = lay_out_texels(laid, transport.elements, settings, atlases, tracker, report)
    atlases.close()
    element_light = light_elements(laid, transport, settings, previews)
    plan(tracker, laid.scene, transport.elements, texels, element_light, previews, report,
         transport.effects["interreflection"].enabled)
    tracker.begin("Direct light")
    light = light_texels(laid, sampled, transport, texels, element_light, given.tracer, settings, tracker, previews,
                         report, texel_runner)
    clock.done("direct")

    tracker.begin("Bounces")
    result = solve_bounces(laid, transport, light, settings, tracker, previews, report, should_cancel)
    clock.done("solve")

    tracker.begin("Writing textures")
    elements = transport.elements
    lightmaps = finished(light.painter, result, len(elements), settings.dilation)
    report.previews, report.preview_seconds = previews.count, previews.seconds
    tracker.tell(1.0, "done")
    clock.done("textures")

    radiosity = as_rgb(result.radiosity) + (elements.emission if laid.two_level else 0.0)
    own = elements.surface < laid.baked  # the elements of the caller's surfaces, not of the back sheets
    return BakeResult(given.as_caller(lightmaps), report, elements.position[own] + given.prepared.centre, radiosity[own],
                      np.asarray(given.kept)[elements.surface[own]])
