"""Engine benchmark (issue 2): the solver's ray phase against raw Embree on the same rays, and
VPLs / shots / rays / seconds for the Cornell box at three spacings.

    /work/venv/bin/python bench/engine_bench.py [--runs 3] [--spacings 0.2 0.1 0.07] [--rays-shots 300]

Prints the figures and writes docs/engine_bench.json. Not a timed test: numbers depend on the machine
and on what else runs on it.

How the ray figure is measured. The engine builds its own `Visibility` inside `bake()`; the bench swaps
in a subclass (bench-side only, the engine is untouched) whose Embree scene is wrapped so that, for the
first K calls of `Visibility.visible` (the first K shots that cast rays, all first-time shooters, so
none is answered by the solver's gather cache), it keeps references to the exact float32 arrays
handed to `EmbreeScene.run` and times the whole `visible()` call. After the bake, the same arrays are
fed to the same `EmbreeScene.run` call by call, timed, in the same process. Ratio = raw seconds /
visible() seconds for the same rays: the share of raw Embree speed that the solver's ray phase reaches
(numpy set-up of origins, directions and tfar included). Median over the runs.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import radiosity_addon.bake as bake_module  # noqa: E402
from radiosity_addon.bake import bake  # noqa: E402
from radiosity_addon.scenes import cornell_box  # noqa: E402
from radiosity_addon.settings import BakeSettings  # noqa: E402
from radiosity_addon.visibility import Visibility  # noqa: E402


class _RecordingScene:
    """Stands in for the EmbreeScene: forwards run() and keeps the arrays of the first calls."""

    def __init__(self, scene, keep: int) -> None:
        self.scene = scene
        self.keep = keep
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def run(self, origins, directions, query="OCCLUDED", dists=None):
        if len(self.calls) < self.keep:
            self.calls.append((origins, directions, dists))
        return self.scene.run(origins, directions, query=query, dists=dists)


def recording_visibility(keep: int, sink: list):
    class RecordingVisibility(Visibility):
        def __init__(self, triangles):
            super().__init__(triangles)
            self._raw = self._scene
            self._scene = _RecordingScene(self._raw, keep)
            self.visible_seconds: list[float] = []
            sink.append(self)

        def visible(self, origin, origin_normal, targets, target_normals):
            before = len(self._scene.calls)
            start = time.perf_counter()
            result = super().visible(origin, origin_normal, targets, target_normals)
            if len(self._scene.calls) > before:  # this call's rays were recorded
                self.visible_seconds.append(time.perf_counter() - start)
            return result

    return RecordingVisibility


def ray_phase_vs_raw(spacing: float, keep: int) -> dict:
    """One bake with recording; then raw Embree on exactly the recorded arrays."""
    made: list = []
    original = bake_module.Visibility
    bake_module.Visibility = recording_visibility(keep, made)
    try:
        result = bake(cornell_box(), BakeSettings(spacing=spacing, threshold=1e-3, visibility="on"))
    finally:
        bake_module.Visibility = original
    vis = made[0]
    calls = vis._scene.calls
    n = len(calls)  # one timed visible() call per recorded run() call
    calls = calls[:n]
    visible_seconds = float(sum(vis.visible_seconds[:n]))
    rays = int(sum(len(c[0]) for c in calls))
    raw_times = []
    for _ in range(3):
        start = time.perf_counter()
        for origins, directions, dists in calls:
            vis._raw.run(origins, directions, query="OCCLUDED", dists=dists)
        raw_times.append(time.perf_counter() - start)
    raw_seconds = min(raw_times)
    # Best case for Embree: all recorded rays in one call.
    big = [np.concatenate([c[k] for c in calls]) for k in range(3)]
    start = time.perf_counter()
    vis._raw.run(big[0], big[1], query="OCCLUDED", dists=big[2])
    one_call = time.perf_counter() - start
    report = result.report
    return {
        "recorded_calls": n,
        "recorded_rays": rays,
        "visible_seconds": visible_seconds,
        "raw_seconds": raw_seconds,
        "raw_one_call_seconds": one_call,
        "solver_rays_per_s": rays / visible_seconds,
        "raw_rays_per_s": rays / raw_seconds,
        "raw_one_call_rays_per_s": rays / one_call,
        "ratio": raw_seconds / visible_seconds,
        "bake_rays_cast": report.rays_cast,
        "bake_solve_seconds": report.seconds.get("solve", 0.0),
    }


def cornell_costs(spacing: float, runs: int, threshold: float) -> dict:
    rows = []
    for _ in range(runs):
        start = time.perf_counter()
        result = bake(cornell_box(), BakeSettings(spacing=spacing, threshold=threshold))
        wall = time.perf_counter() - start
        rows.append((wall, result.report))
    walls = [w for w, _ in rows]
    report = rows[0][1]
    solve = statistics.median(r.seconds.get("solve", 0.0) for _, r in rows)
    return {
        "spacing": spacing,
        "threshold": threshold,
        "vpls": report.vpl_count,
        "shots": report.shots,
        "rays": report.rays_cast,
        "residual": report.residual,
        "stop_reason": report.stop_reason,
        "wall_seconds_median": statistics.median(walls),
        "wall_seconds_runs": walls,
        "solve_seconds_median": solve,
        "seconds_per_phase_first_run": report.seconds,
        "rays_per_solve_second": report.rays_cast / solve if solve > 0 else None,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--spacings", type=float, nargs="+", default=[0.2, 0.1, 0.07])
    parser.add_argument("--threshold", type=float, default=1e-3)
    parser.add_argument("--rays-shots", type=int, default=300, help="shots whose rays are recorded (K)")
    parser.add_argument("--ray-spacing", type=float, default=0.07)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "engine_bench.json")
    args = parser.parse_args(argv)

    print(f"ray phase vs raw EmbreeScene.run, Cornell box at spacing {args.ray_spacing}, first {args.rays_shots} ray-casting shots")
    ray_runs = []
    for k in range(args.runs):
        r = ray_phase_vs_raw(args.ray_spacing, args.rays_shots)
        ray_runs.append(r)
        print(
            f"  run {k + 1}: {r['recorded_rays']:,} rays; solver visible() {r['solver_rays_per_s'] / 1e6:.2f} M rays/s, "
            f"raw run() same calls {r['raw_rays_per_s'] / 1e6:.2f} M rays/s (one call {r['raw_one_call_rays_per_s'] / 1e6:.2f}), "
            f"ratio {r['ratio']:.2f}"
        )
    ratio = statistics.median(r["ratio"] for r in ray_runs)
    print(f"  median ratio (raw time / solver time on the same rays): {ratio:.2f}  (target >= 0.70)")

    print(f"Cornell box, threshold {args.threshold:g}, median of {args.runs} runs")
    print(f"  {'spacing':>8} {'VPLs':>7} {'shots':>7} {'rays':>11} {'residual':>9} {'wall s':>8} {'solve s':>8} {'Mrays/solve s':>13}")
    costs = []
    for spacing in args.spacings:
        c = cornell_costs(spacing, args.runs, args.threshold)
        costs.append(c)
        print(
            f"  {spacing:>8g} {c['vpls']:>7} {c['shots']:>7} {c['rays']:>11,} {c['residual']:>9.2e} "
            f"{c['wall_seconds_median']:>8.2f} {c['solve_seconds_median']:>8.2f} {c['rays_per_solve_second'] / 1e6:>13.2f}"
        )
    out = {
        "machine": {"python": platform.python_version(), "processor": platform.processor(), "cpus": __import__("os").cpu_count()},
        "ray_phase": {
            "scene": "cornell_box",
            "spacing": args.ray_spacing,
            "recorded_shots": args.rays_shots,
            "median_ratio": ratio,
            "target_ratio": 0.70,
            "runs": ray_runs,
        },
        "cornell": costs,
        "command": "python bench/engine_bench.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
