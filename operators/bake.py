"""Bake, Cancel and Clear operators.

The scene is read in the main thread; the pure engine then runs in a child process
(radiosity_addon/bake_process.py), so numpy and Embree never hold Blender's interpreter lock and the
UI stays responsive; a timer of the modal operator shows its progress and previews (preview.py).
The result is written to bpy in the main thread only after the engine has succeeded: an error, a
cancel or a closed file leaves the file exactly as it was. In background mode the same operator
runs the engine synchronously, in this process, in `execute`.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict

import bpy
from bpy.props import IntProperty, StringProperty

from ..radiosity_addon import bake as engine
from ..radiosity_addon.bake_process import BakeProcess, Canceller, Preview, python_executable
from ..radiosity_addon.cluster import ClusterError, texel_runner
from ..radiosity_addon.estimates import Counts, direct_rays, duration
from ..radiosity_addon.settings import BakeCancelled, BakeInputError
from . import names, preview, result_io, views
from .properties import throughput
from .scene_io import SceneRead, read_scene

log = logging.getLogger(__name__)

TICK_SECONDS = 0.1  # how often the modal operator looks at the running bake
ESTIMATING = "estimating"  # the time left before the bake can tell it
HOLD_SECONDS = 5.0  # the longest the last preview stays over the baked materials while their shaders compile


class Bakes:
    """The extension's one registry of bakes. Blender makes a new operator instance for each call, and
    the Cancel button, the panel, the file-load handler and unregister() run apart from the modal
    operator that owns a running bake: they find it here. `running`: the modal bake under way;
    `last`: the last bake asked for, finished or not (how it ended, for scripts and tests);
    `progress_listeners`: called with each engine Progress of every bake, in whichever thread
    receives it (scripts/bake_worker.py writes the headless progress from there);
    `preview_listeners`: called with each preview (the lightmaps so far, one per surface read, and
    the phase) of a bake run in this process (background mode: scripts/bake.py --preview-dir)."""

    def __init__(self) -> None:
        self.running: BakeJob | None = None
        self.last: BakeJob | None = None
        self.progress_listeners: list[Callable[[engine.Progress], None]] = []
        self.preview_listeners: list[Callable[[list, str], None]] = []


bakes = Bakes()


class BakeJob:
    """One engine run: `run` bakes in this process (background mode), `start` in a child process (the
    modal operator). Holds the inputs, the cancel, the latest progress and preview frame, the outcome."""

    def __init__(self, read: SceneRead, settings, cancel_after_checks: int = -1, cancel_at: str = "",
                 previews: bool = False, began: float | None = None, cluster: str = "") -> None:
        self.read = read
        self.settings = settings
        self.cluster = cluster  # a Dask scheduler's address (cluster.py), "" for this computer
        self.canceller = Canceller(cancel_after_checks, cancel_at)
        self.previews = previews
        self.process: BakeProcess | None = None
        self.latest: engine.Progress | None = None
        self.frame: preview.Frame | None = None  # the latest preview, ready to draw
        self._surfaces: preview.Surfaces | None = None
        self.preview_seconds = 0.0  # what making the frames cost this process
        self.result = None
        self.error: BaseException | None = None
        self.abandoned = False  # the file was closed under it: nothing is written
        self.started = time.monotonic() if began is None else began  # when the bake was asked for

    def _progress(self, progress: engine.Progress) -> None:
        self.latest = progress
        self.canceller.saw(progress)
        for listener in bakes.progress_listeners:
            listener(progress)

    def _preview(self, shown: Preview) -> None:
        """In the thread reading the bake's process: the preview made ready to draw."""
        began = time.perf_counter()
        if self._surfaces is None:
            self._surfaces = preview.Surfaces.of(self.read.scene, self.settings.store)
        self.frame = preview.make_frame(self._surfaces, shown.lightmaps, shown.phase, shown.number, self.frame)
        self.preview_seconds += time.perf_counter() - began

    def finished_frame(self) -> preview.Frame:
        """The finished lightmaps as a preview frame (the last preview may not have all the light yet)."""
        if self._surfaces is None:
            self._surfaces = preview.Surfaces.of(self.read.scene, self.settings.store)
        number = self.frame.number + 1 if self.frame is not None else 1
        return preview.make_frame(self._surfaces, self.result.lightmaps, "Finished", number, self.frame)

    def _tell_preview(self, lightmaps: list, phase: str) -> None:
        for listener in bakes.preview_listeners:
            listener(lightmaps, phase)

    @property
    def cancelled(self) -> bool:
        return self.canceller.asked

    @property
    def cancelled_in(self) -> str | None:
        return self.process.cancelled_in if self.process is not None else self.canceller.cancelled_in

    def cancel(self) -> None:
        """Stop the bake (Esc, Cancel Bake); it ends as cancelled."""
        self.canceller.cancel()
        if self.process is not None:
            self.process.cancel()

    def abandon(self) -> None:
        """The file is going away: end the bake at once and write nothing."""
        self.abandoned = True
        self.cancel()
        if self.process is not None:
            self.process.kill()

    def run(self) -> None:
        try:
            with texel_runner(self.cluster) as runner:
                self.result = engine.bake(self.read.scene, self.settings, progress=self._progress,
                                          should_cancel=self.canceller, texel_runner=runner,
                                          preview=self._tell_preview if bakes.preview_listeners else None)
        except BaseException as error:  # noqa: BLE001 - reported by _finish
            self.error = error

    def start(self) -> None:
        if python_executable() is None:  # no interpreter for a child: a thread (the UI may stutter)
            self._thread = threading.Thread(target=self.run, name="radiosity-bake", daemon=True)
            self._thread.start()
            return
        self.process = BakeProcess(self.read.scene, self.settings, previews=self.previews,
                                   after_checks=self.canceller.after_checks, at=self.canceller.at, cluster=self.cluster)
        self.process.progress_listeners.append(self._progress)
        self.process.preview_listeners.append(self._preview)
        self.process.start()
        if self.canceller.asked:
            self.process.cancel()

    @property
    def done(self) -> bool:
        if self.process is None:
            thread = getattr(self, "_thread", None)
            return (thread is None or not thread.is_alive()) and (self.result is not None or self.error is not None)
        if not self.process.done:
            return False
        self.result, self.error = self.process.result, self.process.error
        return True

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a started job ends (scripts and tests; the modal operator never waits)."""
        if self.process is None:
            self._thread.join(timeout)
            return self.done
        return self.process.wait(timeout) and self.done

    def words(self) -> tuple[str, str]:
        """The bar's text (phase and share done) and the time left, in the panel's words."""
        p = self.latest
        if p is None:
            return "Preparing 0%", ESTIMATING
        left = duration(p.left_now()) if p.seconds_left is not None else ESTIMATING
        return f"{p.phase} {100 * p.fraction:.0f}%", left

    def status(self) -> str:
        """The status bar's line: what the panel shows, with the time spent and how to cancel."""
        bar, left = self.words()
        spent = duration(time.monotonic() - self.started, about=False)
        left = "estimating the time left" if left == ESTIMATING else f"{left} left"
        return f"Radiosity: {bar}, {left} ({spent} spent)  Esc to cancel"


def _error_text(error: BaseException) -> str:
    """One line naming what is at fault."""
    if isinstance(error, (BakeInputError, ClusterError)):
        return " ".join(str(error).split())
    if isinstance(error, MemoryError):
        return "the bake ran out of memory; use a larger Spacing or a coarser Quality"
    return f"bake failed: {type(error).__name__}: {' '.join(str(error).split())}"


def _was_cancelled(job: BakeJob) -> bool:
    if isinstance(job.error, (BakeCancelled, KeyboardInterrupt)):
        return True
    return job.error is None and (job.cancelled or job.abandoned) and job.result is None


def _store_report(props, result, read: SceneRead, objects: list[dict]) -> None:
    report = result.report
    for line in read.skipped:
        if line not in report.skipped:
            report.skipped.append(line)
    for line in read.notes:
        if line not in report.notes:
            report.notes.append(line)
    props.last_elements = int(report.vpl_count)
    props.last_texels = int(report.texel_count)
    props.last_shots = int(report.shots)
    props.last_solve = report.solve_summary()
    props.last_residual = float(report.residual)
    props.last_seconds = float(report.total_seconds)
    props.last_stop_reason = str(report.stop_reason)
    props.last_effects = "\n".join(effect.describe() for effect in report.effects)
    names_without = {read.scene.surfaces[lit.surface_index].name for lit in read.lit
                     if result.lightmaps[lit.surface_index] is None}  # the engine skipped them (no area)
    for account in read.accounts:
        if account.name in names_without:
            account.status, account.reason = "excluded", "no surface area to bake"
    not_baked = set(read.skipped)  # listed apart (props.last_not_baked)
    props.last_skipped = "\n".join([line for line in report.skipped if line not in not_baked] + list(report.notes))
    props.last_not_baked = "\n".join(read.skipped)
    props.last_report_json = report.to_json(objects=objects, accounts=[asdict(a) for a in read.accounts])


def _finish(context: bpy.types.Context, job: BakeJob, operator: bpy.types.Operator) -> set[str]:
    """Main thread: report an error/cancel, or write the result."""
    props = getattr(context.scene, names.SCENE_PROPERTY)
    props.is_baking = False
    if _was_cancelled(job):
        operator.report({"WARNING"}, "Radiosity bake cancelled; nothing was changed")
        return {"CANCELLED"}
    if job.error is not None:
        if not isinstance(job.error, (BakeInputError, ClusterError, MemoryError)):
            log.exception("bake failed", exc_info=job.error)
        operator.report({"ERROR"}, _error_text(job.error))
        return {"CANCELLED"}
    try:
        objects = result_io.write_result(context.scene, job.read, job.result, save_exr=props.save_exr,
                                          store=job.settings.store)
    except (ValueError, RuntimeError) as error:
        operator.report({"ERROR"}, f"writing the bake failed: {error}")
        return {"CANCELLED"}
    _store_report(props, job.result, job.read, objects)
    _record_throughput(job)
    views.store_points(context.scene, job.result, job.read.scene)
    props.view = "BAKED"  # a new bake shows itself, whatever view was chosen before
    report = job.result.report
    operator.report({"INFO"}, f"Radiosity baked {len(objects)} objects: {report.texel_count:,} texels, "
                              f"{report.vpl_count:,} points, "
                              f"{report.solve_summary()}, residual {100 * report.residual:.2f}%, "
                              f"{report.total_seconds:.1f} s")
    return {"FINISHED"}


def _record_throughput(job: BakeJob) -> None:
    """Teach this machine's estimate how long this bake took, from the sidebar's click to the end."""
    report, scene = job.result.report, job.read.scene
    rays = direct_rays(sum(lamp.power > 0 for lamp in scene.lamps), bool(scene.sky.max() > 0), report.two_level)
    counts = Counts(report.vpl_count, report.texel_count if report.two_level else 0, report.patch_count, rays, report.emitting_faces)
    throughput().record(counts, time.monotonic() - job.started)


def _prepare(context: bpy.types.Context, operator: bpy.types.Operator, previews: bool = False) -> BakeJob | None:
    began = time.monotonic()
    props = getattr(context.scene, names.SCENE_PROPERTY)
    try:
        settings = props.to_settings(context.view_layer)
        settings.validate()
        cluster = props.cluster_address()
        read = read_scene(context, settings)
    except BakeInputError as error:
        operator.report({"ERROR"}, _error_text(error))
        return None
    except Exception as error:  # a bug reading the scene: still one line in the report
        log.exception("reading the scene failed")
        operator.report({"ERROR"}, f"reading the scene failed: {type(error).__name__}: {' '.join(str(error).split())}")
        return None
    bakes.last = BakeJob(read, settings, cancel_after_checks=operator.cancel_after_checks,
                         cancel_at=operator.cancel_at, previews=previews, began=began, cluster=cluster)
    return bakes.last


def _redraw(context: bpy.types.Context, region_type: str | None = None) -> None:
    """Redraw the 3D viewports, or only their regions of this type ("UI": the sidebar)."""
    screen = context.window.screen if context.window else None
    for area in (screen.areas if screen else []):
        if area.type != "VIEW_3D":
            continue
        if region_type is None:
            area.tag_redraw()
        for region in area.regions if region_type is not None else ():
            if region.type == region_type:
                region.tag_redraw()


def _finish_under_preview(operator: bpy.types.Operator, context: bpy.types.Context, job: BakeJob) -> set[str]:
    """The bake is done. One tick shows that the bake is being written and draws the finished
    lightmaps as the preview; the next writes the bake while that preview covers the viewport, and
    the preview stays over the baked materials until the viewport has drawn under it and then
    stopped drawing for a tick: EEVEE draws a material grey while its shader compiles and keeps
    redrawing until it is compiled (Blender 4.3 reports no job for it to wait on), at most
    HOLD_SECONDS. Then the preview goes. A finished
    bake's lightmaps are grown and clipped once more for this (about 0.04 s per 100,000 texels)."""
    if getattr(operator, "_written", None) is None:
        if not getattr(operator, "_told", False) and context.workspace is not None and not bpy.app.background:
            operator._told = True
            context.workspace.status_text_set("Radiosity: writing the bake into the file")
            if job.result is not None and job.error is None and preview.current() is not None:
                preview.show(job.finished_frame())  # what the baked materials will show, drawn the preview's way
            return {"RUNNING_MODAL"}
        outcome = _finish(context, job, operator)
        if outcome != {"FINISHED"} or preview.current() is None or bpy.app.background:
            operator._end(context)
            _redraw(context)
            return outcome
        operator._written = [outcome, time.monotonic(), preview.draws(), -1]
        _redraw(context)
        return {"RUNNING_MODAL"}
    outcome, since, at_swap, seen = operator._written
    drawn = preview.draws()
    if (drawn == at_swap or drawn != seen) and time.monotonic() - since < HOLD_SECONDS:
        operator._written[3] = drawn
        return {"RUNNING_MODAL"}
    operator._end(context)
    _redraw(context)
    return outcome


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake progressive radiosity of everything visible that renders into lightmaps shown by its materials"""

    bl_idname = names.BAKE
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    cancel_after_checks: IntProperty(
        name="Cancel After Checks", default=-1, options={"HIDDEN", "SKIP_SAVE"},
        description="Testing hook: answer 'cancel' once the engine has asked this many times (-1: never)",
    )
    cancel_at: StringProperty(
        name="Cancel At", default="", options={"HIDDEN", "SKIP_SAVE"},
        description="Testing hook: answer 'cancel' once the engine reports this phase, or a step starting with this",
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and bakes.running is None

    def execute(self, context: bpy.types.Context) -> set[str]:
        job = _prepare(context, self)
        if job is None:
            return {"CANCELLED"}
        job.run()
        return _finish(context, job, self)

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        job = _prepare(context, self, previews=True)
        if job is None:
            return {"CANCELLED"}
        getattr(context.scene, names.SCENE_PROPERTY).is_baking = True
        self._job = job
        self._shown = 0  # the preview frame on screen
        bakes.running = job
        job.start()
        preview.prepare(context.scene)  # the viewports' colour tables, while the engine starts
        self._timer = context.window_manager.event_timer_add(TICK_SECONDS, window=context.window)
        context.window_manager.modal_handler_add(self)
        context.workspace.status_text_set(job.status())
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        job: BakeJob = self._job
        if job.abandoned:  # the file was closed (load_pre): nothing of this bake is written
            self._end(context)
            return {"CANCELLED"}
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.done:
            preview.prepare(context.scene)  # a viewport's shading or the colour management may have changed
            frame = job.frame
            if frame is not None and frame.number != self._shown:
                self._shown = frame.number
                preview.show(frame)  # redraws the viewports
            context.workspace.status_text_set(job.status())
            _redraw(context, "UI")  # the bar: the viewport itself redraws only for a new preview
            return {"RUNNING_MODAL"}
        return _finish_under_preview(self, context, job)

    def cancel(self, context: bpy.types.Context) -> None:
        """Blender ends the operator (its window closed, Blender quits): stop the bake, write nothing."""
        self._job.abandon()
        self._end(context)

    def _end(self, context: bpy.types.Context) -> None:
        props = getattr(context.scene, names.SCENE_PROPERTY, None) if context.scene is not None else None
        if props is not None:
            props.is_baking = False
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        if bakes.running is self._job:
            bakes.running = None
        preview.clear()


class RADIOSITY_OT_cancel(bpy.types.Operator):
    """Stop the running radiosity bake; the file stays as it was"""

    bl_idname = names.CANCEL
    bl_label = "Cancel Bake"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return bakes.running is not None

    def execute(self, context: bpy.types.Context) -> set[str]:
        if bakes.running is not None:
            bakes.running.cancel()
        return {"FINISHED"}


class RADIOSITY_OT_clear(bpy.types.Operator):
    """Remove the baked lightmap and everything the bake added to objects and materials"""

    bl_idname = names.CLEAR
    bl_label = "Clear Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return bakes.running is None

    def execute(self, context: bpy.types.Context) -> set[str]:
        touched = result_io.clear(context.scene)
        props = getattr(context.scene, names.SCENE_PROPERTY)
        for name in ("last_elements", "last_texels", "last_shots", "last_solve", "last_residual", "last_seconds", "last_stop_reason",
                     "last_effects", "last_skipped", "last_not_baked", "last_report_json", "view"):
            props.property_unset(name)
        views.store_points(context.scene, None)
        self.report({"INFO"}, f"Radiosity cleared ({touched} items)")
        return {"FINISHED"}


def last_report(scene: bpy.types.Scene) -> dict:
    """The last bake's report as a dict (BakeReport fields plus `objects`), {} before any bake."""
    text = getattr(scene, names.SCENE_PROPERTY).last_report_json
    return json.loads(text) if text else {}


@bpy.app.handlers.persistent
def _abandon_on_load(*_args) -> None:
    """Another file is being opened (or a new one made): the running bake belongs to the old one."""
    job = bakes.running
    if job is not None:
        job.abandon()
        bakes.running = None
    preview.clear()


classes = (RADIOSITY_OT_bake, RADIOSITY_OT_cancel, RADIOSITY_OT_clear)


def register() -> None:
    bpy.app.handlers.load_pre.append(_abandon_on_load)
    preview.register()


def unregister() -> None:
    if _abandon_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_abandon_on_load)
    if bakes.running is not None:
        bakes.running.abandon()
        bakes.running = None
    preview.unregister()
