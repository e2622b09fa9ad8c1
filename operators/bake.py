"""Bake, Cancel and Clear operators.

The scene is read in the main thread, the pure engine runs in a worker thread (modal operator, a timer
polls its progress), and the result is written to bpy in the main thread only after the engine has
succeeded: an error or a cancel leaves the file exactly as it was. In background mode the same
operator runs synchronously in `execute`.
"""
from __future__ import annotations

import json
import logging
import threading
import time

import bpy
from bpy.props import IntProperty

from ..radiosity_addon import bake as engine
from ..radiosity_addon.settings import BakeCancelled, BakeInputError
from . import names, result_io, views
from .scene_io import SceneRead, read_scene

log = logging.getLogger(__name__)


class BakeJob:
    """One engine run: the inputs, a cancel flag the engine polls, and the latest progress."""

    current: "BakeJob | None" = None  # the running modal bake, for the Cancel button
    last: "BakeJob | None" = None  # the latest job, finished or not (tests read how it ended)

    def __init__(self, read: SceneRead, settings, cancel_after_checks: int = -1) -> None:
        self.read = read
        self.settings = settings
        self.cancel_after_checks = cancel_after_checks
        self.checks = 0
        self.cancelled = False
        self.cancelled_in: str | None = None  # the phase the testing hook cancelled in
        BakeJob.last = self
        self.latest: engine.Progress | None = None
        self.result = None
        self.error: BaseException | None = None
        self.started = time.monotonic()
        self.thread: threading.Thread | None = None

    def _progress(self, progress: engine.Progress) -> None:
        self.latest = progress

    def _should_cancel(self) -> bool:
        self.checks += 1
        if 0 <= self.cancel_after_checks < self.checks and not self.cancelled:
            self.cancelled = True
            self.cancelled_in = self.latest.phase if self.latest is not None else "checks"
        return self.cancelled

    def run(self) -> None:
        try:
            self.result = engine.bake(self.read.scene, self.settings, progress=self._progress,
                                      should_cancel=self._should_cancel)
        except BaseException as error:  # reported in the main thread
            self.error = error

    def start(self) -> None:
        self.thread = threading.Thread(target=self.run, name="radiosity-bake", daemon=True)
        self.thread.start()

    @property
    def done(self) -> bool:
        return self.thread is not None and not self.thread.is_alive()

    def status(self) -> str:
        elapsed = time.monotonic() - self.started
        if self.latest is None:
            return f"Radiosity: preparing ({elapsed:.0f} s)  Esc to cancel"
        p = self.latest
        if p.done is not None:
            return f"Radiosity: {p.phase} {100 * p.done:.0f}% ({elapsed:.0f} s)  Esc to cancel"
        return (f"Radiosity: {p.phase}, {p.shots} shots, residual {100 * p.residual:.2f}% "
                f"({elapsed:.0f} s)  Esc to cancel")


def _error_text(error: BaseException) -> str:
    if isinstance(error, BakeInputError):
        return str(error)
    return f"bake failed: {type(error).__name__}: {error}"


def _store_report(props, result, read: SceneRead, objects: list[dict]) -> None:
    report = result.report
    for line in read.skipped:
        if line not in report.skipped:
            report.skipped.append(line)
    for line in read.notes:
        if line not in report.notes:
            report.notes.append(line)
    props.last_vpls = int(report.vpl_count)
    props.last_shots = int(report.shots)
    props.last_solve = report.solve_summary()
    props.last_residual = float(report.residual)
    props.last_seconds = float(report.total_seconds)
    props.last_stop_reason = str(report.stop_reason)
    props.last_effects = "\n".join(effect.describe() for effect in report.effects)
    props.last_skipped = "\n".join(list(report.skipped) + list(report.notes))
    props.last_report_json = report.to_json(objects=objects)


def _finish(context: bpy.types.Context, job: BakeJob, operator: bpy.types.Operator) -> set[str]:
    """Main thread: report an error/cancel, or write the result."""
    props = getattr(context.scene, names.SCENE_PROPERTY)
    props.is_baking = False
    props.progress_text = ""
    if isinstance(job.error, BakeCancelled) or (job.error is None and job.cancelled and job.result is None):
        operator.report({"WARNING"}, "Radiosity bake cancelled; nothing was changed")
        return {"CANCELLED"}
    if job.error is not None:
        if not isinstance(job.error, BakeInputError):
            log.exception("bake failed", exc_info=job.error)
        operator.report({"ERROR"}, _error_text(job.error))
        return {"CANCELLED"}
    try:
        objects = result_io.write_result(context.scene, job.read, job.result, save_exr=props.save_exr)
    except (ValueError, RuntimeError) as error:
        operator.report({"ERROR"}, f"writing the bake failed: {error}")
        return {"CANCELLED"}
    _store_report(props, job.result, job.read, objects)
    views.store_points(context.scene, job.result, job.read.scene)
    props.view = "BAKED"  # a new bake shows itself, whatever view was chosen before
    report = job.result.report
    operator.report({"INFO"}, f"Radiosity baked {len(objects)} objects: {report.vpl_count} points, "
                              f"{report.solve_summary()}, residual {100 * report.residual:.2f}%, "
                              f"{report.total_seconds:.1f} s")
    return {"FINISHED"}


def _prepare(context: bpy.types.Context, operator: bpy.types.Operator) -> BakeJob | None:
    props = getattr(context.scene, names.SCENE_PROPERTY)
    settings = props.to_settings(context.view_layer)
    try:
        settings.validate()
        read = read_scene(context)
    except BakeInputError as error:
        operator.report({"ERROR"}, str(error))
        return None
    return BakeJob(read, settings, cancel_after_checks=operator.cancel_after_checks)


def _redraw(context: bpy.types.Context) -> None:
    screen = context.window.screen if context.window else None
    for area in (screen.areas if screen else []):
        if area.type == "VIEW_3D":
            area.tag_redraw()


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake progressive radiosity of the visible meshes into their materials"""

    bl_idname = names.BAKE
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    cancel_after_checks: IntProperty(
        name="Cancel After Checks", default=-1, options={"HIDDEN", "SKIP_SAVE"},
        description="Testing hook: answer 'cancel' once the engine has asked this many times (-1: never)",
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and BakeJob.current is None

    def execute(self, context: bpy.types.Context) -> set[str]:
        job = _prepare(context, self)
        if job is None:
            return {"CANCELLED"}
        job.run()
        return _finish(context, job, self)

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        job = _prepare(context, self)
        if job is None:
            return {"CANCELLED"}
        props = getattr(context.scene, names.SCENE_PROPERTY)
        props.is_baking = True
        props.progress = 0.0
        self._job = job
        BakeJob.current = job
        job.start()
        self._timer = context.window_manager.event_timer_add(0.2, window=context.window)
        context.window_manager.modal_handler_add(self)
        context.workspace.status_text_set(job.status())
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        job: BakeJob = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancelled = True
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        props = getattr(context.scene, names.SCENE_PROPERTY)
        if not job.done:
            text = job.status()
            props.progress_text = text.replace("  Esc to cancel", "")
            if job.latest is not None:
                threshold = job.settings.threshold or 0.004
                residual = max(job.latest.residual, 1e-12)
                # progress on a log scale from residual 1 down to the threshold
                import math

                props.progress = min(1.0, max(0.0, math.log(residual) / math.log(threshold)))
            context.workspace.status_text_set(text)
            _redraw(context)
            return {"RUNNING_MODAL"}
        context.window_manager.event_timer_remove(self._timer)
        context.workspace.status_text_set(None)
        BakeJob.current = None
        outcome = _finish(context, job, self)
        _redraw(context)
        return outcome


class RADIOSITY_OT_cancel(bpy.types.Operator):
    """Stop the running radiosity bake; the file stays as it was"""

    bl_idname = names.CANCEL
    bl_label = "Cancel Bake"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return BakeJob.current is not None

    def execute(self, context: bpy.types.Context) -> set[str]:
        if BakeJob.current is not None:
            BakeJob.current.cancelled = True
        return {"FINISHED"}


class RADIOSITY_OT_clear(bpy.types.Operator):
    """Remove the baked lightmap, its UV layers and nodes, restoring the original materials"""

    bl_idname = names.CLEAR
    bl_label = "Clear Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return BakeJob.current is None

    def execute(self, context: bpy.types.Context) -> set[str]:
        touched = result_io.clear(context.scene)
        props = getattr(context.scene, names.SCENE_PROPERTY)
        for name in ("last_vpls", "last_shots", "last_solve", "last_residual", "last_seconds", "last_stop_reason",
                     "last_effects", "last_skipped", "last_report_json", "view"):
            props.property_unset(name)
        views.store_points(context.scene, None)
        self.report({"INFO"}, f"Radiosity cleared ({touched} items)")
        return {"FINISHED"}


def last_report(scene: bpy.types.Scene) -> dict:
    """The last bake's report as a dict (BakeReport fields plus `objects`), {} before any bake."""
    text = getattr(scene, names.SCENE_PROPERTY).last_report_json
    return json.loads(text) if text else {}


classes = (RADIOSITY_OT_bake, RADIOSITY_OT_cancel, RADIOSITY_OT_clear)
