"""What the live preview costs and how free the main thread stays, as the sidebar's bake runs it.

    .venv/bin/python -m bench.preview_bench [--runs 3] [--spacing 0.1] [--out bench/results/preview_bench.json]

On the demo box (scripts/demo_scene.py), the engine in a child process as the modal operator runs it
(operators/bake.py BakeJob.start):
- the whole bake with previews and without, `--runs` times each, interleaved: the medians of the wall
  time and of the CPU time (the child's and this process's) and their ratios, the seconds the
  previews took themselves (sent by the child, made into frames here) over the bake's own time (the
  preview's share, which must stay under 10%), and when the first preview (the direct light)
  reached this process after the start;
- the main thread's gaps while the bake runs: it sleeps 10 ms between looks at the job, as the
  operator's timer does; the worst and the mean extra wait, for the engine in a child process and,
  as the UI had it before, in a thread of this process.
Writes the numbers to `--out` (JSON) and prints them; about a minute.
"""
from __future__ import annotations

import argparse
import resource
import statistics
import sys
import threading
import time
from pathlib import Path

import bpy

from bench import results
from bench.results import RESULTS
from scripts.bake_worker import load_extension
from scripts.demo_scene import build_demo_scene

SLEEP = 0.01


def watch(job, alive) -> dict:
    """Sleep-and-look from the main thread until `alive()` is false: the gaps past each sleep, and
    when the first preview frame was there."""
    gaps, first = [], None
    started = last = time.perf_counter()
    while alive():
        time.sleep(SLEEP)
        now = time.perf_counter()
        gaps.append(now - last - SLEEP)
        last = now
        if first is None and getattr(job, "frame", None) is not None:
            first = (now - started, job.frame.phase)
    return {"seconds": time.perf_counter() - started, "worst_gap": max(gaps), "mean_gap": statistics.fmean(gaps),
            "first_preview": first}


def in_process(extension, read, settings, previews: bool) -> dict:
    job = extension.operators.bake.BakeJob(read, settings, previews=previews)
    children, mine = resource.getrusage(resource.RUSAGE_CHILDREN), time.process_time()
    job.start()
    seen = watch(job, lambda: not job.done)
    assert job.error is None, job.error
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    seen["cpu_seconds"] = (after.ru_utime + after.ru_stime - children.ru_utime - children.ru_stime
                           + time.process_time() - mine)
    seen["previews"] = job.result.report.previews
    seen["preview_seconds"] = job.process.preview_seconds + job.preview_seconds
    seen["engine_seconds"] = job.result.report.total_seconds
    return seen


def in_thread(extension, read, settings) -> dict:
    job = extension.operators.bake.BakeJob(read, settings)
    thread = threading.Thread(target=job.run)
    thread.start()
    seen = watch(job, thread.is_alive)
    assert job.error is None, job.error
    return seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--spacing", type=float, default=0.1)
    parser.add_argument("--out", default=str(RESULTS / "preview_bench.json"))
    args = parser.parse_args()
    bpy.ops.wm.read_homefile(use_empty=True)
    extension = load_extension()
    build_demo_scene()
    props = bpy.context.scene.radiosity
    props.quality, props.spacing, props.threshold = "CUSTOM", args.spacing, 0.001
    read = extension.operators.scene_io.read_scene(bpy.context)
    settings = props.to_settings(bpy.context.view_layer)

    runs = {"with previews": [], "without": [], "engine in a thread": []}
    for _ in range(args.runs):
        runs["with previews"].append(in_process(extension, read, settings, True))
        runs["without"].append(in_process(extension, read, settings, False))
        runs["engine in a thread"].append(in_thread(extension, read, settings))

    def median(kind: str, key: str) -> float:
        return statistics.median(run[key] for run in runs[kind])

    with_previews, without = median("with previews", "seconds"), median("without", "seconds")
    measured = {
        "scene": f"demo box, spacing {args.spacing}, threshold 0.001, {len(read.scene.surfaces)} objects",
        "runs": args.runs,
        "seconds_with_previews": with_previews,
        "seconds_without": without,
        "wall_share": with_previews / without - 1.0,
        "cpu_seconds_with_previews": median("with previews", "cpu_seconds"),
        "cpu_seconds_without": median("without", "cpu_seconds"),
        "cpu_share": median("with previews", "cpu_seconds") / median("without", "cpu_seconds") - 1.0,
        "preview_seconds": median("with previews", "preview_seconds"),
        "preview_share_measured": statistics.median(run["preview_seconds"] / run["engine_seconds"]
                                                    for run in runs["with previews"]),
        "previews_per_bake": median("with previews", "previews"),
        "first_preview_seconds": statistics.median(run["first_preview"][0] for run in runs["with previews"]),
        "first_preview_phase": runs["with previews"][0]["first_preview"][1],
        "worst_gap_child_process": max(run["worst_gap"] for kind in ("with previews", "without") for run in runs[kind]),
        "mean_gap_child_process": statistics.median(run["mean_gap"] for run in runs["with previews"] + runs["without"]),
        "worst_gap_thread": max(run["worst_gap"] for run in runs["engine in a thread"]),
        "mean_gap_thread": median("engine in a thread", "mean_gap"),
        "all_runs": runs,
    }
    results.write(Path(args.out), measured, results.command_line(__spec__.name), indent=2)
    for key, value in measured.items():
        if key != "all_runs":
            print(f"{key}: {value}")
    extension.unregister()


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    import os

    os._exit(0)
