"""Run a bake in a child process, so the caller's own interpreter stays free.

The engine's numpy and Embree calls hold Python's global lock for long stretches, so a bake in a
thread of Blender's process starves Blender's main thread (its UI) however the work is split. A child
process has a lock of its own. The child (child_process.py: this Python, the engine imported under
the parent's own package name, never bpy) reads the request, then "cancel", on its stdin and sends
progress, previews, then the result or the error, on its stdout. When the parent goes away its end
of stdin closes and the child exits at once; `kill` ends it at once too.
"""
from __future__ import annotations

import os
import pickle
import subprocess
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import BinaryIO

from . import child_process
from .child_process import python_executable, receive, send

PROGRESS_EVERY = 0.05  # seconds between progress messages at most (a new phase is always sent)
CANCEL_GRACE = 5.0  # seconds a cancelled child may take to stop before it is killed


class Canceller:
    """The bake's `should_cancel`: true once `cancel()` was called, or, as a testing hook, once the
    engine has asked more than `after_checks` times (-1: never) or has reported a phase, or a step
    starting with `at` ("" never). `cancelled_in` tells where it said so."""

    def __init__(self, after_checks: int = -1, at: str = "") -> None:
        self.after_checks = after_checks
        self.at = at
        self.checks = 0
        self.asked = False
        self.latest = None  # the last Progress seen
        self.cancelled_in: str | None = None

    def cancel(self) -> None:
        self.asked = True

    def saw(self, progress) -> None:
        self.latest = progress

    def __call__(self) -> bool:
        self.checks += 1
        latest = self.latest
        reached = bool(self.at) and latest is not None and (latest.phase == self.at or latest.detail.startswith(self.at))
        hooked = 0 <= self.after_checks < self.checks or reached
        if (hooked or self.asked) and self.cancelled_in is None:
            self.cancelled_in = f"{latest.phase}: {latest.detail}" if latest is not None else "checks"
        return hooked or self.asked


@dataclass
class Preview:
    """The latest preview: the lightmaps so far (bake.py's preview), the phase, and its number."""

    lightmaps: list
    phase: str
    number: int


class BakeProcess:
    """One bake in a child process. Read `progress`, `preview`, `done`, then `result` or `error`
    (`cancelled_in` tells where a cancel took effect, `preview_seconds` what the previews cost the
    child); `cancel()` asks the child to stop (it is killed if it has not within CANCEL_GRACE, or at
    once if it has not had all its inputs yet), `kill()` ends it at once. Nothing here blocks: a
    thread of this process feeds the child and reads its messages."""

    def __init__(self, scene, settings, previews: bool = False, after_checks: int = -1, at: str = "",
                 cluster: str = "") -> None:
        self.request = {"scene": scene, "settings": settings, "previews": previews,
                        "after_checks": after_checks, "at": at, "cluster": cluster}
        self.progress_listeners: list[Callable] = []  # called with each Progress, in the reading thread
        self.preview_listeners: list[Callable] = []  # called with each Preview, in the reading thread
        self.progress = None
        self.preview: Preview | None = None
        self.result = None
        self.error: BaseException | None = None
        self.cancelled_in: str | None = None
        self.preview_seconds = 0.0  # what sending the previews cost the child
        self.process: subprocess.Popen | None = None
        self._finished = threading.Event()
        self._cancel_at: float | None = None
        self._killed = False
        self._sent = False  # the child has all its inputs: a cancel can be a message
        self._lock = threading.Lock()  # one writer at a time on the child's stdin

    def start(self) -> None:
        self.process = child_process.start("bake_process", python_executable())
        threading.Thread(target=self._talk, name="radiosity-bake-pipe", daemon=True).start()

    @property
    def done(self) -> bool:
        if not self._finished.is_set() and self._cancel_at is not None and time.monotonic() > self._cancel_at:
            self.kill()
        return self._finished.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the bake has ended (for scripts and tests; never from Blender's UI)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.done:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            self._finished.wait(0.05 if left is None else min(left, 0.05))
        return True

    def cancel(self) -> None:
        with self._lock:
            if self._cancel_at is not None or self.process is None or self._finished.is_set():
                return
            self._cancel_at = time.monotonic() + CANCEL_GRACE
            if not self._sent:  # still being fed its inputs: it has done nothing worth waiting for
                self.kill()
                return
            try:
                send(self.process.stdin, "cancel")
            except (OSError, ValueError):
                pass

    def kill(self) -> None:
        """End the child now; the bake ends as cancelled unless it had already ended."""
        if self.process is not None and self.process.poll() is None:
            self._killed = True
            self.process.kill()

    def _talk(self) -> None:
        process = self.process
        try:
            send(process.stdin, self.request)
            self.request = None
            with self._lock:
                self._sent = True
            while True:
                kind, *body = receive(process.stdout)
                if self._take(kind, body):
                    break
        except EOFError:
            pass
        except BaseException as error:  # noqa: BLE001 - a broken pipe or an unreadable message: the bake failed,
            if not (self._killed or self._cancel_at is not None):  # unless it was stopped on purpose
                self.error = error
        finally:
            self._end(process)

    def _take(self, kind: str, body: list) -> bool:
        """Take one message from the child; whether it was the bake's outcome."""
        if kind == "progress":
            self.progress = body[0]
            for listener in self.progress_listeners:
                listener(body[0])
        elif kind == "preview":
            self.preview = Preview(body[0], body[1], self.preview.number + 1 if self.preview is not None else 1)
            for listener in self.preview_listeners:
                listener(self.preview)
        elif kind == "result":
            self.result, self.cancelled_in, self.preview_seconds = body
            return True
        elif kind == "error":
            self.error, self.cancelled_in, self.preview_seconds = body
            return True
        return False

    def _end(self, process: subprocess.Popen) -> None:
        """Wait for the child to exit, name why if it sent no outcome, and mark the bake done."""
        try:
            process.wait(timeout=CANCEL_GRACE)  # it exits right after its outcome
        except subprocess.TimeoutExpired:
            self.kill()
            process.wait()
        if self.result is None and self.error is None:
            self.error = self._no_outcome(process.returncode)
        for stream in (process.stdin, process.stdout):
            try:
                stream.close()
            except OSError:
                pass
        self._finished.set()

    def _no_outcome(self, code: int) -> BaseException:
        """The error of a child that ended, with exit `code`, before sending an outcome."""
        from .settings import BakeCancelled

        if self._killed or self._cancel_at is not None:
            return BakeCancelled("bake cancelled")
        if code == -9:  # SIGKILL from outside: the system's out-of-memory killer, most likely
            return MemoryError("the bake's process was killed, probably for lack of memory")
        if code < 0:
            return RuntimeError(f"the bake's process was ended by signal {-code}")
        return RuntimeError(f"the bake's process ended unexpectedly (exit code {code})")


def serve(inbox: BinaryIO, outbox: BinaryIO) -> None:
    """The child's side: bake the request, sending progress, previews and the outcome."""
    from .bake import bake
    from .cluster import ClusterError, texel_runner
    from .settings import BakeCancelled

    request = receive(inbox)
    canceller = Canceller(request["after_checks"], request["at"])
    lock = threading.Lock()
    pending = [None, 0.0, ""]  # progress not yet sent, when the last was sent, its phase
    spent = [0.0]  # seconds spent sending previews

    def post(*message) -> None:
        with lock:
            send(outbox, message)

    def flush() -> None:
        if pending[0] is not None:
            post("progress", pending[0])
            pending[0] = None

    def listen() -> None:  # the parent's messages: "cancel", or the end of its pipe
        try:
            while True:
                if receive(inbox) == "cancel":
                    canceller.cancel()
        except (EOFError, OSError):
            os._exit(1)  # the parent is gone: nobody wants the result

    def progress(report) -> None:
        canceller.saw(report)
        pending[0] = report
        now = time.monotonic()
        if report.phase != pending[2] or report.fraction >= 1.0 or now - pending[1] >= PROGRESS_EVERY:
            pending[1], pending[2] = now, report.phase
            flush()

    def preview(lightmaps, phase) -> None:
        began = time.perf_counter()
        flush()
        post("preview", lightmaps, phase)
        spent[0] += time.perf_counter() - began

    threading.Thread(target=listen, name="radiosity-bake-inbox", daemon=True).start()
    try:
        with texel_runner(request["cluster"]) as runner:  # a cluster's workers light the texels
            result = bake(request["scene"], request["settings"], progress=progress, should_cancel=canceller,
                          preview=preview if request["previews"] else None, texel_runner=runner)
        flush()
        post("result", result, canceller.cancelled_in, spent[0])
        outbox.close()
    except BaseException as error:  # noqa: BLE001 - every outcome goes to the parent
        flush()
        if not isinstance(error, (BakeCancelled, ClusterError, MemoryError)) and type(error).__name__ != "BakeInputError":
            traceback.print_exc()
        try:
            pickle.dumps(error)
        except Exception:  # noqa: BLE001 - an exception that does not pickle still reaches the parent
            error = RuntimeError(f"{type(error).__name__}: {error}")
        post("error", error, canceller.cancelled_in, spent[0])
        outbox.close()
