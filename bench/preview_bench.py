"""How the bake refines in front of the artist, what the live preview costs, and how free the main
thread stays, as the sidebar's bake runs it.

    .venv/bin/python -m bench.preview_bench [--runs 3] [--spacing 0.1] [--out bench/results/preview_bench.json]

Progressive (`progressive`), for the demo at the default preset and the furnished blockout at about
100,000 texels, `--runs` bakes each as the Bake button runs them (the scene read from the click on,
the engine in a child process, frames made here): seconds from the click to the first lit preview,
the longest wait between previews after it (the finished bake counting as the last), every preview's
time, and the error of the time left shown from 10% of the progress on (|shown - true| / true, where
at least a second is left); then the same scenes with a time limit of 1 s, from the click to the
bake's end.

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
from scripts.demo_scene import build_demo_scene, build_furniture_scene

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


def clicked(extension, settings_of, time_limit: float | None = None) -> dict:
    """One bake as the Bake button runs it, timed from the click: the scene read, the engine in a
    child process with previews, frames made in the thread that reads it; this thread looks every
    SLEEP seconds for a new frame, as the operator's timer does."""
    bake_module = extension.operators.bake
    shown = []

    def listener(progress) -> None:
        shown.append((time.perf_counter(), progress.fraction, progress.left_now(), progress.phase, progress.detail))

    bake_module.bakes.progress_listeners.append(listener)
    try:
        click = time.perf_counter()
        settings = settings_of()
        settings.time_limit = time_limit
        read = extension.operators.scene_io.read_scene(bpy.context, settings)
        job = bake_module.BakeJob(read, settings, previews=True)
        job.start()
        frames, number = [], None
        while not job.done:
            time.sleep(SLEEP)
            frame = job.frame
            if frame is not None and frame.number != number:
                number = frame.number
                frames.append(round(time.perf_counter() - click, 3))
        end = time.perf_counter() - click
    finally:
        bake_module.bakes.progress_listeners.remove(listener)
    assert job.error is None, job.error
    report = job.result.report
    errors = [abs(left - (click + end - at)) / (click + end - at) for at, fraction, left, *_ in shown
              if fraction >= 0.1 and left is not None and click + end - at >= 1.0]
    gaps = [b - a for a, b in zip(frames, frames[1:] + [end])]
    # every update: seconds from the click, the bar, the time left shown, the true time left, the phase, its step
    trace = [(round(at - click, 3), round(fraction, 4), None if left is None else round(left, 3), round(click + end - at, 3),
              phase, detail) for at, fraction, left, phase, detail in shown]
    return {"seconds": round(end, 3), "texels": report.texel_count, "points": report.vpl_count,
            "first_preview": frames[0] if frames else None, "longest_gap": round(max(gaps), 3) if gaps else None,
            "frames": frames, "time_left_error": round(max(errors), 3) if errors else None,
            "time_left_checked": len(errors), "stop_reason": report.stop_reason, "trace": trace}


SCENES = ("demo", "furniture")


def build_scene(name: str):
    """Build one of SCENES in the current scene, set as this bench bakes it: the demo at the default
    preset, the furnished blockout at about 100,000 texels (its Medium preset's texel, 1.3 times
    wider); returns the scene's bake settings (its `radiosity` property group)."""
    (build_demo_scene if name == "demo" else build_furniture_scene)()
    props = bpy.context.scene.radiosity
    if name == "furniture":
        resolved = props.resolve(bpy.context.view_layer, quality="MEDIUM")
        props.quality = "CUSTOM"
        props.spacing, props.threshold, props.resolution = resolved.spacing, resolved.threshold, 1.0 / (1.3 * resolved.texel_size)
    bpy.context.view_layer.update()
    return props


def progressive(extension, runs: int) -> dict:
    """The demo at the default preset and the furnished blockout at about 100,000 texels (its Medium
    preset's texel, 1.3 times wider), each baked `runs` times with previews, then once with a 1 s time limit."""
    scenes = {}
    for name in SCENES:
        bpy.ops.wm.read_homefile(use_empty=True)
        props = build_scene(name)

        def settings_of(props=props):
            return props.to_settings(bpy.context.view_layer)

        bakes = [clicked(extension, settings_of) for _ in range(runs)]
        limited = clicked(extension, settings_of, time_limit=1.0)
        scenes[name] = {
            "texels": bakes[0]["texels"], "points": bakes[0]["points"],
            "first_preview": statistics.median(b["first_preview"] for b in bakes),
            "longest_gap": statistics.median(b["longest_gap"] for b in bakes),
            "time_left_error": statistics.median(b["time_left_error"] for b in bakes if b["time_left_error"] is not None)
            if any(b["time_left_error"] is not None for b in bakes) else None,
            "seconds": statistics.median(b["seconds"] for b in bakes),
            "time_limit_1s_seconds": limited["seconds"], "time_limit_1s_stop": limited["stop_reason"],
            "runs": bakes,
        }
    return scenes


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
    refined = progressive(extension, args.runs)
    bpy.ops.wm.read_homefile(use_empty=True)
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
        "progressive": refined,
    }
    results.write(Path(args.out), measured, results.command_line(__spec__.name), indent=2)
    for key, value in measured.items():
        if key not in ("all_runs", "progressive"):
            print(f"{key}: {value}")
    for name, scene in refined.items():
        print(f"{name}: {scene['texels']:,} texels, {scene['points']:,} points, {scene['seconds']:.1f} s; first preview "
              f"{scene['first_preview']:.2f} s after the click, longest gap {scene['longest_gap']:.2f} s, time left "
              f"off by {scene['time_left_error']} at worst from 10% on; with a 1 s limit {scene['time_limit_1s_seconds']:.1f} s")
    extension.unregister()


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    import os

    os._exit(0)
