"""Lighting the texels on a Dask cluster (the `distributed` package, imported here only when a bake
asks for a cluster).

The separable part of a bake is the texels' light (texel_light.light_texels: direct light and the
stencils onto the solve's elements, chunk by chunk). A cluster's runner ships the scene's TexelJob
once to every worker (scattered with broadcast, kept there for the bake) and each chunk of receivers
as a task that refers to it; the results come back as the tasks end. The scheduler reschedules the
tasks of a worker that dies, so the result is whole or the bake fails; a cancel cancels the tasks.

Workers run the engine's code as this process has it: its modules are uploaded to every worker
(and every worker that joins later) as a zip, under this process's own package name, so the
engine's dataclasses unpickle there unchanged. A worker needs only Python of the same minor version
with numpy, embreex and xatlas (checked on every worker before the bake starts).
"""
from __future__ import annotations

import hashlib
import importlib
import io
import os
import re
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress

from .settings import BakeCancelled

CONNECT_SECONDS = 5.0  # how long to try to reach the scheduler
WORKERS_SECONDS = 30.0  # how long to wait for a first worker (a local cluster's start included)
POLL_SECONDS = 0.1  # how often the bake looks at its tasks and its cancel
SHIP_ATTEMPTS = 3  # tries at scattering the job while workers go away
MAX_LOCAL_WORKERS = 64
WORKER_NEEDS = ("numpy", "embreex", "xatlas")
INSTALL_HINT = "pip install -r requirements-cluster.txt"
ENGINE_PLUGIN = "radiosity-engine"  # the name the engine's upload is registered under (a new bake's replaces it)
_ADDRESS = re.compile(r"^(?:(tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.-]*):([0-9]{1,5})$")
_LOCAL = re.compile(r"^local:([0-9]+)$")


class ClusterError(RuntimeError):
    """The cluster cannot do the bake's work (unreachable, no workers, a worker without what the
    engine needs, a task that failed); the message is one line."""


def _one_line(error: BaseException) -> str:
    return f"{type(error).__name__}: {' '.join(str(error).split())}"


def check_address(text: str) -> str:
    """The address as Dask takes it, or ValueError saying what is wrong (nothing is imported or
    reached): `tcp://HOST:PORT` (or tls://, or HOST:PORT), or `local:N` for N worker processes on
    this computer."""
    address = text.strip()
    local = _LOCAL.match(address)
    if local:
        count = int(local.group(1))
        if not 1 <= count <= MAX_LOCAL_WORKERS:
            raise ValueError(f"local:N needs 1 to {MAX_LOCAL_WORKERS} workers, got {address!r}")
        return address
    match = _ADDRESS.match(address)
    if not match or not 0 < int(match.group(3)) < 65536:
        raise ValueError(f"expected a Dask scheduler address tcp://HOST:PORT or local:N, got {text!r}")
    return address if match.group(1) else f"tcp://{address}"


def dask_missing() -> str | None:
    """Why a cluster cannot be used here (Dask is not installed), or None."""
    if importlib.util.find_spec("distributed") is None:
        return f"a cluster needs Dask, which is not installed: {INSTALL_HINT}"
    return None


def environment() -> dict:
    """Run on each worker: its Python version and what it lacks of WORKER_NEEDS."""
    missing = []
    for name in WORKER_NEEDS:
        try:
            importlib.import_module(name)
        except Exception as error:  # noqa: BLE001 - any failure to import is a lack
            missing.append(f"{name} ({type(error).__name__}: {error})" if str(error) else name)
    return {"python": "{}.{}".format(*sys.version_info[:2]), "missing": missing}


def _engine_zip(package: str) -> tuple[str, bytes]:
    """The engine's modules as a zip for the workers, with a boot module that makes them importable
    under `package` (this process's name for them), and the zip's name (from its content)."""
    folder = os.path.dirname(os.path.abspath(__file__))
    sources = {}
    for parent, folders, names in os.walk(folder):
        folders[:] = sorted(name for name in folders if name != "__pycache__")
        for name in sorted(names):
            if name.endswith(".py"):
                path = os.path.join(parent, name)
                sources[os.path.relpath(path, folder).replace(os.sep, "/")] = open(path, "rb").read()
    digest = hashlib.sha1(package.encode() + b"".join(n.encode() + s for n, s in sources.items())).hexdigest()[:12]
    boot = BOOT.format(package=package, tag=digest)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, source in sources.items():
            archive.writestr(f"radiosity_engine/{name}", source)
        archive.writestr(f"radiosity_boot_{digest}.py", boot)
    return f"radiosity_engine_{digest}.zip", buffer.getvalue()


# Run on each worker when the zip is loaded (distributed's UploadFile): the engine's package under
# the client's name, its parent packages stood in for (their own __init__ is not the engine's). A
# process that has the engine already keeps it, unless an older upload put it there.
BOOT = '''"""Makes the radiosity engine in this zip importable as {package!r}."""
import importlib, importlib.machinery, os, sys, types

_zip = os.path.dirname(os.path.abspath(__file__))
_package = {package!r}
_tag = {tag!r}
_have = sys.modules.get(_package)
_keep = _have is not None and getattr(_have, "__radiosity_upload__", _tag) == _tag  # its own engine, or this one
if not _keep:
    for _name in [n for n in sys.modules if n == _package or n.startswith(_package + ".")]:
        del sys.modules[_name]  # an older upload's engine
_parts = [] if _keep else _package.split(".")
for _depth in range(1, len(_parts) + 1):
    _name = ".".join(_parts[:_depth])
    if _depth < len(_parts) and _name in sys.modules:
        continue
    _module = types.ModuleType(_name)
    _module.__path__ = [os.path.join(_zip, "radiosity_engine")] if _depth == len(_parts) else []
    _module.__spec__ = importlib.machinery.ModuleSpec(_name, None, is_package=True)
    _module.__spec__.submodule_search_locations = _module.__path__
    _module.__radiosity_upload__ = _tag
    sys.modules[_name] = _module
    if _depth > 1:
        setattr(sys.modules[".".join(_parts[:_depth - 1])], _parts[_depth - 1], _module)
importlib.invalidate_caches()
'''


class DaskTexelRunner:
    """A texel_light.TexelRunner on a Dask client's workers. `placement` holds, after a run, the
    worker each chunk's result came from (for the cluster benchmark)."""

    def __init__(self, client, address: str) -> None:
        self.client = client
        self.address = address
        self.placement: list[str] = []

    def __call__(self, job, chunks: list, progress: Callable[[float], None],
                 should_cancel: Callable[[], bool] | None) -> list:
        from concurrent.futures import CancelledError

        from distributed import as_completed

        from .lightmaps.texel_light import light_texels

        client = self.client
        shipped = self._ship(job)
        futures = [client.submit(light_texels, shipped, chunk, key=f"radiosity-texels-{job.token}-{k}")
                   for k, chunk in enumerate(chunks)]
        index = {future.key: k for k, future in enumerate(futures)}
        parts: dict[int, object] = {}
        placement: dict[int, str] = {}
        try:
            pending = as_completed(futures)
            while not pending.is_empty():
                if should_cancel is not None and should_cancel():
                    raise BakeCancelled("bake cancelled")
                if not pending.has_ready():
                    time.sleep(POLL_SECONDS)
                    continue
                batch = pending.next_batch(block=False)
                who = client.who_has(batch)
                for future in batch:
                    k = index[future.key]
                    parts[k] = self._result(future, len(chunks[k]))
                    placement[k] = next(iter(who.get(future.key, ())), "")
                    future.release()  # the result is here: a worker lost later need not redo it
                progress(len(parts) / max(len(chunks), 1))
        except (OSError, CancelledError):  # distributed's CommClosedError, FuturesCancelledError (a list of every task)
            # The client learns of a lost scheduler a moment after its calls fail: ask the scheduler's port too.
            if client.status == "running" and _still_there(self.address):
                raise
            raise ClusterError(f"lost the connection to the Dask scheduler at {self.address} during the bake") from None
        finally:
            with suppress(Exception):  # a cancel or a failure stops the rest (nothing to stop without a scheduler)
                client.cancel(futures + [shipped], force=True)
                # The cancel is a call of its own and can pass submits still queued on the client's
                # stream; the scheduler skips keys it has not heard of. Releases go down that stream
                # after the submits, so the scheduler forgets every task, however busy.
                for future in futures:
                    future.release()
        self.placement = [placement[k] for k in range(len(chunks))]
        return [parts[k] for k in range(len(chunks))]

    def _ship(self, job):
        """The job, scattered to every worker (a worker lost meanwhile: again, to those left)."""
        for attempt in range(SHIP_ATTEMPTS):
            try:
                return self.client.scatter(job, broadcast=True, hash=False)
            except OSError as error:  # distributed's CommClosedError: a worker went away
                if attempt == SHIP_ATTEMPTS - 1:
                    raise ClusterError(f"cannot send the scene to the workers of the cluster at {self.address}: "
                                       f"{_one_line(error)}") from None
                time.sleep(1.0)

    def _result(self, future, count: int):
        from concurrent.futures import CancelledError

        try:
            light = future.result()
        except CancelledError:  # distributed's FutureCancelledError: the scheduler dropped the task
            raise ClusterError(f"the cluster at {self.address} dropped the bake's tasks (its scheduler went away?)") from None
        except Exception as error:  # noqa: BLE001 - a task's failure, as one line
            from distributed import KilledWorker

            if isinstance(error, KilledWorker):
                raise ClusterError(f"the workers of the cluster at {self.address} kept dying while lighting texels "
                                   "(each one running that task was lost)") from None
            raise ClusterError(f"a worker of the cluster at {self.address} failed lighting texels: "
                               f"{_one_line(error)}") from None
        if len(light.direct) != count:
            raise ClusterError(f"a worker of the cluster at {self.address} returned {len(light.direct)} texels of {count}")
        return light


def _check_workers(client, address: str) -> None:
    """Refuse a cluster with no worker, or one whose workers lack what the engine needs."""
    try:
        client.wait_for_workers(1, timeout=WORKERS_SECONDS)
    except (TimeoutError, OSError):
        raise ClusterError(f"the Dask scheduler at {address} has no workers (none joined within {WORKERS_SECONDS:g} s)") from None
    try:
        found = client.run(environment)
    except Exception as error:  # noqa: BLE001 - the engine's code did not load on some worker
        raise ClusterError(f"a worker of the cluster at {address} cannot load the engine: "
                           f"{_one_line(error)}") from None
    python = "{}.{}".format(*sys.version_info[:2])
    for worker, seen in sorted(found.items()):
        if seen["missing"]:
            raise ClusterError(f"Dask worker {worker} lacks {', '.join(seen['missing'])}: "
                               f"install requirements-engine.txt there")
        if seen["python"] != python:
            raise ClusterError(f"Dask worker {worker} runs Python {seen['python']}, this bake Python {python}: "
                               "workers need the same Python")


def _ship_engine(client, scheduler: bool) -> None:
    """Upload the engine to the workers, and to the scheduler unless it is this process (a local cluster's)."""
    from distributed.diagnostics.plugin import SchedulerUploadFile, UploadFile

    name, data = _engine_zip(__package__ or "radiosity_addon")
    with tempfile.TemporaryDirectory(prefix="radiosity_cluster_") as folder:
        path = os.path.join(folder, name)
        with open(path, "wb") as handle:
            handle.write(data)
        if scheduler:  # it unpickles the tasks too (it needs the engine's classes, not its work)
            client.register_plugin(SchedulerUploadFile(path), name=ENGINE_PLUGIN)
        client.register_plugin(UploadFile(path), name=ENGINE_PLUGIN)


@contextmanager
def texel_runner(address: str | None) -> Iterator[DaskTexelRunner | None]:
    """The runner for a bake on the cluster at `address` (check_address's forms), connected and its
    workers checked, closed (a local cluster stopped) on leaving; None without an address (nothing
    is imported). Raises ClusterError with one line when the cluster cannot be used."""
    if not address:
        yield None
        return
    try:
        address = check_address(address)
    except ValueError as error:
        raise ClusterError(str(error)) from None
    missing = dask_missing()
    if missing:
        raise ClusterError(missing)
    import logging

    from distributed import Client, LocalCluster

    # Their messages about a lost worker or a closed connection: the bake's outcome says what matters, in one line.
    for name in [n for n in logging.root.manager.loggerDict if n.split(".")[0] in ("distributed", "tornado", "asyncio")]:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    local = None
    try:
        if address.startswith("local:"):
            local = LocalCluster(n_workers=int(address.split(":")[1]), threads_per_worker=1, processes=True,
                                 dashboard_address=None)
            client = Client(local, timeout=CONNECT_SECONDS)
        else:
            client = Client(address, timeout=CONNECT_SECONDS)
    except (OSError, TimeoutError) as error:
        if local is not None:
            local.close()
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {_one_line(error)}") from None
    try:
        _ship_engine(client, scheduler=local is None)
        _check_workers(client, address)
        yield DaskTexelRunner(client, address)
    finally:
        client.close()
        if local is not None:
            local.close()


def _still_there(address: str, seconds: float = 2.0) -> bool:
    """Whether a scheduler's address (tcp://host:port) still accepts connections over `seconds`: a
    process killed a moment ago may take a few milliseconds more to close its port."""
    import socket

    host, _, port = address.rpartition("://")[2].rpartition(":")
    deadline = time.monotonic() + seconds
    while True:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                pass
        except (OSError, ValueError):
            return False
        if time.monotonic() >= deadline:
            return True
        time.sleep(0.1)
