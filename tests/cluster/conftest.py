"""A Dask scheduler and workers as subprocesses (`dask scheduler`, `dask worker ADDRESS`), stopped by
their PIDs when the test ends, whatever its outcome. They run from a folder of their own without
the repository on their path: the engine reaches them the way it reaches any cluster."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

DASK = str(Path(sys.executable).with_name("dask"))
START_SECONDS = 60  # how long the scheduler and workers may take to start on a loaded machine


class LocalDask:
    """A scheduler and its workers, each a process of this test; `address`, `workers` (address -> Popen)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.processes: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}
        self.env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        info = folder / "scheduler.json"
        self._spawn("scheduler", [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                  "--scheduler-file", str(info)])
        deadline = time.monotonic() + START_SECONDS
        while not info.exists() or not info.read_text().strip():
            assert time.monotonic() < deadline, "the Dask scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.1)  # the file is written whole
        self.address = json.loads(info.read_text())["address"]

    def _spawn(self, name: str, command: list[str], env: dict | None = None) -> subprocess.Popen:
        log = open(self.folder / f"{name}.log", "wb")
        process = subprocess.Popen(command, cwd=self.folder, env=env or self.env, stdout=log, stderr=subprocess.STDOUT)
        self.processes.append(process)
        return process

    def add_workers(self, count: int, env: dict | None = None) -> list[str]:
        """Start `count` workers of one thread each, wait until they have joined; their addresses."""
        from distributed import Client

        before = set(self.workers)
        started = [self._spawn(f"worker{len(self.processes)}",
                               [DASK, "worker", self.address, "--nworkers", "1", "--nthreads", "1", "--no-nanny",
                                "--no-dashboard"], env) for _ in range(count)]
        with Client(self.address, timeout=START_SECONDS) as client:
            client.wait_for_workers(len(before) + count, timeout=START_SECONDS)
            found = client.run(os.getpid)
        pids = {process.pid: process for process in started}
        added = []
        for address, pid in found.items():
            if address not in before and pid in pids:
                self.workers[address] = pids[pid]
                added.append(address)
        assert len(added) == count
        return added

    def texel_tasks(self) -> list[str]:
        """The bake's tasks the scheduler still knows."""
        from distributed import Client

        for attempt in range(3):  # distributed's handshake can meet a busy scheduler's second message (its assert)
            try:
                with Client(self.address, timeout=START_SECONDS) as client:
                    return client.run_on_scheduler(
                        lambda dask_scheduler: [str(key) for key in dask_scheduler.tasks if "radiosity-texels" in str(key)])
            except AssertionError:
                if attempt == 2:
                    raise
                time.sleep(0.5)

    def stop(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                os.kill(process.pid, signal.SIGKILL)
            process.wait()


@pytest.fixture
def dask_cluster(tmp_path):
    cluster = LocalDask(tmp_path)
    try:
        yield cluster
    finally:
        cluster.stop()
