"""What each automatic effect decision saves: bake time with the decision on auto against the same
bake with the effect forced on, in the same run, median of several runs, on a scene that lets auto
skip the effect. Also shows the auto result's largest difference from forced-on.

    .venv/bin/python -m bench.effects_bench [--runs 3] [--out bench/results/effects_bench.json]   # ~30 s

Prints a table and writes --out (default bench/results/effects_bench.json, stamped). Not a timed test.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from bench import results
from bench.results import RESULTS
from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.scene import Scene
from radiosity_addon.settings import BakeSettings


def unreachable_scene(spacing: float) -> Scene:
    """The parallel pair plus a large square under the emitter facing away from all light."""
    base = scenes.parallel_squares(spacing=spacing)
    away = scenes.quad_surface("underside", [[-1, -1, -0.5], [-1, 2, -0.5], [2, 2, -0.5], [2, -1, -0.5]], 0.5, 0.0, spacing)
    return Scene([*base.surfaces, away])


CASES = [
    # (effect, setting name, scene maker, settings)
    ("occlusion (convex room)", "visibility", lambda: scenes.furnace_cube(0.5, 1.0, spacing=1 / 12), dict(spacing=1 / 12, threshold=1e-3)),
    ("occlusion (Cornell box: blockers only)", "visibility", scenes.cornell_box, dict(spacing=0.15, threshold=1e-3)),
    ("colour (grey furnace)", "colour", lambda: scenes.furnace_cube(0.5, 1.0, spacing=1 / 12), dict(spacing=1 / 12, threshold=1e-3)),
    ("interreflection (black receiver)", "interreflection", lambda: scenes.parallel_squares(spacing=1 / 32, reflectance=0.0), dict(spacing=1 / 32)),
    ("unreachable surfaces", "unreachable", lambda: unreachable_scene(1 / 24), dict(spacing=1 / 24)),
]


def timed(scene_maker, settings: BakeSettings):
    scene = scene_maker()
    start = time.perf_counter()
    result = bake(scene, settings)
    return time.perf_counter() - start, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--out", default=str(RESULTS / "effects_bench.json"))
    args = parser.parse_args()
    rows = []
    for label, setting, maker, base in CASES:
        auto_times, forced_times = [], []
        for _ in range(args.runs):
            seconds, auto = timed(maker, BakeSettings(**base))
            auto_times.append(seconds)
            seconds, forced = timed(maker, BakeSettings(**base, **{setting: "on"}))
            forced_times.append(seconds)
        decision = next(e for e in auto.report.effects if e.name == setting.replace("visibility", "occlusion").replace("unreachable", "unreachable surfaces"))
        common = min(len(auto.element_radiosity), len(forced.element_radiosity))
        keep = forced.element_surface < 2 if setting == "unreachable" else np.ones(len(forced.element_radiosity), bool)
        difference = float(np.abs(auto.element_radiosity[: int(keep.sum())] - forced.element_radiosity[keep]).max()) if common else 0.0
        peak = float(forced.element_radiosity.max())
        row = dict(
            case=label,
            auto_decision=decision.describe(),
            auto_seconds=statistics.median(auto_times),
            forced_on_seconds=statistics.median(forced_times),
            speedup=statistics.median(forced_times) / statistics.median(auto_times),
            auto_rays=auto.report.rays_cast,
            forced_rays=forced.report.rays_cast,
            auto_elements=auto.report.vpl_count,
            forced_elements=forced.report.vpl_count,
            max_difference_relative_to_peak=difference / peak if peak > 0 else 0.0,
        )
        rows.append(row)
        print(f"{label:50s} auto {row['auto_seconds']:7.3f} s  forced on {row['forced_on_seconds']:7.3f} s  "
              f"x{row['speedup']:5.2f}  rays {row['auto_rays']:>9,} vs {row['forced_rays']:>9,}  "
              f"max diff {row['max_difference_relative_to_peak']:.1e}")
        print(f"    {row['auto_decision']}")
    results.write(Path(args.out), dict(runs=args.runs, cases=rows), results.command_line(__spec__.name), indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
