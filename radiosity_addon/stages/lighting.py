"""Stages 6 and 7, the light: the direct light of lamps, sky and emitters (at every texel and over every
element), then the bounces the solve adds, each previewed as it comes."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..lightmaps.texel_light import TEXELS_PER_JOB, TexelJob, TexelRunner, direct_light, local_texel_runner, merged
from ..preparation.materials import LUMINANCE, REFLECTANCE_CAP
from ..progress import (
    SECONDS_PER_ENTRY,
    SECONDS_PER_LINK,
    SECONDS_PER_PAIR,
    SECONDS_PER_RAY,
    SECONDS_PER_TEXEL,
    Previewer,
    Tracker,
)
from ..report import BakeReport
from ..scene import Scene
from ..settings import BakeSettings
from ..solvers.solver import DENSE_UP_TO, StopRule, solve
from ..transport.direct import SKY_SAMPLES, SOFT_SAMPLES, EmitterSet, ReceivingPoints, emitter_irradiance
from ..transport.emitters import emitter_set
from ..transport.visibility import Visibility
from .elements import ElementLayouts, Elements
from .texels import Painter, Texels
from .transport import Transport


@dataclass
class Direct:
    """The elements' direct irradiance (N, 3), and the painter of lightmaps holding the texels' own."""

    irradiance: np.ndarray
    painter: Painter


def plan(tracker: Tracker, scene: Scene, element_count: int, texels: Texels) -> None:
    """The time each phase should take, from the cost model's unit costs (progress.py)."""
    count = element_count
    texel_count = len(texels.receivers) if texels.receivers is not None else 0
    rays = SOFT_SAMPLES * sum(lamp.power > 0 for lamp in scene.lamps) + (SKY_SAMPLES if scene.sky.max() > 0 else 0)
    rays += 64 if texels.emitters is not None and len(texels.emitters) else 0
    dense = count <= DENSE_UP_TO
    tracker.plan(direct=rays * (texel_count or count) * SECONDS_PER_RAY,
                 assembly=0.5 * count * count * SECONDS_PER_PAIR if dense else 1000 * count * SECONDS_PER_LINK,
                 solve=14 * (count * count if dense else 1000 * count) * SECONDS_PER_ENTRY,
                 write=(texel_count or count) * SECONDS_PER_TEXEL)


def light_directly(laid: ElementLayouts, sampled: Elements, transport: Transport, texels: Texels, tracer: Visibility,
                   settings: BakeSettings, tracker: Tracker, previews: Previewer, report: BakeReport,
                   texel_runner: TexelRunner | None) -> Direct:
    """Direct light at the texels (two-level: each texel's own, by chunks on `texel_runner`) and over
    the elements; the first preview shows it."""
    if texel_runner is not None and not laid.two_level:
        report.notes.append("the texel runner (a cluster) had nothing to do: every texel is a solve element in this bake")
    light = (_texel_direct if laid.two_level else _element_direct)(laid, sampled, transport, texels, tracer, settings,
                                                                   tracker, previews, texel_runner)
    report.gathering_texels = int(len(np.unique(light.painter.gathering.rows))) if laid.two_level else 0
    report.rays_cast += transport.full.rays_cast if transport.full is not None else 0
    elements = transport.elements
    report.direct_power = float(elements.area @ (elements.reflectance * light.irradiance).sum(axis=1))
    return light


def _texel_direct(laid, sampled, transport, texels, tracer, settings, tracker, previews, texel_runner) -> Direct:
    """Two-level: the texels light themselves; the elements take their direct light from every source
    as the texels do (their mean over the element: its footprint's Gauss points); the solve then
    carries only reflected light, B - E."""
    scene, elements, receivers, tris = laid.scene, transport.elements, texels.receivers, sampled.triangles
    visibility, full = transport.visibility, transport.full
    job = TexelJob(scene.lamps, scene.sky, texels.emitters, elements, settings.spacing,
                   tris[transport.blockers] if visibility is not None else None,
                   tris[transport.shadowing] if full is not None else None, tris, laid.diagonal, built=(visibility, full, tracer))
    count = len(receivers)
    starts = list(range(0, count, TEXELS_PER_JOB))
    chunks = [receivers.select(slice(start, start + TEXELS_PER_JOB)) for start in starts]
    runner = texel_runner or local_texel_runner
    texel = merged(runner(job, chunks, lambda done: tracker.tell(0.9 * done, "direct light"), tracker.should_cancel), starts, count)
    points, weights = transport.kernel.area_points()
    flat = ReceivingPoints.at(points.reshape(-1, 3), np.repeat(elements.normal, points.shape[1], axis=0))
    direct = np.einsum("np,npc->nc", weights, direct_light(scene.lamps, scene.sky, texels.emitters, flat, visibility, full)
                       .reshape(len(elements), points.shape[1], 3))
    painter = Painter(scene, texels.layouts, settings.store, elements, texel.direct, receivers, texel.stencil, texel.gathering,
                      albedo=np.minimum(receivers.reflectance, REFLECTANCE_CAP))
    previews.show(lambda: painter.paint(None, None), "Direct light", force=True)
    return Direct(direct, painter)


def _element_direct(laid, sampled, transport, texels, tracer, settings, tracker, previews, texel_runner) -> Direct:
    """Every texel an element: lamps and the sky at the elements (emitting surfaces shoot in the solve)."""
    scene, elements, visibility = laid.scene, transport.elements, transport.visibility
    element_points = ReceivingPoints.at(elements.position, elements.normal)
    direct = direct_light(scene.lamps, scene.sky, EmitterSet.empty(), element_points, visibility, transport.full)
    tracker.tell(1.0, "direct light")
    open_share = transport.kernel.open_share[:, None]
    painter = Painter(scene, texels.layouts, settings.store, elements, direct, open_share=open_share)

    def direct_preview() -> list:
        # Emitting surfaces light the elements only in the solve's first sweep, after the factors
        # are built; the preview computes their light ahead (the bake itself does not use it).
        own_surfaces = Scene(scene.surfaces[:laid.baked], scene.lamps, scene.sky)  # back sheets' emission is two-sidedness
        incoming = direct + emitter_irradiance(emitter_set(own_surfaces, settings.spacing), element_points, visibility)
        value = incoming if settings.store == "irradiance" else elements.emission + elements.reflectance * incoming
        return replace(painter, store="radiosity").paint(value, None)

    previews.show(direct_preview, "Direct light", force=True)
    return Direct(direct, painter)


def solve_bounces(laid: ElementLayouts, transport: Transport, light: Direct, settings: BakeSettings, tracker: Tracker,
                  previews: Previewer, report: BakeReport, should_cancel: Callable[[], bool] | None):
    """The light bounced between the elements until the stop rule holds, each gather previewed; the
    report gets the solve's account. Returns the solve's result and the elements' radiosity (N, 3)."""
    elements, kernel, direct, two_level = transport.elements, transport.kernel, light.irradiance, laid.two_level
    colour = transport.effects["colour"].enabled
    reflectance = elements.reflectance if colour else (elements.reflectance @ LUMINANCE)[:, None]
    emission = (elements.emission if colour else (elements.emission @ LUMINANCE)[:, None]) * (0.0 if two_level else 1.0)
    reflected_direct = elements.reflectance * direct if colour else (elements.reflectance * direct) @ LUMINANCE[:, None]

    def on_iterate(x: np.ndarray, gathered: np.ndarray) -> None:
        previews.show(lambda: light.painter.paint(x, gathered), "Bounces")

    threshold = settings.threshold or 4e-3
    result = solve(
        kernel,
        reflectance,
        emission,
        StopRule(settings.threshold, settings.max_shots, tracker.deadline, settings.time_limit),
        interreflection=transport.effects["interreflection"].enabled,
        progress=lambda shots, residual: tracker.tell(tracker.assembly_share + (1 - tracker.assembly_share)
                                                      * np.log(max(residual, 1e-12)) / np.log(threshold), "gathers", residual),
        should_cancel=should_cancel,
        direct=reflected_direct,
        assembly_progress=lambda done: tracker.tell(tracker.assembly_share * done, f"form factors {100 * done:.0f}%"),
        on_iterate=on_iterate,
    )
    if not two_level and "before the first bounce" in result.stop_reason:
        # Out of time before any bounce: the emitters still shoot once, so texels get their direct light.
        first = solve(kernel, reflectance, emission, StopRule(), interreflection=False, should_cancel=should_cancel, direct=reflected_direct)
        result = replace(first, stop_reason=result.stop_reason, converged=False, residual=result.residual)
    _account(report, result, transport)
    return result


def _account(report: BakeReport, result, transport: Transport) -> None:
    """The solve's figures in the report."""
    report.shots = result.shots
    report.gathers = result.sweeps
    report.solve_method = result.method
    report.links = result.links
    report.rays_cast += result.rays_cast
    report.rays_skipped = transport.visibility.rays_skipped if transport.visibility is not None else 0
    report.residual = result.residual
    report.unshot_fraction = result.unshot_fraction
    report.stop_reason = result.stop_reason
    report.converged = result.converged
    report.stopped_by_time_limit = "time limit" in result.stop_reason
    report.emitted_power = float(transport.elements.area @ transport.elements.emission.sum(axis=1))
