"""The sidebar's estimates against what bakes really build and take, on this machine.

    .venv/bin/python -m bench.estimates_bench [--quick] [--out bench/results/estimates.json]

Each case is baked in its own process (the bpy module, the extension loaded from this repository):
the demo box and the Cornell box at every preset, and the public assets in /work/assets (imported
with Blender's glTF importer, lit by a sun and a blue sky) at Draft, Medium and High (Sponza at
Draft only: minutes per bake). For each, before the bake, the panel's own estimate (points, texels,
patches, rays: estimates.estimate_counts on scene_io.scene_extent), and after it what the engine
built and the wall seconds of the operator (reading the scene, the engine, writing the result).

Then:
- the clustered elements per area and their lightmap's texels beyond its area per patch
  (estimates.MERGED_ELEMENTS, CHART_TEXELS) are fitted to the bakes of detailed meshes, and the cost
  model's seconds per unit (costs.py, shared by the estimate and the progress bar) phase by phase
  to the seconds each phase took (fit_costs; the bakes keep the panel's scene statistics, so
  --rows FILE re-scores an edited estimate without baking again);
- the time estimate is scored as a user meets it: bakes in order, each estimated by the fitted
  model times the Throughput of the bakes before it (the first is a range);
- every number goes to --out with the table, and the table is printed.
--quick bakes the demo and Cornell boxes only (a minute) and writes to a scratch file.
Takes about 20 minutes on a 2-core machine (Sponza is most of it).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import results
from bench.results import RESULTS, ROOT

ASSETS = Path(os.environ.get("RADIOSITY_ASSETS", "/work/assets"))
GLTF = {"Suzanne": ASSETS / "Suzanne" / "Suzanne.gltf", "DamagedHelmet": ASSETS / "DamagedHelmet.glb",
        "Lantern": ASSETS / "Lantern" / "Lantern.gltf", "Sponza": ASSETS / "sponza_s_lod4.glb"}
PRESETS = ("DRAFT", "MEDIUM", "HIGH", "REFERENCE")


def cases(quick: bool) -> list[tuple[str, str]]:
    found = [(scene, quality) for scene in ("demo", "cornell") for quality in PRESETS]
    if not quick:
        for name, path in GLTF.items():
            if path.exists():
                found += [(name, q) for q in (("DRAFT",) if name == "Sponza" else PRESETS[:3])]
    return found


def build_scene(name: str) -> None:
    """The case's scene in the current (empty) file."""
    import bpy

    if name == "demo":
        from scripts.demo_scene import build_demo_scene

        build_demo_scene()
    elif name == "cornell":  # the engine's Cornell box (the accuracy study's), as Blender meshes
        from radiosity_addon.scenes import cornell_box
        from scripts.demo_scene import engine_scene_objects

        engine_scene_objects(cornell_box())
    else:
        bpy.ops.import_scene.gltf(filepath=str(GLTF[name]))
        grey = bpy.data.materials.new("Grey")
        grey.diffuse_color = (0.8, 0.8, 0.8, 1)
        if grey.node_tree is None:
            grey.use_nodes = True
        for obj in bpy.context.scene.objects:
            if obj.type == "MESH" and not any(slot.material for slot in obj.material_slots):
                obj.data.materials.append(grey)
        sun = bpy.data.lights.new("Sun", "SUN")
        sun.energy, sun.angle = 3.0, math.radians(2)
        lamp = bpy.data.objects.new("Sun", sun)
        lamp.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
        bpy.context.scene.collection.objects.link(lamp)
        world = bpy.data.worlds.new("Sky")
        bpy.context.scene.world = world
        if world.node_tree is None:
            world.use_nodes = True
        background = world.node_tree.nodes["Background"]
        background.inputs["Color"].default_value = (0.4, 0.5, 0.7, 1)
        background.inputs["Strength"].default_value = 0.5
    bpy.context.view_layer.update()


def bake_one(name: str, quality: str) -> dict:
    """In the child: the estimate, the bake, what it built."""
    import bpy

    from scripts.bake_worker import load_extension

    bpy.ops.wm.read_homefile(use_empty=True)
    extension = load_extension()
    build_scene(name)
    props = bpy.context.scene.radiosity
    props.quality = quality
    view_layer = bpy.context.view_layer
    resolved = props.resolve(view_layer)
    estimates = extension.radiosity_addon.estimates
    _, _, stats = extension.operators.scene_io.scene_extent(view_layer)
    counts = estimates.estimate_counts(stats, resolved.spacing, resolved.texel_size)
    began = time.monotonic()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    seconds = time.monotonic() - began
    report = extension.operators.bake.last_report(bpy.context.scene)
    scene = extension.operators.bake.bakes.last.read.scene
    actual = estimates.Counts(report["vpl_count"], report["texel_count"] if report["two_level"] else 0,
                              report["patch_count"],
                              estimates.direct_rays(sum(lamp.power > 0 for lamp in scene.lamps), bool(scene.sky.max() > 0),
                                                    report["two_level"]), report["emitting_faces"])
    extension.unregister()
    return {"scene": name, "quality": quality, "spacing": resolved.spacing, "texel_size": resolved.texel_size,
            "stats": {"objects": [o.__dict__ for o in stats.objects], "lamps": stats.lamps, "sky": stats.sky},
            "estimated": counts.__dict__, "actual": actual.__dict__, "seconds": seconds,
            "engine_seconds": report["seconds"], "solve_method": report["solve_method"],
            "pixels": sum(a["width"] * a["height"] for a in report["atlases"])}


def _clustered(row: dict) -> bool:
    """Whether every object of the bake is solved on clustered elements (stand-ins)."""
    from radiosity_addon.stages.elements import MERGE_ABOVE_TRIANGLES_PER_TEXEL

    objects, spacing = row["stats"]["objects"], row["spacing"]
    return all(o["area"] > 0 and o["patches"] / (o["area"] / spacing**2) > MERGE_ABOVE_TRIANGLES_PER_TEXEL for o in objects)


def fit_clustered(rows: list[dict], estimates) -> dict[str, float]:
    """The bakes whose every object is solved on clustered elements: the elements per area over the
    spacing squared with the least worst relative error (the harmonic mean of the extremes), and
    the lightmap's texels beyond its area over the texel size squared, per patch, by relative least
    squares."""
    points, design, target = [], [], []
    for row in rows:
        if not _clustered(row):
            continue
        objects, spacing = row["stats"]["objects"], row["spacing"]
        cells = [o["area"] / spacing**2 for o in objects]
        texels = row["actual"]["texels"]
        by_area = sum(o["area"] / (row["texel_size"] / o.get("lightmap_scale", 1.0)) ** 2 for o in objects)
        points.append(row["actual"]["elements"] / sum(cells))
        design.append(sum(o["patches"] for o in objects) / texels)
        target.append(1.0 - by_area / texels)
    chart = float(np.dot(design, target) / np.dot(design, design))
    return {"clustered_elements": 2 / (1 / min(points) + 1 / max(points)), "chart_texels": chart, "bakes": len(points)}


def _relative_fit(columns: dict[str, list[float]], target: list[float]) -> dict[str, float]:
    """Non-negative costs per unit of the named columns that minimise the relative error on `target`."""
    design, target = np.array(list(columns.values()), dtype=float).T, np.array(target, dtype=float)
    weights = 1.0 / target
    scale = design.max(axis=0)
    scale[scale == 0] = 1.0
    solution = nonnegative_least_squares(design / scale * weights[:, None], target * weights)
    return dict(zip(columns, (solution / scale).tolist()))


def fit_costs(rows: list[dict], costs) -> dict[str, float]:
    """costs.py's seconds per unit, each phase fitted to the seconds the report gives it: the direct
    light to its receivers, rays and receivers x emitting faces; the dense solve to a start (setting
    up the factors and the solve, whatever the size), its element pairs, elements and stand-ins
    (every element of a bake whose every object is clustered), the gathers' share GATHERS x
    SECONDS_PER_ENTRY per pair taken as given; writing textures to its texels, the
    images' pixels and the patches (their seams); and the preparation to what is left of the
    operator's wall time (non-negative least squares on the relative error). The hierarchy's
    SECONDS_PER_LINK is not fitted here: no bake here passes the dense limit."""
    receivers = [row["actual"]["texels"] or row["actual"]["elements"] for row in rows]
    rays = [r * row["actual"]["rays_per_receiver"] for r, row in zip(receivers, rows)]
    emitting = [r * row["actual"].get("emitting_faces", 0) for r, row in zip(receivers, rows)]
    direct = _relative_fit({"SECONDS_PER_RECEIVER": receivers, "SECONDS_PER_RAY": rays, "SECONDS_PER_EMITTING_FACE": emitting},
                           [row["engine_seconds"]["direct"] for row in rows])
    dense = [row for row in rows if row["actual"]["elements"] <= costs.DENSE_UP_TO]
    gathers = costs.GATHERS * costs.SECONDS_PER_ENTRY
    pair = _relative_fit({"start": [1.0] * len(dense), "pairs": [0.5 * row["actual"]["elements"] ** 2 for row in dense],
                          "elements": [row["actual"]["elements"] for row in dense],
                          "stand_ins": [row["actual"]["elements"] if _clustered(row) else 0 for row in dense]},
                         [max(row["engine_seconds"]["solve"] - gathers * row["actual"]["elements"] ** 2, 1e-3) for row in dense])
    write = _relative_fit({"SECONDS_PER_TEXEL": receivers, "SECONDS_PER_PIXEL": [row["pixels"] for row in rows],
                           "SECONDS_PER_SEAM_PATCH": [row["actual"]["patches"] for row in rows]},
                          [row["engine_seconds"]["textures"] for row in rows])
    fitted = {**direct, "SECONDS_TO_SOLVE": pair["start"], "SECONDS_PER_PAIR": pair["pairs"], "SECONDS_PER_SOLVED_ELEMENT": pair["elements"],
              "SECONDS_PER_STAND_IN": pair["stand_ins"], **write}
    left = [row["seconds"] - sum(row["engine_seconds"][phase] for phase in ("direct", "solve", "textures")) for row in rows]
    patches = [row["actual"]["patches"] for row in rows]
    preparing = _relative_fit({"SECONDS_TO_START": [1.0] * len(rows), "SECONDS_PER_PATCH": patches,
                               "SECONDS_PER_PATCH_PAIR": [p * p if p <= costs.REACHABILITY_PATCH_LIMIT else 0.0 for p in patches],
                               "SECONDS_PER_ELEMENT": [row["actual"]["elements"] for row in rows]}, left)
    return {**preparing, **fitted}


def nonnegative_least_squares(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """min |a x - b| with x >= 0, by dropping the most negative coefficient until none is left."""
    free = np.ones(a.shape[1], dtype=bool)
    while True:
        x = np.zeros(a.shape[1])
        x[free] = np.linalg.lstsq(a[:, free], b, rcond=None)[0]
        if (x >= 0).all():
            return x
        free[np.argmin(x)] = False


def score(rows: list[dict], estimates) -> list[dict]:
    """Each bake's estimate as a user meets it: the counts, and the time from the bakes before it."""
    throughput = estimates.Throughput(None)
    table = []
    for row in rows:
        stats = row["stats"]
        stats = estimates.SceneStats(tuple(estimates.ObjectStats(**o) for o in stats["objects"]), stats["lamps"], stats["sky"])
        estimated = estimates.estimate_counts(stats, row["spacing"], row["texel_size"])
        actual = estimates.Counts(**row["actual"])
        low, high = throughput.seconds(estimated)
        table.append({
            "scene": row["scene"], "quality": row["quality"],
            "points": (estimated.elements, actual.elements), "texels": (estimated.texels, actual.texels),
            "estimated": estimated.__dict__,
            "seconds": (low, high, row["seconds"]),
            "points_error": estimated.elements / actual.elements - 1,
            "texels_error": estimated.texels / actual.texels - 1 if actual.texels else None,
            "model_error": estimates.model_seconds(estimated) * (statistics_median(throughput.ratios) or 1.0) / row["seconds"] - 1,
            "within": low <= row["seconds"] <= high if low < high else abs(low / row["seconds"] - 1) <= 0.3,
            "range": low < high,
        })
        throughput.record(actual, row["seconds"])
    return table


def statistics_median(values):
    return float(np.median(values)) if values else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--rows", help="reuse the bakes of an earlier --out instead of baking")
    args = parser.parse_args()
    if args.one:
        print("ROW " + json.dumps(bake_one(*args.one)), flush=True)
        os._exit(0)  # the bpy module's own exit is slow and noisy
    out = Path(args.out or (Path(tempfile.gettempdir()) / "estimates_quick.json" if args.quick else RESULTS / "estimates.json"))
    from radiosity_addon import estimates

    if args.rows:
        rows = json.loads(Path(args.rows).read_text())["bakes"]
    else:
        rows = []
        for name, quality in cases(args.quick):
            done = subprocess.run([sys.executable, "-m", __spec__.name, "--one", name, quality], capture_output=True, text=True, cwd=ROOT,
                                  env=dict(os.environ, BLENDER_USER_RESOURCES=tempfile.mkdtemp(prefix="estimates_")))
            line = next((text for text in done.stdout.splitlines() if text.startswith("ROW ")), None)
            if line is None:
                raise SystemExit(f"{name} {quality} failed: {done.stderr[-2000:]}")
            rows.append(json.loads(line[4:]))
            print(f"{name} {quality}: {rows[-1]['actual']} in {rows[-1]['seconds']:.1f} s", flush=True)
    from radiosity_addon import costs as cost_model

    costs, clustered = fit_costs(rows, cost_model), fit_clustered(rows, estimates)
    # the table scores the fitted model (costs.py carries it, to its rounding)
    for name, value in costs.items():
        setattr(cost_model, name, value)
    estimates.MERGED_ELEMENTS = round(clustered["clustered_elements"], 2)
    estimates.CHART_TEXELS = round(clustered["chart_texels"], 2)
    table = score(rows, estimates)
    within = sum(r["within"] for r in table)
    results.write(out, {"costs": costs, "clustered": clustered, "bakes": rows, "table": table,
                        "time_within_30_percent": within, "bakes_scored": len(table)}, results.command_line(__spec__.name),
                  indent=2)
    print("fitted costs (costs.py): " + ", ".join(f"{name} = {value:.3g}" for name, value in costs.items()))
    print(f"fitted on the clustered bakes: {clustered}")
    print("| scene | preset | points est / real | texels est / real | time est | real | |")
    for r in table:
        low, high, real = r["seconds"]
        shown = f"{low:.1f}-{high:.1f} s" if r["range"] else f"{low:.1f} s"
        print(f"| {r['scene']} | {r['quality'].title()} | {r['points'][0]:,} / {r['points'][1]:,} ({100 * r['points_error']:+.0f}%) "
              f"| {r['texels'][0]:,} / {r['texels'][1]:,} | {shown} | {real:.1f} s | {'ok' if r['within'] else 'off'} |")
    ranges = sum(r["range"] for r in table)
    print(f"time within 30% (one number) or inside the range shown: {within} of {len(table)} ({ranges} ranges); "
          f"written to {out}")


if __name__ == "__main__":
    main()
