"""Stages 6 and 7, the light: the direct light of lamps, sky and emitters (at every texel and over every
element), then the bounces the solve adds, each previewed as it comes."""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..costs import measuring_seconds, phase_seconds, refining_seconds, shadow_rays, watched_seconds
from ..elements.sampling import ElementSet
from ..lightmaps.hot_elements import corrections, hot_elements
from ..lightmaps.smoothing import smoothing
from ..lightmaps.stand_ins import TEXELS_PER_STAND_IN, FacePoints, StandInTexels, measured_factors, restricted_light
from ..lightmaps.texel_light import (
    GATHER_RAYS,
    INTERPOLATION_RADIUS,
    TEXELS_PER_JOB,
    TexelJob,
    TexelLight,
    TexelRunner,
    direct_light,
    local_texel_runner,
    merged,
    view_distances,
)
from ..preparation.materials import LUMINANCE, REFLECTANCE_CAP
from ..progress import PHASES, Previewer, Tracker, weighed
from ..report import BakeReport
from ..scene import Scene
from ..settings import BakeSettings
from ..solvers.blocks import worker_count
from ..solvers.solver import solve
from ..solvers.stop import StopReason, StopRule
from ..transport.direct import EmitterSet, ReceivingPoints, emitter_irradiance
from ..transport.emitters import emitter_set
from ..transport.visibility import Visibility
from .elements import ElementLayouts, Elements
from .texels import Painter, PartPainter, Texels, stored
from .transport import Transport

# Seconds past the time limit the texels may still take their direct light: a bake keeps at least its
# direct light unless that alone would overrun the limit by more (the rest of the bake then takes
# about a second more).
DIRECT_GRACE = 2.0
BATCH_SECONDS = 0.25  # texels lit between two chances of a preview, in seconds of work (when previews are shown)
TIMED_SECONDS = 0.05  # the elements' direct light timed at least this long gives the texels' cost per point
# Texels a chunk of the first batch holds in this process's threads when the batches are watched
# (previews, a time limit): that batch, a piece of one chunk a thread, then takes under a second on the slowest
# scene measured (the decimated Sponza, about 0.2 ms a texel a thread), so the first texels' preview
# comes soon. Later chunks keep TEXELS_PER_JOB: smaller ones cost more a texel (on the furnished
# room, chunks of 4096 texels took 40 us a texel in two threads against 25 us for 16,384, and gained
# nothing from the second thread), which also makes the first batch's pace slower than the phase's.
# A texel's light does not depend on its chunk.
FIRST_CHUNK_TEXELS = 1 << 12
# Texels lit together in a chunk's every run (`_texel_order`): on the demo at Medium, chunks of runs of
# 1024 differed in cost a texel by 18% (standard deviation over mean), against 76% for whole chunks
# of neighbours, and took as long in all.
SHUFFLED_BLOCK = 1 << 10


@dataclass
class ElementLight:
    """The elements' direct irradiance (N, 3) from lamps, sky and (two-level) the emitting faces
    (`emitters`), and the painter of lightmaps at the elements' own resolution."""

    irradiance: np.ndarray
    emitters: EmitterSet | None
    painter: Painter
    seconds_per_point: float | None = None  # the direct light's measured cost per point, where enough to tell
    bounce_seconds: tuple[float, float] | None = None  # the Bounces' modelled assembly and gathers, alone (plan)


@dataclass
class Direct:
    """The elements' direct irradiance (N, 3), and the painter of lightmaps holding the texels' own."""

    irradiance: np.ndarray
    painter: Painter


def plan(tracker: Tracker, scene: Scene, elements: ElementSet, texels: Texels, light: ElementLight, previews: Previewer,
         report: BakeReport, interreflection: bool) -> None:
    """The time each phase should take, by the cost model (costs.py); the texels' direct light at
    the cost per point the elements' own just took, where that was enough work to time. The Direct
    light phase ends with the stand-ins' measured factors and, when previews are drawn, one preview
    of every texel's light, which costs about as much as writing the textures. Where someone watches (or
    a time limit may end it) the Bounces' assembly takes longer by the shots beside it and their
    previews (costs.watched_seconds), each taken to cost what writing the textures does until the
    preview of every texel's light is timed (`light_texels`)."""
    element_count = len(elements)
    texel_count = len(texels.receivers) if texels.receivers is not None else 0
    report.emitting_faces = len(light.emitters) if light.emitters is not None else 0
    rays = shadow_rays(sum(lamp.power > 0 for lamp in scene.lamps), scene.sky.max() > 0, report.emitting_faces > 0)
    # the elements' light was timed in one thread; the texels take theirs in a thread per core
    per_texel = None if light.seconds_per_point is None else light.seconds_per_point / worker_count()
    pixels = sum(int(a["width"]) * int(a["height"]) for a in report.atlases)
    expected = phase_seconds(report.patch_count, element_count, texel_count or element_count, rays, report.emitting_faces,
                             direct_per_receiver=per_texel, pixels=pixels or None, stand_ins=_stand_ins(elements))
    # Every texel an element: the elements' direct light, just taken, was the texels' too.
    last_preview = expected.write if texel_count and previews.preview is not None else 0.0
    measuring = _measuring_seconds(elements, texel_count, interreflection)
    light.bounce_seconds = (expected.assembly, expected.solve) if interreflection else None
    assembly = expected.assembly
    if interreflection and (previews.preview is not None or tracker.deadline is not None):
        # shots beside the assembly, and their previews at about what writing the textures costs
        assembly = watched_seconds(assembly, expected.write if previews.preview is not None else 0.0, previews.cost)
    tracker.plan(direct=expected.direct + last_preview + measuring if texel_count else 0.0, assembly=assembly,
                 solve=expected.solve, write=expected.write)


def _measuring_seconds(elements: ElementSet, texel_count: int, interreflection: bool) -> float:
    """The cost model's seconds for the stand-ins' measured factors, taken once every texel is lit."""
    stand_ins = _stand_ins(elements)
    if not (texel_count and stand_ins and interreflection):
        return 0.0
    return measuring_seconds(stand_ins, texel_count / len(elements), GATHER_RAYS, TEXELS_PER_STAND_IN)


def _stand_ins(elements: ElementSet) -> int:
    """How many elements stand in for the faces they merge (no exact footprint)."""
    return int(elements.stand_in.sum())


def light_elements(laid: ElementLayouts, transport: Transport, settings: BakeSettings, previews: Previewer) -> ElementLight:
    """Direct light over the elements, and the first preview: the elements' light at their own
    resolution (the lightmap at the spacing), before any texel is lit."""
    scene, elements, visibility, full = laid.scene, transport.elements, transport.visibility, transport.full
    open_share = transport.kernel.open_share[:, None]
    element_points = ReceivingPoints.at(elements.position, elements.normal)
    seconds_per_point = None  # measured where the texels will need it
    if laid.two_level:
        # The elements take their direct light from every source as the texels will (their mean over the
        # element: its footprint's Gauss points); the solve then carries only reflected light, B - E.
        emitters = emitter_set(scene, settings.spacing)
        points, weights = transport.kernel.area_points()
        flat = ReceivingPoints.at(points.reshape(-1, 3), np.repeat(elements.normal, points.shape[1], axis=0))
        for tracer in (visibility, full):
            if tracer is not None:
                tracer.warm()  # timed below: the rays, not the builds
        began = time.perf_counter()
        at_points = direct_light(scene.lamps, scene.sky, emitters, flat, visibility, full)
        took = time.perf_counter() - began
        direct = np.einsum("np,npc->nc", weights, at_points.reshape(len(elements), points.shape[1], 3))
        if took >= TIMED_SECONDS:
            seconds_per_point = took / len(flat.points)
    else:
        emitters = None
        direct = direct_light(scene.lamps, scene.sky, EmitterSet.empty(), element_points, visibility, full)
    painter = Painter(scene, laid.layouts, settings.store, elements, direct, open_share=open_share)

    def first_preview() -> list:
        # Two-level: the light at the elements' centres, as texels take theirs (not the footprint means
        # the solve needs), so the texels' previews after it only add light.
        shown = direct_light(scene.lamps, scene.sky, emitters, element_points, visibility, full) if laid.two_level else direct
        if not laid.two_level:
            # Emitting surfaces light the elements in the solve's first sweep, after the factors are built;
            # the preview computes their light ahead (the bake itself does not use it).
            own = Scene(scene.surfaces[:laid.baked], scene.lamps, scene.sky)  # back sheets' emission is two-sidedness
            shown = direct + emitter_irradiance(emitter_set(own, settings.spacing), element_points, visibility)
        value = stored(settings.store, shown, elements.emission, elements.reflectance)
        return replace(painter, store="radiosity").paint(value, None)

    # Where texels are as coarse as the elements (within float rounding of the sidebar's resolution),
    # the texels' own direct light comes as soon: no coarser picture first.
    if not laid.two_level or settings.texel_for() < 0.9 * settings.spacing:
        previews.show(first_preview, "Direct light", force=True)
    return ElementLight(direct, emitters, painter, seconds_per_point)


def light_texels(laid: ElementLayouts, sampled: Elements, transport: Transport, texels: Texels, light: ElementLight,
                 tracer: Visibility, settings: BakeSettings, tracker: Tracker, previews: Previewer, report: BakeReport,
                 texel_runner: TexelRunner | None) -> Direct:
    """Direct light at every texel (two-level: by chunks on `texel_runner`, a preview about once a
    second of the texels lit so far, and one of them all, whose cost tells the writing's); every
    texel an element, the elements' light is theirs."""
    if not laid.two_level:
        if texel_runner is not None:
            report.notes.append("the texel runner (a cluster) had nothing to do: every texel is a solve element in this bake")
        tracker.tell(1.0, "direct light")
        direct = Direct(light.irradiance, light.painter)
    else:
        scene, tris, visibility, full = laid.scene, sampled.triangles, transport.visibility, transport.full
        bounces = transport.effects["interreflection"].enabled
        hot = hot_elements(transport.elements, light.irradiance) if bounces and visibility is not None else np.zeros(0, dtype=np.int64)
        job = TexelJob(scene.lamps, scene.sky, light.emitters, transport.elements, settings.spacing,
                       tris[transport.blockers] if visibility is not None else None,
                       tris[transport.shadowing] if full is not None else None, tris, laid.diagonal,
                       hot=hot, built=(visibility, full, tracer))
        painter = Painter(scene, texels.layouts, settings.store, transport.elements, np.zeros((0, 3)), texels.receivers,
                          albedo=np.minimum(texels.receivers.reflectance, REFLECTANCE_CAP))
        measuring = _measuring_seconds(transport.elements, len(texels.receivers), bounces)
        shown = previews.count
        texel, lit = _lit_by_chunks(job, texels.receivers, texel_runner or local_texel_runner, tracker, previews, painter,
                                    measuring, TEXELS_PER_JOB if texel_runner is not None else FIRST_CHUNK_TEXELS)
        painter = replace(painter, direct=texel.direct, stencil=texel.stencil, gathering=texel.gathering)
        if previews.count > shown:  # at the cost of the texels lit so far's preview, for the steps that follow
            _rebudget_bounces(tracker, light, previews)
        irradiance = light.irradiance
        if lit == len(texels.receivers):
            painter = _refined(painter, texel, job, texels, settings, tracker)
        if lit < len(texels.receivers):  # the time limit: what is not wholly lit keeps the elements' light
            painter = _cut_short(painter, lit, light, settings, report)
        else:  # stand-in elements take their light and their factors from their texels
            covered = StandInTexels.of(texels.receivers, transport.elements, settings.spacing, tracer)
            irradiance = restricted_light(irradiance, texel.direct, covered)
            faces = FacePoints.of(sampled.triangles, np.searchsorted(sampled.patch_base, sampled.triangle_patch, side="right") - 1,
                                  transport.elements, covered, settings.spacing)
            if len(faces.element):  # the stand-ins no texel covers: at their faces (a back sheet's)
                at = ReceivingPoints(faces.position, faces.normal, faces.normal)
                irradiance = faces.restricted(irradiance, direct_light(scene.lamps, scene.sky, light.emitters, at, visibility, full))
            if bounces:
                transport.kernel.measured = measured_factors(texels.receivers, covered, transport.elements,
                                                             settings.spacing, tracer, tracker.should_cancel,
                                                             _measuring_progress(tracker, measuring))
        previews.show(lambda: painter.paint(None, None), "Direct light", force=True)  # every texel's, before any bounce
        if previews.preview is not None:
            tracker.expect(PHASES[-1], max(tracker.expected.get(PHASES[-1], 0.0), previews.cost))
            _rebudget_bounces(tracker, light, previews)
        report.gathering_texels = int(len(np.unique(texel.gathering.rows)))  # the hot elements' entries aside
        direct = Direct(irradiance, painter)
    report.rays_cast += transport.full.rays_cast if transport.full is not None else 0
    elements = transport.elements
    report.direct_power = float(elements.area @ (elements.reflectance * direct.irradiance).sum(axis=1))
    return direct


def _rebudget_bounces(tracker: Tracker, light: ElementLight, previews: Previewer) -> None:
    """The Bounces' expected seconds with their previews at the cost of the last preview of the texels
    (not the writing's model, which the plan had to take): the shots' previews paint the same texels."""
    if light.bounce_seconds is not None and previews.preview is not None:
        assembly, gathers = light.bounce_seconds
        tracker.expect(PHASES[2], watched_seconds(assembly, previews.cost, previews.cost) + gathers)


def _refined(painter: Painter, texel: TexelLight, job: TexelJob, texels: Texels, settings: BakeSettings,
             tracker: Tracker) -> Painter:
    """Every texel lit: the gathering texels' bounced light filtered (smoothing.py) and the hot
    elements' light by the texels' own rays (hot_elements.py). Both run after the last chunk, so the
    time left counts their modelled seconds (costs.refining_seconds) beside the phase's tail."""
    receivers, visibility = texels.receivers, job.tracers()[0]
    gathering = np.unique(texel.gathering.rows)
    tail = tracker.tail or (1.0, 0.0)
    tracker.ends_with(tail[0], tail[1] + refining_seconds(len(gathering), len(receivers), len(job.hot)))
    tracker.tell(tracker.phase_done, "smoothing")
    if len(gathering):
        sides = np.array([settings.texel_for(surface.lightmap_scale) for surface in painter.scene.surfaces])
        views = view_distances(job.tracers()[2], receivers.position[gathering], receivers.normal[gathering])
        painter = replace(painter, smoothing=smoothing(receivers, [layout[1] if layout else None for layout in texels.layouts],
                                                       sides[receivers.surface], gathering, views, visibility))
    if len(job.hot):
        painter = replace(painter, gathering=corrections(receivers.position, job.elements, job.hot,
                                                         INTERPOLATION_RADIUS * settings.spacing, visibility,
                                                         texel.stencil, texel.gathering, texel.hot))
    tracker.ends_with(*tail)
    return painter


def _measuring_progress(tracker: Tracker, measuring: float) -> Callable[[float], None]:
    """The bar through the stand-ins' measuring rays, which follow the texels' chunks: their modelled
    `measuring` seconds' share of the phase's rest (`Tracker.ends_with`), the rest of them left: at the
    model's rate, then, once blocks of rays are done, at theirs, weighed against the model as the
    tracker weighs a phase's pace (progress.weighed)."""
    counted, rest = tracker.tail if tracker.tail is not None else (1.0, 0.0)
    share = (1.0 - counted) * min(measuring / rest, 1.0) if rest > 0 else 0.0
    began = time.perf_counter()

    def tell(done: float) -> None:
        left = measuring * (1.0 - done)
        if done > 0:
            watched = time.perf_counter() - began
            left = weighed(left, watched * (1.0 - done) / done, watched)
        tracker.ends_with(counted + share * done, max(rest - measuring, 0.0) + left)
        tracker.tell(counted + share * done, "stand-ins' factors")

    return tell


def _lit_by_chunks(job: TexelJob, receivers, runner: TexelRunner, tracker: Tracker, previews: Previewer,
                   painter: Painter, measuring: float, first_chunk: int) -> tuple[TexelLight, int]:
    """The texels' light, chunk by chunk, and how many texels it holds (with a time limit, a prefix).
    A chunk is SHUFFLED_BLOCK runs of texels from all over the lightmaps (`_texel_order`: texels
    differ in cost by object and by lamp, and most where they gather, so each chunk's pace is the
    whole phase's), or, with a time limit, the texels in order until DIRECT_GRACE seconds past it
    (objects whole first; a texel's light does not depend on its chunk). With no one watching and
    no time limit, every chunk goes to the runner at once. Otherwise in batches of about
    BATCH_SECONDS of work (a chunk a thread at least), each followed by a preview of the texels lit
    so far when one is due. `measuring`: the modelled seconds of the stand-ins' measuring rays,
    which follow the chunks. `first_chunk`: texels a chunk of the first batch holds, where batches
    are watched (the first chunk is cut into a piece of that many a thread, the first batch, and
    its rest)."""
    count = len(receivers)
    watched = previews.preview is not None or tracker.deadline is not None
    order = _texel_order(count, shuffled=tracker.deadline is None)
    jobs = list(range(0, count, TEXELS_PER_JOB))
    threads = os.cpu_count() or 1
    pieces = [list(range(start, min(start + TEXELS_PER_JOB, count), first_chunk))[:threads + 1] if k == 0 and watched
              else [start] for k, start in enumerate(jobs)]
    starts = [piece for job_pieces in pieces for piece in job_pieces]
    rows = [order[start:stop] for start, stop in zip(starts, starts[1:] + [count])]
    sizes = np.array([len(r) for r in rows])
    chunks = [receivers.select(r) for r in rows]
    # of the phase: the rest is the stand-ins' measuring rays and the preview of every texel's light after them (plan)
    planned, write = tracker.expected.get(PHASES[1], 0.0), tracker.expected.get(PHASES[-1], 0.0)
    write = write if previews.preview is not None else 0.0
    rest = write + measuring
    of_phase = 1.0 - rest / planned if planned > rest > 0 else 1.0
    if not watched:
        if of_phase < 1.0:
            tracker.ends_with(of_phase, measuring)
        return merged(runner(job, chunks, lambda done: tracker.tell(of_phase * done, "direct light"), tracker.should_cancel),
                      rows, count), count

    def last_preview_costs() -> None:  # as the previews so far did (the first: the elements' light)
        if of_phase < 1.0:
            tracker.ends_with(of_phase, (previews.cost if write and previews.count else write) + measuring)

    last_preview_costs()
    parts: list[TexelLight] = []
    pace, lit_count = None, 0  # pace: seconds per texel so far; lit_count: texels lit so far

    def lit_so_far(done: int) -> Callable[[], list]:  # the preview of the first `done` chunks, made if due
        return lambda: painter.paint_lit(np.concatenate([part.direct for part in parts[:done]]), np.concatenate(rows[:done]))

    while len(parts) < len(chunks) and not tracker.out_of_time(DIRECT_GRACE):
        # a chunk a thread at least, and as many more as take about BATCH_SECONDS at the pace so far
        taken = min(len(parts) + threads, len(chunks))
        enough = 0 if pace is None else BATCH_SECONDS / max(pace, 1e-12)
        while taken < len(chunks) and sizes[len(parts):taken + 1].sum() <= enough:
            taken += 1
        texels = int(sizes[len(parts):taken].sum())
        began = time.perf_counter()
        expected = None if pace is None else pace * texels
        share = _share_of(tracker, of_phase, lit_count / count, texels / count, began, expected)
        parts += runner(job, chunks[len(parts):taken], share, tracker.should_cancel)
        pace = (time.perf_counter() - began) / texels
        lit_count += texels
        if len(parts) < len(chunks):
            previews.show(lit_so_far(len(parts)), "Direct light")
            last_preview_costs()
    lit = count if len(parts) == len(chunks) else starts[len(parts)]  # with a time limit, the first `lit` in order
    return merged(parts, rows[:len(parts)], lit), lit


def _texel_order(count: int, shuffled: bool) -> np.ndarray:
    """The order in which `count` texels are lit: runs of SHUFFLED_BLOCK neighbouring texels (rays from
    neighbours go much the same way) in a fixed random order, or in order."""
    if not shuffled:
        return np.arange(count)
    blocks = np.random.default_rng(0).permutation(-(-count // SHUFFLED_BLOCK))
    order = (blocks[:, None] * SHUFFLED_BLOCK + np.arange(SHUFFLED_BLOCK)).reshape(-1)
    return order[order < count]


def _cut_short(painter: Painter, lit: int, light: ElementLight, settings: BakeSettings, report: BakeReport) -> Painter:
    """The painter when the time limit stopped the texels' light after the first `lit`: objects whose
    texels are all lit keep their lightmaps; the others take the elements' light at the point spacing
    (or, solved on merged elements, their texels lit so far)."""
    receivers = painter.receivers
    fine = replace(painter, receivers=receivers.select(slice(0, lit)), albedo=painter.albedo[:lit])
    surfaces = len(painter.layouts)
    complete = np.bincount(receivers.surface[:lit], minlength=surfaces) == np.bincount(receivers.surface, minlength=surfaces)
    coarse = sum(1 for s in range(surfaces) if not complete[s] and light.painter.layouts[s] is not None
                 and painter.scene.surfaces[s].lightmap)
    report.notes.append(f"the time limit passed while the texels took their direct light: {lit:,} of {len(receivers):,} "
                        f"lit; {coarse} objects keep the light at the point spacing")
    return PartPainter(fine, light.painter, complete)


def _share_of(tracker: Tracker, of_phase: float, base: float, share: float, began: float,
              expected: float | None) -> Callable[[float], None]:
    """The progress of a batch of texels that starts `base` of the way through and is `share` of them
    (the texels taking `of_phase` of the phase):
    the chunks done, or, while they run, the time spent over the `expected` seconds the batch should
    take at the pace so far (so the bar and the time left move between chunks), short of its end."""

    def tell(done: float) -> None:
        if expected:
            done = max(done, min(0.95, (time.perf_counter() - began) / expected))
        tracker.tell(of_phase * (base + done * share), "direct light")

    return tell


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
        on_iterate=on_iterate if previews.preview is not None else None,  # no one watches: no interim shots either
    )
    if not two_level and result.stop is StopReason.TIME_LIMIT_BEFORE_FIRST_BOUNCE:
        # Out of time before any bounce: the emitters still shoot once, so texels get their direct light.
        first = solve(kernel, reflectance, emission, StopRule(), interreflection=False, should_cancel=should_cancel, direct=reflected_direct)
        result = replace(first, stop=result.stop, stop_reason=result.stop_reason, converged=False, residual=result.residual)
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
    report.stopped_by_time_limit = result.stop in (StopReason.TIME_LIMIT, StopReason.TIME_LIMIT_BEFORE_FIRST_BOUNCE)
    report.emitted_power = float(transport.elements.area @ transport.elements.emission.sum(axis=1))
