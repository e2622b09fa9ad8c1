"""What a Dask cluster buys: the texels' light (the bake's separable stage) on 1 to 4 workers.

    .venv/bin/python -m bench.cluster_bench                        # the 1M-texel Cornell box of bench/production.py
    .venv/bin/python -m bench.cluster_bench --texel-size 0.0101    # its 250k-texel size
    .venv/bin/python -m bench.cluster_bench --quick                # 18k texels, into out/cluster_bench.json

Writes bench/results/cluster_bench.json, stamped. For each worker count a `dask scheduler` and that many
`dask worker ADDRESS --nthreads 1 --no-nanny` processes are started on this machine (stopped by PID
after), and the same scene is baked with its texels lit there (radiosity_addon/cluster.py). Against:
the same chunks lit one after the other in this process (serial: one core's time for the stage), and
the default bake (one thread per CPU in this process); medians of --runs bakes (3). Reported per count: the texel stage's wall
time, the bake's, the time to connect and check the workers, the bytes shipped to and from each
worker (the scene once, its chunks of receivers, its results; pickled sizes), the parallel efficiency
serial / (workers x stage) and the overhead stage - serial / workers, and the largest relative
difference of any texel from the single-process lightmaps. This machine has few cores: past their
count more workers only share them, which the efficiency shows.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import results
from bench.results import RESULTS
from radiosity_addon import cluster
from radiosity_addon.bake import bake
from radiosity_addon.lightmaps.texel_light import light_texels, local_texel_runner
from radiosity_addon.scenes import cornell_box
from radiosity_addon.settings import BakeSettings

ROOT = Path(__file__).resolve().parents[1]

DASK = str(Path(sys.executable).with_name("dask"))
SPACING, THRESHOLD = 0.2, 1e-3  # bench/production.py's Cornell box at spacing 0.2
FULL_TEXEL_SIZE = 0.00505  # its 1M texels
QUICK_TEXEL_SIZE = 0.04
# One thread per worker for numpy's libraries too, as Dask's nanny sets (workers here run without one).
WORKER_THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Recorder:
    """Wraps a texel runner: the stage's wall time and what went in and came out."""

    def __init__(self, runner) -> None:
        self.runner = runner
        self.seconds = 0.0
        self.job = None
        self.chunks: list = []
        self.parts: list = []

    def __call__(self, job, chunks, progress, should_cancel):
        began = time.perf_counter()
        self.parts = self.runner(job, chunks, progress, should_cancel)
        self.seconds = time.perf_counter() - began
        self.job, self.chunks = job, chunks
        return self.parts


def serial_runner(job, chunks, progress, should_cancel):
    parts = []
    for k, chunk in enumerate(chunks):
        parts.append(light_texels(job, chunk))
        progress((k + 1) / len(chunks))
    return parts


class Dask:
    """A scheduler and `count` workers of one thread each, as processes of this bench."""

    def __init__(self, count: int, folder: Path) -> None:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        env.update(WORKER_THREADS)
        info = folder / f"scheduler{count}.json"
        self.processes = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                            "--scheduler-file", str(info)], cwd=folder, env=env,
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        while not info.exists() or not info.read_text().strip():
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(info.read_text())["address"]
        for _ in range(count):
            self.processes.append(subprocess.Popen([DASK, "worker", self.address, "--nworkers", "1", "--nthreads", "1",
                                                    "--no-nanny", "--no-dashboard"], cwd=folder, env=env,
                                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(self.address, timeout=60) as client:
            client.wait_for_workers(count, timeout=120)

    def stop(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                os.kill(process.pid, signal.SIGKILL)
            process.wait()


def largest_difference(one, other) -> float:
    worst = 0.0
    for a, b in zip(one.lightmaps, other.lightmaps):
        if a is None:
            continue
        scale = np.maximum(np.abs(a.pixels[..., :3]), np.abs(b.pixels[..., :3]))
        diff = np.abs(a.pixels[..., :3] - b.pixels[..., :3])
        worst = max(worst, float((diff / np.where(scale > 0, scale, 1.0)).max()))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--texel-size", type=float, default=FULL_TEXEL_SIZE)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--runs", type=int, default=3, help="bakes per configuration; medians are reported")
    parser.add_argument("--quick", action="store_true", help=f"texel size {QUICK_TEXEL_SIZE}, one run, into out/")
    args = parser.parse_args()
    texel_size = QUICK_TEXEL_SIZE if args.quick else args.texel_size
    runs = 1 if args.quick else args.runs
    out = ROOT / "out" / "cluster_bench.json" if args.quick else RESULTS / "cluster_bench.json"
    settings = BakeSettings(spacing=SPACING, threshold=THRESHOLD, two_level="on", texel_size=texel_size)
    scene = cornell_box()
    began = time.perf_counter()

    serial_stage, serial_bake, reference, serial = [], [], None, None
    for _ in range(runs):
        serial = Recorder(serial_runner)
        t = time.perf_counter()
        reference = bake(scene, settings, texel_runner=serial)
        serial_bake.append(time.perf_counter() - t)
        serial_stage.append(serial.seconds)
    serial_seconds = statistics.median(serial_stage)
    texels = reference.report.texel_count
    log(f"{texels:,} texels in {len(serial.chunks)} chunks; serial stage {serial_stage} s (bakes {serial_bake})")
    job_bytes = len(pickle.dumps(serial.job, protocol=pickle.HIGHEST_PROTOCOL))
    chunk_bytes = [len(pickle.dumps(c, protocol=pickle.HIGHEST_PROTOCOL)) for c in serial.chunks]
    result_bytes = [len(pickle.dumps(p, protocol=pickle.HIGHEST_PROTOCOL)) for p in serial.parts]

    threads_stage, threads_bake = [], []
    for _ in range(runs):
        threads = Recorder(local_texel_runner)
        t = time.perf_counter()
        bake(scene, settings, texel_runner=threads)
        threads_bake.append(time.perf_counter() - t)
        threads_stage.append(threads.seconds)
    log(f"threads (one per CPU) stage {threads_stage} s (bakes {threads_bake})")

    rows = []
    with tempfile.TemporaryDirectory(prefix="cluster_bench_") as scratch:
        for count in args.workers:
            dask = Dask(count, Path(scratch))
            stages, bakes, connects = [], [], []
            try:
                for _ in range(runs):
                    t = time.perf_counter()
                    with cluster.texel_runner(dask.address) as runner:
                        connects.append(time.perf_counter() - t)
                        recorder = Recorder(runner)
                        t = time.perf_counter()
                        result = bake(scene, settings, texel_runner=recorder)
                        bakes.append(time.perf_counter() - t)
                        stages.append(recorder.seconds)
                        placement = list(runner.placement)
            finally:
                dask.stop()
            per_worker = {}
            for worker in sorted(set(placement)):
                mine = [k for k, w in enumerate(placement) if w == worker]
                per_worker[worker] = {"chunks": len(mine), "texels": int(sum(len(serial.chunks[k]) for k in mine)),
                                      "bytes_in": job_bytes + sum(chunk_bytes[k] for k in mine),
                                      "bytes_out": sum(result_bytes[k] for k in mine)}
            stage = statistics.median(stages)
            row = {"workers": count, "stage_seconds": stage, "stage_runs": stages, "bake_seconds": statistics.median(bakes),
                   "connect_seconds": statistics.median(connects),
                   "speedup_vs_serial": serial_seconds / stage, "efficiency": serial_seconds / (count * stage),
                   "overhead_seconds": stage - serial_seconds / count,
                   "max_relative_difference": largest_difference(result, reference), "per_worker": per_worker}
            rows.append(row)
            biggest = max(w["bytes_in"] for w in per_worker.values())
            log(f"{count} workers: stage {stages} s, bake {row['bake_seconds']:.1f} s, connect {row['connect_seconds']:.1f} s, "
                f"efficiency {row['efficiency']:.2f}, overhead {row['overhead_seconds']:.1f} s, "
                f"most shipped to one worker {biggest / 1e6:.1f} MB, max rel diff {row['max_relative_difference']:.1e}")

    report = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_at_end": os.getloadavg()},
        "scene": {"name": "cornell", "spacing": SPACING, "threshold": THRESHOLD, "texel_size": texel_size,
                  "texels": texels, "chunks": len(serial.chunks)},
        "shipped": {"job_bytes": job_bytes, "chunk_bytes_total": sum(chunk_bytes), "result_bytes_total": sum(result_bytes)},
        "runs": runs,
        "serial": {"stage_seconds": serial_seconds, "stage_runs": serial_stage, "bake_seconds": statistics.median(serial_bake)},
        "threads": {"stage_seconds": statistics.median(threads_stage), "stage_runs": threads_stage,
                    "bake_seconds": statistics.median(threads_bake)},
        "cluster": rows,
        "total_seconds": time.perf_counter() - began,
    }
    results.write(out, report, results.command_line(__spec__.name), indent=2)
    log(f"wrote {out} ({report['total_seconds']:.0f} s)")


if __name__ == "__main__":
    main()
