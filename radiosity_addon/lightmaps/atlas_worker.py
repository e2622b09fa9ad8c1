"""xatlas in a child process, under a deadline.

xatlas (0.0.11, the latest on PyPI) can hang when an atlas is destroyed: `~TaskScheduler` sets each
worker thread's wake-up flag and notifies it without holding the worker's mutex, so a worker that has
just found the flag unset and not yet begun to wait misses the notice (a lost wake-up), and the join
that follows never returns. Every atlas made and destroyed risks it.

So the engine never makes an atlas in its own process. A child process (child_process.py) makes
them, sends back each one's UVs, and never destroys one: it keeps them until it is killed, and is
replaced after `ATLASES_PER_CHILD` atlases (each holds its idle threads). Each atlas must come back
within a time bounded by its size (`deadline`); one that does not, or whose child dies, is tried
again once in a fresh child, and then the bake fails with one line naming the object
(`AtlasFailed`). Where no Python interpreter can run a child (some Linux distributions' Blender
builds), atlases are made in this process, as before.
"""
from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np

from .. import child_process
from ..settings import BakeInputError

# A request's deadline: a fixed allowance (the child's start, importing numpy and xatlas, on a busy
# machine) plus a time per triangle far above xatlas's own (it charts and packs about 20,000
# triangles a second here; a single large curved chart can take a hundred times longer).
DEADLINE_SECONDS = 120.0
DEADLINE_PER_TRIANGLE = 0.01
# How many atlases one child may hold before it is replaced: each keeps its scheduler's threads (one
# per CPU but one), so this many threads in all, at most.
THREADS_PER_CHILD = 256


class AtlasFailed(BakeInputError):
    """xatlas did not make an object's atlas in time, twice (or its process died, twice)."""


@dataclass
class AtlasMesh:
    """One mesh of an atlas: (V, 3) float32 positions in texels and (F, 3) uint32 triangles."""

    positions: np.ndarray
    faces: np.ndarray


@dataclass
class AtlasRequest:
    """One xatlas atlas of `meshes`, packed at one texel per unit with `padding` texels between
    charts (bilinear: a half-texel border round each chart). `hang` is a testing hook: the child
    never answers."""

    meshes: list[AtlasMesh]
    padding: int
    hang: bool = False

    @property
    def triangles(self) -> int:
        return sum(len(mesh.faces) for mesh in self.meshes)


@dataclass
class AtlasOutput:
    """The atlas's size and, per mesh of the request, its triangles' corner UVs (F, 3, 2) in [0, 1]
    and (F,) the chart each lies in, in the order of the request's triangles."""

    width: int
    height: int
    corner_uv: list[np.ndarray] = field(default_factory=list)
    chart: list[np.ndarray] = field(default_factory=list)


def make_atlas(request: AtlasRequest) -> tuple[AtlasOutput, object]:
    """Run xatlas on the request; returns the output and the atlas itself, which the caller must keep
    (its destruction is what may hang)."""
    import xatlas

    atlas = xatlas.Atlas()
    for mesh in request.meshes:
        atlas.add_mesh(mesh.positions, mesh.faces)
    pack_options = xatlas.PackOptions()
    pack_options.texels_per_unit = 1.0
    pack_options.padding = int(request.padding)
    pack_options.bilinear = True
    atlas.generate(xatlas.ChartOptions(), pack_options)
    output = AtlasOutput(int(atlas.width), int(atlas.height))
    for number in range(len(request.meshes)):
        _, indices, uvs = atlas.get_mesh(number)
        _, vertex_chart = atlas.get_mesh_vertex_assignment(number)
        output.corner_uv.append(uvs.astype(np.float64)[indices])
        output.chart.append(vertex_chart.astype(np.int64)[indices[:, 0]])
    return output, atlas


def serve(inbox: BinaryIO, outbox: BinaryIO) -> None:
    """The child's side: answer each request with ("atlas", output) or ("error", exception), keeping
    every atlas made, until the parent closes the pipe or kills this process."""
    kept = []
    while True:
        try:
            request = child_process.receive(inbox)
        except (EOFError, OSError):
            os._exit(0)  # no atlas is destroyed: the process ends without running its destructors
        if request.hang:
            threading.Event().wait()
        try:
            output, atlas = make_atlas(request)
            kept.append(atlas)
            child_process.send(outbox, ("atlas", output))
        except Exception as error:  # noqa: BLE001 - every failure goes to the parent, which names the object
            child_process.send(outbox, ("error", RuntimeError(f"{type(error).__name__}: {error}")))


def seconds_allowed(triangles: int) -> float:
    """Seconds an atlas of this many triangles may take before it counts as hung."""
    return DEADLINE_SECONDS + DEADLINE_PER_TRIANGLE * triangles


class AtlasWorker:
    """Makes atlases in a child process; one per bake (a context manager: `close` ends the child).

    `hangs` (testing): the first this many requests are sent with `hang` set; `deadline` maps a
    request's triangle count to its seconds (`seconds_allowed`). The environment's
    RADIOSITY_ATLAS_HANGS and RADIOSITY_ATLAS_DEADLINE (seconds, whatever the size) set both where
    they are not given: test hooks that reach a bake in any process."""

    def __init__(self, hangs: int | None = None, deadline: Callable[[int], float] | None = None) -> None:
        self.hangs = int(os.environ.get("RADIOSITY_ATLAS_HANGS", "0")) if hangs is None else hangs
        fixed = os.environ.get("RADIOSITY_ATLAS_DEADLINE")
        if deadline is None and fixed:
            def deadline(_triangles: int) -> float:
                return float(fixed)
        self.deadline = deadline or seconds_allowed
        self.python = child_process.python_executable()
        self.retries = 0  # requests tried again in a fresh child (for the report and the tests)
        self._process = None
        self._answers: queue.Queue = queue.Queue()
        self._held = 0  # atlases the current child holds
        self._local: list = []  # atlases made in this process, where no child can run

    def __enter__(self) -> AtlasWorker:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def close(self) -> None:
        """End the child (killed: it has nothing left to say, and must not destroy its atlases)."""
        process, self._process = self._process, None
        if process is not None:
            _end(process)

    def make(self, request: AtlasRequest, name: str) -> AtlasOutput:
        """The atlas of `request` for object `name`; AtlasFailed if two children in a row do not make it."""
        if self.python is None:
            output, atlas = make_atlas(request)
            self._local.append(atlas)
            return output
        seconds = self.deadline(request.triangles)
        failure = ""
        for attempt in range(2):
            if attempt:
                self.retries += 1
            hang = self.hangs > 0
            self.hangs -= int(hang)
            answer = self._ask(AtlasRequest(request.meshes, request.padding, hang), seconds)
            if answer is None:
                failure = f"did not finish within {seconds:.0f} s"
                continue
            kind, body = answer
            if kind == "atlas":
                return body
            if kind == "error":
                raise AtlasFailed(f"object '{name}': xatlas could not make its lightmap UVs ({body})")
            failure = "ended its process unexpectedly"
        raise AtlasFailed(f"object '{name}': making its lightmap UVs (xatlas, {request.triangles:,} triangles) "
                          f"{failure}, twice; simplify or clean up the mesh (merge by distance, remove degenerate faces)")

    def _ask(self, request: AtlasRequest, seconds: float) -> tuple[str, object] | None:
        """Send one request to a live child and wait for its answer: ("atlas" | "error", body), ("died",
        None), or None past `seconds` (the child is then ended)."""
        threads = max(1, (os.cpu_count() or 2) - 1)
        if self._process is not None and (self._held + 1) * threads > THREADS_PER_CHILD:
            self.close()
        if self._process is None:
            self._process = child_process.start("lightmaps.atlas_worker", self.python)
            self._held = 0
            self._answers = queue.Queue()
            threading.Thread(target=_read, args=(self._process.stdout, self._answers), name="radiosity-atlas-pipe",
                             daemon=True).start()
        try:
            child_process.send(self._process.stdin, request)
            answer = self._answers.get(timeout=seconds)
        except (OSError, ValueError):
            answer = ("died", None)
        except queue.Empty:
            answer = None
        if answer is None or answer[0] == "died":
            self.close()
        else:
            self._held += 1
        return answer


def _read(stream: BinaryIO, answers: queue.Queue) -> None:
    """The child's answers, in order, then ("died", None) when its pipe closes."""
    try:
        while True:
            answers.put(child_process.receive(stream))
    except (EOFError, OSError, ValueError):
        answers.put(("died", None))


def _end(process) -> None:
    process.kill()
    try:
        process.wait(timeout=10)
    except Exception:  # noqa: BLE001 - a child that will not be reaped is left to the system
        pass
    for stream in (process.stdin, process.stdout):
        try:
            stream.close()
        except OSError:
            pass
