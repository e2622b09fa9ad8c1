"""A bake whose texels are lit on a Dask cluster (radiosity_addon/cluster.py) gives the lightmaps
of the bake in one process, or fails with one line: never a partial lightmap."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")  # an optional extra (requirements-cluster.txt): skipped where it is not installed

from radiosity_addon import bake as bake_module
from radiosity_addon import cluster
from radiosity_addon.bake import bake
from radiosity_addon.scenes import cornell_box
from radiosity_addon.settings import BakeCancelled, BakeSettings
from radiosity_addon.stages import lighting

# The Cornell box solved at 0.2 and lit per texel at 0.04 (about 18,000 texels): a few seconds.
SETTINGS = BakeSettings(spacing=0.2, threshold=1e-3, two_level="on", texel_size=0.04)
CHUNK = 1024  # texels per task: enough tasks for every worker to get several


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(lighting, "TEXELS_PER_JOB", CHUNK)


def assert_same_lightmaps(one, other, rel: float = 1e-6) -> None:
    assert len(one.lightmaps) == len(other.lightmaps)
    for a, b in zip(one.lightmaps, other.lightmaps):
        assert (a is None) == (b is None)
        if a is None:
            continue
        assert a.pixels.shape == b.pixels.shape
        np.testing.assert_array_equal(a.pixels[..., 3], b.pixels[..., 3])  # the same texels covered
        scale = np.maximum(np.abs(a.pixels[..., :3]), np.abs(b.pixels[..., :3]))
        assert (np.abs(a.pixels[..., :3] - b.pixels[..., :3]) <= rel * scale).all(), a.name


@pytest.fixture(scope="module")
def single_process():
    module = lighting
    saved, module.TEXELS_PER_JOB = module.TEXELS_PER_JOB, CHUNK
    try:
        return bake(cornell_box(), SETTINGS)
    finally:
        module.TEXELS_PER_JOB = saved


def test_two_workers_give_the_single_process_lightmaps(dask_cluster, small_chunks, single_process):
    workers = dask_cluster.add_workers(2)
    shares = []
    with cluster.texel_runner(dask_cluster.address) as runner:
        result = bake(cornell_box(), SETTINGS, texel_runner=runner,
                      progress=lambda p: shares.append(p.fraction) if p.phase == "Direct light" else None)
        placement = runner.placement
    assert result.report.texel_count == single_process.report.texel_count > 8 * CHUNK
    assert set(placement) == set(workers)  # both lit some of the texels
    assert len(set(shares)) > 3  # progress followed the tasks
    assert_same_lightmaps(result, single_process)
    assert dask_cluster.texel_tasks() == []  # nothing left behind


def test_a_local_cluster_gives_the_single_process_lightmaps(small_chunks, single_process):
    with cluster.texel_runner("local:2") as runner:
        result = bake(cornell_box(), SETTINGS, texel_runner=runner)
        assert len(set(runner.placement)) == 2
    assert_same_lightmaps(result, single_process)


def test_a_worker_killed_mid_bake_has_its_work_redone_elsewhere(dask_cluster, small_chunks, single_process):
    workers = dask_cluster.add_workers(2)
    victim = dask_cluster.workers[workers[0]]
    killed_at = []

    def progress(p):
        if p.detail == "direct light" and not killed_at:  # a first task has ended
            os.kill(victim.pid, signal.SIGKILL)
            killed_at.append(p.fraction)

    with cluster.texel_runner(dask_cluster.address) as runner:
        result = bake(cornell_box(), SETTINGS, texel_runner=runner, progress=progress)
        placement = runner.placement
    assert killed_at and victim.wait(timeout=10) == -signal.SIGKILL
    assert workers[1] in placement  # the survivor took the rest
    assert_same_lightmaps(result, single_process)


def test_the_scheduler_gone_at_the_start_is_one_line(monkeypatch):
    import socket

    monkeypatch.setattr(cluster, "CONNECT_SECONDS", 1.0)
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(cluster.ClusterError, match=f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}") as caught:
        with cluster.texel_runner(f"tcp://127.0.0.1:{port}"):
            pytest.fail("no runner without a scheduler")
    assert "\n" not in str(caught.value)


def test_a_worker_without_embreex_is_refused_naming_it(dask_cluster, tmp_path):
    dask_cluster.add_workers(1)
    broken = tmp_path / "no_embreex"
    broken.mkdir()
    (broken / "embreex.py").write_text('raise ImportError("embreex is not installed on this worker")\n')
    [bad] = dask_cluster.add_workers(1, env=dict(dask_cluster.env, PYTHONPATH=str(broken)))
    with pytest.raises(cluster.ClusterError, match=f"Dask worker {bad} lacks embreex") as caught:
        with cluster.texel_runner(dask_cluster.address):
            pytest.fail("a worker without embreex must be refused")
    assert "\n" not in str(caught.value)


def test_a_cancel_stops_the_remote_work(dask_cluster, small_chunks):
    dask_cluster.add_workers(2)
    lit = []

    def progress(p) -> None:
        if p.detail == "direct light":
            lit.append(p)

    with cluster.texel_runner(dask_cluster.address) as runner:
        with pytest.raises(BakeCancelled):
            bake(cornell_box(), SETTINGS, texel_runner=runner, progress=progress, should_cancel=lambda: bool(lit))
        assert len(lit) == 1  # it stopped after a first task, with many left
        # nothing lingers: the scheduler hears of the releases a moment later, by the client's
        # stream, so its tasks go within seconds however busy the machine (a bound no load reaches)
        deadline = time.monotonic() + 10.0
        while dask_cluster.texel_tasks() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert dask_cluster.texel_tasks() == []


def test_a_killed_bake_process_stops_the_remote_work(dask_cluster, tmp_path):
    """Ctrl-C on scripts/bake.py kills its bake's process: the scheduler then drops its tasks."""
    dask_cluster.add_workers(1)
    marker = tmp_path / "lighting"
    script = textwrap.dedent(f"""
        import radiosity_addon.stages.lighting as module
        from radiosity_addon import cluster
        from radiosity_addon.bake import bake
        from radiosity_addon.scenes import cornell_box
        from radiosity_addon.settings import BakeSettings
        module.TEXELS_PER_JOB = 256
        def progress(p):
            if p.detail == "direct light":
                open({str(marker)!r}, "w").close()
        with cluster.texel_runner({dask_cluster.address!r}) as runner:
            bake(cornell_box(), BakeSettings(spacing=0.2, two_level="on", texel_size=0.02),
                 texel_runner=runner, progress=progress)
    """)
    process = subprocess.Popen([sys.executable, "-c", script], cwd=Path(bake_module.__file__).parents[1])
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert process.poll() is None and time.monotonic() < deadline, "the bake never lit texels"
            time.sleep(0.05)
        assert dask_cluster.texel_tasks()  # texels still to light
    finally:
        process.kill()
        process.wait()
    deadline = time.monotonic() + 30
    while dask_cluster.texel_tasks():
        assert time.monotonic() < deadline, "the scheduler kept the killed bake's tasks"
        time.sleep(0.2)


def test_the_panels_bake_process_lights_the_texels_on_the_cluster(dask_cluster, single_process):
    """The sidebar's bake runs in a child process (bake_process.py): the address goes with it."""
    from radiosity_addon.bake_process import BakeProcess

    dask_cluster.add_workers(1)
    job = BakeProcess(cornell_box(), SETTINGS, cluster=dask_cluster.address)
    job.start()
    assert job.wait(timeout=300)
    assert job.error is None
    assert job.result.report.texel_count == single_process.report.texel_count
    # Chunked as the bake chunks by default (the child does not see this test's smaller chunks): the same
    # texels get the same light in whatever chunk.
    assert_same_lightmaps(job.result, single_process)
    log = (dask_cluster.folder / "worker1.log").read_text()
    assert "Run out-of-band function 'environment'" in log  # the child checked the worker before the bake


def test_the_panels_bake_process_gives_a_cluster_error_in_one_line(monkeypatch):
    import socket

    from radiosity_addon.bake_process import BakeProcess

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    job = BakeProcess(cornell_box(), SETTINGS, cluster=f"tcp://127.0.0.1:{port}")
    job.start()
    assert job.wait(timeout=120)
    assert isinstance(job.error, cluster.ClusterError) and "cannot reach the Dask scheduler" in str(job.error)


def test_a_cancel_from_the_panel_stops_the_remote_work(dask_cluster):
    """The sidebar's Cancel reaches the bake's process as a message (bake_process.py); its tasks go."""
    from radiosity_addon.bake_process import BakeProcess

    dask_cluster.add_workers(1)
    settings = replace(SETTINGS, texel_size=0.01)  # about 280,000 texels, 18 tasks on one worker
    job = BakeProcess(cornell_box(), settings, cluster=dask_cluster.address)
    job.progress_listeners.append(lambda p: job.cancel() if p.detail == "direct light" else None)  # a task is done
    job.start()
    assert job.wait(timeout=300)
    assert isinstance(job.error, BakeCancelled) and job.cancelled_in.startswith("Direct light")
    assert job.process.returncode == 0  # it stopped by itself, not killed after the grace time
    assert dask_cluster.texel_tasks() == []


def test_the_scheduler_lost_mid_bake_is_one_line(dask_cluster, small_chunks):
    dask_cluster.add_workers(1)
    scheduler = dask_cluster.processes[0]

    def progress(p) -> None:
        if p.detail == "direct light" and scheduler.poll() is None:  # a first task has ended
            os.kill(scheduler.pid, signal.SIGKILL)

    with pytest.raises(cluster.ClusterError, match="lost the connection to the Dask scheduler") as caught:
        with cluster.texel_runner(dask_cluster.address) as runner:
            bake(cornell_box(), SETTINGS, texel_runner=runner, progress=progress)
    assert "\n" not in str(caught.value)
