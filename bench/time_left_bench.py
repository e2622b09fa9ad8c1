"""How honest the time left is, as the sidebar shows it, on five scenes of different kinds.

    .venv/bin/python -m bench.time_left_bench [--runs 3] [--scenes demo room sponza lamps million]
                                              [--out bench/results/time_left.json]

Each scene is baked `--runs` times as the Bake button runs it (bench/preview_bench.py `clicked`: the
scene read from the click on, the engine in a child process with previews, frames made in the
thread that reads it). Every progress update's time left is compared with the time the bake really
had left: |shown - true| / true, from 10% of the bar on and while at least a second is left. The
scenes: the demo box at its default preset (Medium); the furnished blockout at Medium (a room); the
decimated Sponza at Draft (glTF, with a sun and a sky, as bench/estimates_bench.py sets it up; skipped
when the asset is not in RADIOSITY_ASSETS); the blockout with its world off (lamps only: a sun and an
area lamp); the demo box at High (a million texels). Prints the worst error of each run, the median
over runs, and writes them with every run's trace to `--out`, and a plot of the time left shown
against the truth to docs/time_left.png.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import bpy

from bench import results
from bench.estimates_bench import GLTF, build_scene
from bench.preview_bench import clicked
from bench.results import RESULTS, ROOT
from scripts.bake_worker import load_extension
from scripts.demo_scene import build_demo_scene, build_furniture_scene

SCENES = ("demo", "room", "sponza", "lamps", "million")


def set_up(name: str) -> str | None:
    """The scene `name` in a new file, its quality chosen; None, or why it cannot be baked here."""
    bpy.ops.wm.read_homefile(use_empty=True)
    quality = "MEDIUM"
    if name in ("demo", "million"):
        build_demo_scene()
        quality = "HIGH" if name == "million" else "MEDIUM"
    elif name in ("room", "lamps"):
        build_furniture_scene()
        if name == "lamps":
            bpy.context.scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    elif name == "sponza":
        if not GLTF["Sponza"].exists():
            return f"{GLTF['Sponza']} not found"
        build_scene("Sponza")
        quality = "DRAFT"
    bpy.context.scene.radiosity.quality = quality
    bpy.context.view_layer.update()
    return None


def measure(extension, name: str, runs: int) -> dict:
    why = set_up(name)
    if why is not None:
        return {"skipped": why}

    def settings_of():
        return bpy.context.scene.radiosity.to_settings(bpy.context.view_layer)

    bakes = [clicked(extension, settings_of) for _ in range(runs)]
    worst = [b["time_left_error"] for b in bakes if b["time_left_error"] is not None]
    return {"quality": bpy.context.scene.radiosity.quality, "texels": bakes[0]["texels"], "points": bakes[0]["points"],
            "seconds": statistics.median(b["seconds"] for b in bakes),
            "time_left_error": statistics.median(worst) if worst else None, "worst_per_run": worst, "runs": bakes}


def plot(measured: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = {name: m for name, m in measured.items() if "runs" in m}
    figure, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.0), squeeze=False)
    for axis, (name, m) in zip(axes[0], shown.items()):
        run = m["runs"][0]
        trace = [(at, left, true) for at, fraction, left, true, *_ in run["trace"] if left is not None]
        axis.plot([t for t, _, _ in trace], [true for _, _, true in trace], "k-", lw=1, label="true")
        axis.plot([t for t, _, _ in trace], [left for _, left, _ in trace], "C0.", ms=2, label="shown")
        ten = next((at for at, fraction, *_ in run["trace"] if fraction >= 0.1), None)
        if ten is not None:
            axis.axvline(ten, color="grey", lw=0.5, ls=":")
        axis.set_title(f"{name}: {m['texels']:,} texels\nworst {100 * m['time_left_error']:.0f}% from 10% on", fontsize=8)
        axis.set_xlabel("seconds from the click", fontsize=8)
        axis.tick_params(labelsize=7)
    axes[0][0].set_ylabel("seconds left", fontsize=8)
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), choices=SCENES)
    parser.add_argument("--out", default=str(RESULTS / "time_left.json"))
    parser.add_argument("--picture", default=str(ROOT / "docs" / "time_left.png"))
    args = parser.parse_args()
    bpy.ops.wm.read_homefile(use_empty=True)
    extension = load_extension()
    measured = {}
    for name in args.scenes:
        measured[name] = measure(extension, name, args.runs)
        m = measured[name]
        if "skipped" in m:
            print(f"{name}: skipped ({m['skipped']})", flush=True)
        else:
            print(f"{name}: {m['texels']:,} texels, {m['points']:,} points, {m['seconds']:.1f} s; time left off by "
                  f"{m['time_left_error']} at worst from 10% on (runs: {m['worst_per_run']})", flush=True)
    plot(measured, Path(args.picture))
    results.write(Path(args.out), {"scenes": measured, "runs": args.runs, "pictures": [Path(args.picture).name]},
                  results.command_line(__spec__.name), indent=1)
    extension.unregister()


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    import os

    os._exit(0)
