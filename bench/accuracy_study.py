"""What accuracy costs in time, ours next to Cycles. One command:

    .venv/bin/python -m bench.accuracy_study            # full study, ~45 min on 2 cores; writes bench/results/, docs/
    .venv/bin/python -m bench.accuracy_study --quick    # smoke run of every step, under a minute; writes out/accuracy-quick/
    .venv/bin/python -m bench.accuracy_study --scenes doorway   # measure one reference scene again
    .venv/bin/python -m bench.accuracy_study --replot   # tables, summary and plots again from bench/results/accuracy.json

A full run writes its results into bench/results/ and its summary and plots into docs/, or all of
them into --out; a --quick run never writes either (default out/accuracy-quick/), so the committed
results stay what the full study measured.

Writes bench/results/accuracy.csv (one row per scene x method x setting), accuracy_reference.csv
(the Cycles references of each reference scene and spacing, and their noise), accuracy_ratio.csv
(per reference scene, time to reach each error level, ours vs Cycles), accuracy.json (the same, with
the run configuration, stamped, naming the tables and plots), and docs/accuracy_summary.md and the
plots docs/accuracy_rmse.png (relative RMSE of every scene), docs/accuracy_cornell.png and
docs/accuracy_doorway.png (every metric of one reference scene).

Scenes and truth:
- parallel / perpendicular unit squares (radiosity_addon.scenes), E = 1, rho = 0.5: exact texel truth
  rho E <F_Lambert(point -> emitter)> averaged over each receiver texel (4 x 4 Gauss-Legendre), only
  receiver texels scored (the emitter's texels are E / pi exactly in both).
- furnace cube, rho = 0.5, E = 1: every texel's truth is E / (1 - rho) / pi; once with the hand-made
  per-face UVs (exact_uv) and once with the xatlas atlas the product uses.
- reference scenes (REFERENCE_SCENES), each at its own spacings: the Cornell box
  (radiosity_addon.scenes.cornell_box) and two rooms lit through a doorway (scenes.doorway_rooms:
  the light in one room, the other lit only through the door in a 0.1-thick wall). Truth is Cycles, baked into the engine's own
  lightmap UVs (bench/cycles_ref.py) at --ref-samples with two seeds, the second through the
  point-mirrored UV layout so texels centred on chart borders are covered too; the reference is their
  mean (where both have the texel) plus E / pi on the light's texels. Its noise is estimated from the
  two seeds: sigma = RMS(A - B) / sqrt(2) per bake, and the reference's own RMS noise (the floor) is
  sigma / sqrt(2) where both bakes cover a texel and sigma where one does. At every spacing ours
  bakes at each threshold, once with visibility off, and once on the cluster links (solver's
  "hierarchical" method forced, variant "..., cluster links"), so its curve sits beside the dense one.

Texels scored: those our VPLs own (VPL texel >= 0, recomputed with sampling.place_elements from the
lightmap's UVs, which is exactly what the bake did), never the dilated ones; on the reference scenes,
also covered by the reference. Metrics: see bench/truth.py (rmse, rel_rmse = rmse / mean truth, p95_rel,
mean_rel = error of the area-weighted mean luminance). Wall time = median of --runs runs of the whole
call (our `bake()`, Cycles' `bpy.ops.object.bake`) in this process.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from bench import results
from bench.results import DOCS, RESULTS, ROOT
from bench.truth import lambert_polygon, metrics, texel_average
from radiosity_addon.bake import bake
from radiosity_addon.elements.sampling import place_elements
from radiosity_addon.scene import Surface
from radiosity_addon.scenes import cornell_box, doorway_rooms, furnace_cube, parallel_squares, perpendicular_squares
from radiosity_addon.settings import BakeSettings
from radiosity_addon.solvers import solver

QUICK_OUT = ROOT / "out" / "accuracy-quick"  # where --quick writes (out/ is git-ignored)
# Scenes whose truth is Cycles: name -> (factory, title).
REFERENCE_SCENES = {"cornell": (cornell_box, "Cornell box"), "doorway": (doorway_rooms, "Two rooms lit through a doorway")}
EMITTER_SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64)


def log(message: str) -> None:
    print(message, flush=True)


def texels_of(surface: Surface, lightmap, index: int):
    """The VPLs the bake placed on this surface (same UVs, same code), restricted to texel owners."""
    sampled = Surface(surface.name, surface.positions, surface.patch_corners, np.minimum(surface.reflectance, 0.999),
                      surface.emission, lightmap.uv, (lightmap.width, lightmap.height))
    elements = place_elements(sampled, index)
    keep = elements.texel >= 0
    return {name: getattr(elements, name)[keep] for name in ("texel", "area", "emission", "footprint", "normal", "position")}


def our_values(lightmap, texel: np.ndarray) -> np.ndarray:
    return lightmap.pixels.reshape(-1, 4)[texel, :3].astype(np.float64)


def run_ours(scene_factory, settings: BakeSettings, runs: int, method: str = "auto"):
    """Bake `runs` times; returns (first result, median wall seconds, all walls). method
    "hierarchical" solves on the cluster links whatever the VPL count (solver.DENSE_UP_TO = 0)."""
    walls, first = [], None
    dense_up_to = solver.DENSE_UP_TO
    solver.DENSE_UP_TO = 0 if method == "hierarchical" else dense_up_to
    try:
        for _ in range(runs):
            scene = scene_factory()
            start = time.perf_counter()
            result = bake(scene, settings)
            walls.append(time.perf_counter() - start)
            first = first or result
    finally:
        solver.DENSE_UP_TO = dense_up_to
    return first, statistics.median(walls), walls


def our_row(scene_name: str, variant: str, settings: BakeSettings, result, wall: float, walls, err: dict) -> dict:
    r = result.report
    occlusion = next((e.enabled for e in r.effects if e.name == "occlusion"), None)
    return {
        "scene": scene_name, "method": "ours", "variant": variant, "spacing": settings.spacing,
        "threshold": settings.threshold, "visibility": settings.visibility, "occlusion_simulated": occlusion,
        "samples": "", "seconds": wall, "seconds_runs": " ".join(f"{w:.3f}" for w in walls),
        "vpls": r.vpl_count, "shots": r.shots, "gathers": r.gathers, "rays": r.rays_cast, "residual": r.residual, **err,
    }


# ---------------------------------------------------------------- analytic pairs and furnace


def study_pairs(cfg, rows: list) -> None:
    for name, factory in (("parallel", parallel_squares), ("perpendicular", perpendicular_squares)):
        for spacing in cfg.pair_spacings:
            for visibility in ("off", "on"):
                settings = BakeSettings(spacing=spacing, threshold=1e-3, visibility=visibility)
                make = partial(factory, spacing=spacing, emission=1.0, reflectance=0.5)
                result, wall, walls = run_ours(make, settings, cfg.runs)
                scene = make()
                t = texels_of(scene.surfaces[1], result.lightmaps[1], 1)
                factor = texel_average(t["footprint"][:, :4], t["normal"], lambda p, n: lambert_polygon(p, n, EMITTER_SQUARE))
                truth = np.repeat((0.5 * 1.0 * factor / np.pi)[:, None], 3, axis=1)
                err = metrics(our_values(result.lightmaps[1], t["texel"]), truth, t["area"])
                rows.append(our_row(name, f"visibility {visibility}", settings, result, wall, walls, err))
                log(f"  {name:13s} spacing {spacing:.4g} vis {visibility:3s}: {wall:7.3f} s  rel_rmse {err['rel_rmse']:.2e}  p95 {err['p95_rel']:.2e}  mean {err['mean_rel']:.2e}")


def study_furnace(cfg, rows: list) -> None:
    rho, emission = 0.5, 1.0
    value = emission / (1.0 - rho) / np.pi
    for exact_uv in (True, False):
        for spacing in cfg.furnace_spacings:
            combos = [(th, "auto") for th in cfg.thresholds] + ([(1e-3, "on")] if exact_uv else [])
            for threshold, visibility in combos:
                settings = BakeSettings(spacing=spacing, threshold=threshold, visibility=visibility)
                make = partial(furnace_cube, rho, emission, spacing, exact_uv=exact_uv)
                result, wall, walls = run_ours(make, settings, cfg.runs)
                scene = make()
                ours, area = [], []
                for k, (surface, lightmap) in enumerate(zip(scene.surfaces, result.lightmaps)):
                    t = texels_of(surface, lightmap, k)
                    ours.append(our_values(lightmap, t["texel"]))
                    area.append(t["area"])
                ours = np.concatenate(ours)
                err = metrics(ours, np.full_like(ours, value), np.concatenate(area))
                variant = ("exact UVs" if exact_uv else "xatlas UVs") + f", threshold {threshold:g}" + (", visibility on" if visibility == "on" else "")
                rows.append(our_row("furnace", variant, settings, result, wall, walls, err))
                log(f"  furnace {variant:38s} spacing {spacing:.4g}: {wall:7.3f} s  rel_rmse {err['rel_rmse']:.2e}  p95 {err['p95_rel']:.2e}  mean {err['mean_rel']:.2e}")


# ---------------------------------------------------------------- reference scenes against Cycles


def bake_ours_at(factory, spacing: float, cfg) -> dict:
    """Our bakes of one scene at one spacing, every threshold with visibility on plus one with it off
    and one on the cluster links: {(threshold, visibility, method): (settings, first result, median
    wall, walls)}, all on the same UVs."""
    combos = [(th, "on", "auto") for th in cfg.thresholds] + [(1e-3, "off", "auto"), (1e-3, "on", "hierarchical")]
    results = {}
    for threshold, visibility, method in combos:
        settings = BakeSettings(spacing=spacing, threshold=threshold, visibility=visibility)
        results[(threshold, visibility, method)] = (settings,) + run_ours(factory, settings, cfg.runs, method)
    lightmaps = next(iter(results.values()))[1].lightmaps
    for _, result, _, _ in results.values():
        for a, b in zip(lightmaps, result.lightmaps):
            assert a.width == b.width and a.height == b.height and np.array_equal(a.uv, b.uv), "xatlas not deterministic"
    return results


def cycles_reference(baker, texels: list, ref_samples: int) -> dict:
    """Two Cycles bakes at `ref_samples` (plain and mirrored UV layout, different seeds), merged per
    texel, with the noise estimate of the docstring. Returns the scored texels' truth and area, the
    masks, the floors and the bake times."""
    from bench.cycles_ref import SENTINEL

    baker.bake(1, seed=0)  # warm-up: first bake compiles kernels and builds caches
    ref_a, sec_a = baker.bake(ref_samples, seed=1)
    ref_b, sec_b = baker.bake(ref_samples, seed=2, mirror=True)
    ref, cover, var_weight, diffs, in_a = [], [], [], [], []
    for t, a_img, b_img in zip(texels, ref_a, ref_b):
        a = a_img.reshape(-1, 3)[t["texel"]]
        b = b_img.reshape(-1, 3)[t["texel"]]
        has_a = (a > SENTINEL / 2).all(axis=1)
        has_b = (b > SENTINEL / 2).all(axis=1)
        both = has_a & has_b
        value = np.where(both[:, None], 0.5 * (a + b), np.where(has_a[:, None], a, b))
        ref.append(value + t["emission"] / np.pi)
        cover.append(has_a | has_b)
        in_a.append(has_a)
        var_weight.append(np.where(both, 0.5, 1.0))
        diffs.append((a - b)[both])
    diffs = np.concatenate(diffs)
    sigma = float(np.sqrt(np.mean(diffs**2) / 2.0))  # RMS noise of one reference bake
    cover_all = np.concatenate(cover)
    weight = np.concatenate(var_weight)[cover_all]
    # Texels Cycles bakes itself through the plain layout (the rest it fills from neighbours with
    # its margin): scored separately, for both methods, to show what the border texels cost.
    inner = np.concatenate(in_a)[cover_all]
    return {
        "truth": np.concatenate(ref)[cover_all], "area": np.concatenate([t["area"] for t in texels])[cover_all],
        "cover": cover_all, "inner": inner, "sigma": sigma, "both_count": int(len(diffs)),
        "floor": float(sigma * np.sqrt(np.mean(weight))),  # RMS noise of the averaged reference
        "floor_inner": float(sigma * np.sqrt(np.mean(weight[inner]))), "seconds": 0.5 * (sec_a + sec_b),
    }


def reference_scores(ref: dict, values: np.ndarray) -> dict:
    """Metrics of per-texel values (already restricted to the scored texels) against the reference,
    over all scored texels and (inner_*) over those Cycles bakes itself."""
    truth, area, inner = ref["truth"], ref["area"], ref["inner"]
    err = metrics(values, truth, area, ref["floor"])
    inner_err = metrics(values[inner], truth[inner], area[inner], ref["floor_inner"])
    err.update({f"inner_{k}": v for k, v in inner_err.items()})
    return err


def reference_row(scene_name: str, spacing: float, ref: dict, ref_samples: int) -> dict:
    truth, owned, scored = ref["truth"], int(len(ref["cover"])), int(ref["cover"].sum())
    return {
        "scene": scene_name, "spacing": spacing, "ref_samples": ref_samples, "seconds_per_bake": ref["seconds"],
        "texels_owned": owned, "texels_scored": scored, "texels_missed_by_both_bakes": owned - scored,
        "texels_in_both_bakes": ref["both_count"], "texels_in_plain_bake": int(ref["inner"].sum()),
        "noise_one_bake_rmse": ref["sigma"], "floor_rmse": ref["floor"], "mean_truth": float(truth.mean()),
        "rel_noise_one_bake": ref["sigma"] / float(truth.mean()), "rel_floor": ref["floor"] / float(truth.mean()),
        "inner_rel_floor": ref["floor_inner"] / float(truth[ref["inner"]].mean()),
    }


def study_reference(cfg, scene_name: str, factory, spacings: list, rows: list, ref_rows: list) -> None:
    """One scene whose truth is Cycles: per spacing, our bakes first (their UVs define the texels),
    then the reference into those UVs, then Cycles as a competitor at each sample count."""
    from bench.cycles_ref import CyclesBaker

    for spacing in spacings:
        log(f"  {scene_name} spacing {spacing:g}")
        ours_results = bake_ours_at(factory, spacing, cfg)
        scene = factory()
        lightmaps = next(iter(ours_results.values()))[1].lightmaps
        texels = [texels_of(s, lm, k) for k, (s, lm) in enumerate(zip(scene.surfaces, lightmaps))]
        baker = CyclesBaker(scene, lightmaps)
        ref = cycles_reference(baker, texels, cfg.ref_samples)
        ref_rows.append(reference_row(scene_name, spacing, ref, cfg.ref_samples))
        mean = float(ref["truth"].mean())
        log(f"    reference {cfg.ref_samples} samples x 2: {ref['seconds']:.1f} s per bake; {int(ref['cover'].sum())}/{len(ref['cover'])} owned texels covered; "
            f"noise per bake {ref['sigma'] / mean:.2%}, floor {ref['floor'] / mean:.2%} of the mean")

        for (threshold, visibility, method), (settings, result, wall, walls) in ours_results.items():
            values = np.concatenate([our_values(lm, t["texel"]) for lm, t in zip(result.lightmaps, texels)])[ref["cover"]]
            err = reference_scores(ref, values)
            variant = f"threshold {threshold:g}" + (", visibility off" if visibility == "off" else "") + (", cluster links" if method == "hierarchical" else "")
            rows.append(our_row(scene_name, variant, settings, result, wall, walls, err))
            log(f"    ours   {variant:28s}: {wall:7.2f} s  VPLs {result.report.vpl_count:6d} {result.report.solve_summary():>12s}  rel_rmse {err['rel_rmse']:.2e} (inner {err['inner_rel_rmse']:.2e})  p95 {err['p95_rel']:.2e}  mean {err['mean_rel']:.2e}")

        for samples in cfg.cycles_samples:
            walls, errs = [], []
            for run in range(cfg.runs):
                images, seconds = baker.bake(samples, seed=100 + run, margin=2)
                walls.append(seconds)
                values = np.concatenate([img.reshape(-1, 3)[t["texel"]] + t["emission"] / np.pi for img, t in zip(images, texels)])
                errs.append(reference_scores(ref, values[ref["cover"]]))
            err = {k: statistics.median(e[k] for e in errs) for k in errs[0]}
            rows.append({
                "scene": scene_name, "method": "cycles", "variant": f"spacing {spacing:g}", "spacing": spacing,
                "threshold": "", "visibility": "", "occlusion_simulated": True, "samples": samples,
                "seconds": statistics.median(walls), "seconds_runs": " ".join(f"{w:.3f}" for w in walls),
                "vpls": "", "shots": "", "gathers": "", "rays": "", "residual": "", **err,
            })
            log(f"    cycles {samples:5d} samples{'':15s}: {statistics.median(walls):7.2f} s  rel_rmse {err['rel_rmse']:.2e} (inner {err['inner_rel_rmse']:.2e})  p95 {err['p95_rel']:.2e}  mean {err['mean_rel']:.2e}")


# ---------------------------------------------------------------- ratio table and plots


def pareto(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """(time, error) points -> the lower-left front, sorted by time, errors strictly falling."""
    front = []
    for t, e in sorted(points):
        if not front or e < front[-1][1]:
            front.append((t, e))
    return front


def time_to_reach(front: list[tuple[float, float]], level: float) -> float | None:
    """Time at which the front first reaches `level`, by straight lines between its points in
    log(time)-log(error); None if it never does. A level the fastest point already beats costs that
    point's time (an upper bound: nothing cheaper was measured)."""
    if not front or level < front[-1][1]:
        return None
    if level >= front[0][1]:
        return front[0][0]  # an upper bound (see `reached_by_fastest`)
    for (t0, e0), (t1, e1) in zip(front, front[1:]):
        if e1 <= level <= e0:
            f = (math.log(level) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0)))
    return None


def ratio_table(rows: list, scene: str, metric: str, levels: list[float]) -> list[dict]:
    members_of_scene = [r for r in rows if r["scene"] == scene and r.get("visibility") != "off"]
    groups = {"all spacings": members_of_scene}
    for spacing in sorted({r["spacing"] for r in members_of_scene}):
        groups[f"spacing {spacing:g}"] = [r for r in members_of_scene if r["spacing"] == spacing]
    table = []
    for group, members in groups.items():
        ours = pareto([(r["seconds"], r[metric]) for r in members if r["method"] == "ours"])
        cyc = pareto([(r["seconds"], r[metric]) for r in members if r["method"] == "cycles"])
        for level in levels:
            a, b = time_to_reach(ours, level), time_to_reach(cyc, level)
            table.append({"scene": scene, "texels": group, "metric": metric, "error_level": level, "ours_seconds": a, "cycles_seconds": b,
                          "cycles_over_ours": (b / a) if a and b else None,
                          "ours_upper_bound": bool(ours and level >= ours[0][1]),
                          "cycles_upper_bound": bool(cyc and level >= cyc[0][1])})
    return table


REFERENCE_METRICS = (
    ("rel_rmse", "relative RMSE, all texels we own"), ("inner_rel_rmse", "relative RMSE, texels Cycles bakes itself"),
    ("p95_rel", "95th percentile of per-texel relative error"), ("mean_rel", "relative error of the area-weighted mean"),
)


def _log_axes(ax, ylabel: str) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time, s (median of runs)")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def plots(rows: list, ref_rows: list, out_dir: Path) -> list[Path]:
    """accuracy_rmse.png: relative RMSE vs time for every scene, one panel each;
    accuracy_<scene>.png per reference scene: the four metrics against its Cycles reference.
    Returns the pictures drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference_scenes = [name for name in REFERENCE_SCENES if any(r["scene"] == name for r in rows)]
    panels = 2 + len(reference_scenes)
    grid = (1, panels) if panels <= 3 else (2, (panels + 1) // 2)
    fig, axes = plt.subplots(*grid, figsize=(7 * grid[1], 5.6 * grid[0]), squeeze=False)
    axes = axes.ravel()
    ax = axes[0]
    for scene, colour in (("parallel", "tab:blue"), ("perpendicular", "tab:orange")):
        for vis, style in (("off", "-"), ("on", "--")):
            pts = sorted((r["seconds"], r["rel_rmse"], r["spacing"]) for r in rows if r["scene"] == scene and r["visibility"] == vis)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], style, marker="o", color=colour, label=f"{scene}, visibility {vis}")
                if vis == "off":
                    for t, e, s in pts:
                        ax.annotate(f"h=1/{round(1 / s)}", (t, e), textcoords="offset points", xytext=(4, 4), fontsize=7, color=colour)
    ax.set_title("Analytic unit-square pairs (exact truth)")
    ax = axes[1]
    furnace = [r for r in rows if r["scene"] == "furnace"]
    variants = sorted({r["variant"] for r in furnace})
    cmap = plt.get_cmap("viridis")
    for k, variant in enumerate(variants):
        pts = sorted((r["seconds"], r["rel_rmse"], r["spacing"]) for r in furnace if r["variant"] == variant)
        style = "-" if variant.startswith("exact") else ":"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], style, marker="o", color=cmap(k / max(len(variants) - 1, 1)), label=variant)
    ax.set_title("Furnace cube, rho 0.5 (exact truth)")
    for ax, scene in zip(axes[2:], reference_scenes):
        _reference_axes(ax, rows, ref_rows, scene, "rel_rmse", plt)
        ax.set_title(f"{REFERENCE_SCENES[scene][1]} vs Cycles reference")
    for ax in axes:
        _log_axes(ax, "relative RMSE over texels")
    fig.suptitle("Error vs time: radiosity baker (ours) and Cycles' Diffuse bake (log-log)")
    fig.tight_layout()
    drawn = [out_dir / "accuracy_rmse.png"]
    fig.savefig(drawn[-1], dpi=110)
    plt.close(fig)

    for scene in reference_scenes:
        fig, axes = plt.subplots(2, 2, figsize=(14, 11))
        for ax, (metric, label) in zip(axes.ravel(), REFERENCE_METRICS):
            ax.set_title(label)
            _reference_axes(ax, rows, ref_rows, scene, metric, plt, _baseline_rows())
            _log_axes(ax, label)
        fig.suptitle(f"{REFERENCE_SCENES[scene][1]}, error vs wall time (log-log): ours, one line per threshold, points = spacings h;\n"
                     "Cycles Diffuse bake, one line per spacing, points = samples per texel")
        fig.tight_layout()
        drawn.append(out_dir / f"accuracy_{scene}.png")
        fig.savefig(drawn[-1], dpi=110)
        plt.close(fig)
    return drawn


def _baseline_rows() -> list:
    """The baseline engine's rows (bench/results/accuracy_baseline.json: plain progressive shooting
    with per-shooter factors, same scenes and references), drawn for comparison."""
    path = RESULTS / "accuracy_baseline.json"
    return json.loads(path.read_text())["rows"] if path.exists() else []


def _reference_axes(ax, rows, ref_rows, scene, metric, plt, baseline=()) -> None:
    members = [r for r in rows if r["scene"] == scene]
    before = sorted((r["seconds"], r[metric]) for r in baseline if r["scene"] == scene and metric in r)
    if before:
        ax.plot([p[0] for p in before], [p[1] for p in before], "-", marker="s", color="0.6",
                label="baseline: progressive shooting (accuracy_baseline.json), threshold 0.001")
    scene_refs = [r for r in ref_rows if r["scene"] == scene]
    spacings = sorted({r["spacing"] for r in members})
    reds = plt.get_cmap("autumn")
    blues = plt.get_cmap("winter")
    ours_variants = sorted({r["variant"] for r in members if r["method"] == "ours"})
    for k, variant in enumerate(ours_variants):
        pts = sorted((r["seconds"], r[metric], r["spacing"]) for r in members if r["method"] == "ours" and r["variant"] == variant)
        style = ":" if "visibility off" in variant else "-"
        ax.plot([p[0] for p in pts], [p[1] for p in pts], style, marker="s", color=reds(k / max(len(ours_variants), 1)), label=f"ours, {variant}")
        if k == 0:
            for t, e, s in pts:
                ax.annotate(f"h={s:g}", (t, e), textcoords="offset points", xytext=(4, -10), fontsize=7, color="darkred")
    for k, spacing in enumerate(spacings):
        colour = blues(k / max(len(spacings) - 1, 1))
        pts = sorted((r["seconds"], r[metric], r["samples"]) for r in members if r["method"] == "cycles" and r["spacing"] == spacing)
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "--", marker="^", color=colour, label=f"Cycles, h={spacing:g}")
            if k == len(spacings) - 1:
                for t, e, s in pts:
                    ax.annotate(f"{s} spp", (t, e), textcoords="offset points", xytext=(4, 4), fontsize=7, color=colour)
        if metric in ("rel_rmse", "inner_rel_rmse"):
            ref = next((r for r in scene_refs if r["spacing"] == spacing), None)
            if ref is not None:
                ax.axhline(ref["rel_floor" if metric == "rel_rmse" else "inner_rel_floor"], color=colour, lw=0.8, ls="-.", alpha=0.7)
    if metric in ("rel_rmse", "inner_rel_rmse") and scene_refs:
        ax.plot([], [], color="grey", lw=0.8, ls="-.", label="reference noise floor (per h)")


# ---------------------------------------------------------------- main


def write_csv(path: Path, rows: list) -> None:
    keys = []
    for row in rows:
        for key in row:
            if key not in keys:
                keys.append(key)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v)) for k, v in row.items()})

ERROR_LEVELS = {
    "rel_rmse": [0.2, 0.1, 0.05, 0.03, 0.02, 0.01],
    "inner_rel_rmse": [0.2, 0.1, 0.05, 0.03, 0.02, 0.01],
    "p95_rel": [0.5, 0.3, 0.2, 0.1, 0.05],
    "mean_rel": [0.1, 0.03, 0.01, 0.003],
}


def _fmt_seconds(value, bound=False) -> str:
    return "not reached" if value is None else (f"<= {value:.2f} s" if bound else f"{value:.2f} s")


def _fmt_ratio(ours, cycles, bound=False) -> str:
    if ours is None or cycles is None or bound:
        return "-"
    ratio = cycles / ours
    return f"ours {ratio:.1f}x faster" if ratio >= 1 else f"ours {1 / ratio:.1f}x slower"


RATIO_METRICS = (("rel_rmse", "relative RMSE, all texels"), ("inner_rel_rmse", "relative RMSE, inner texels"),
                 ("p95_rel", "95th-percentile relative error"), ("mean_rel", "error of the area-weighted mean"))


def _ratio_lines(table: list, scene: str) -> list[str]:
    lines = [f"## {REFERENCE_SCENES[scene][1]}: time to reach an error level, ours vs Cycles", ""]
    for metric, label in RATIO_METRICS:
        entries = [e for e in table if e["scene"] == scene and e["metric"] == metric and e["texels"] == "all spacings"]
        if not entries:
            continue
        lines += [f"### {label}", "", "| error | ours | Cycles | ratio |", "|---|---|---|---|"]
        for e in entries:
            lines.append(f"| {e['error_level']:.1%} | {_fmt_seconds(e['ours_seconds'], e['ours_upper_bound'])} | "
                         f"{_fmt_seconds(e['cycles_seconds'], e['cycles_upper_bound'])} | "
                         f"{_fmt_ratio(e['ours_seconds'], e['cycles_seconds'], e['ours_upper_bound'] and e['cycles_upper_bound'])}"
                         f"{' (one side a bound)' if e['ours_upper_bound'] != e['cycles_upper_bound'] and e['ours_seconds'] and e['cycles_seconds'] else ''} |")
        lines.append("")
    return lines


def _reference_lines(ref_rows: list) -> list[str]:
    lines = ["## References (Cycles, two seeds) and their noise", "",
             "| scene | spacing | samples x 2 | texels scored / owned | noise of one bake | floor (noise of the mean) | floor, inner texels |",
             "|---|---|---|---|---|---|---|"]
    for r in ref_rows:
        lines.append(f"| {r['scene']} | {r['spacing']:g} | {r['ref_samples']} | {r['texels_scored']} / {r['texels_owned']} | "
                     f"{r['rel_noise_one_bake']:.2%} | {r['rel_floor']:.2%} | {r['inner_rel_floor']:.2%} |")
    return lines + [""]


def _settings_lines(rows: list) -> list[str]:
    lines = ["## Every setting", "", "| scene | method | setting | spacing | s | VPLs | shots | gathers | rays | rel RMSE | p95 rel | mean rel |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        setting = r["variant"] + (f", {r['samples']} samples" if r["method"] == "cycles" else "")
        lines.append(f"| {r['scene']} | {r['method']} | {setting} | {r['spacing']:.4g} | {r['seconds']:.3f} | {r['vpls']} | {r['shots']} | {r.get('gathers', '')} | {r['rays']} | "
                     f"{r['rel_rmse']:.2e} | {r['p95_rel']:.2e} | {r['mean_rel']:.2e} |")
    return lines


def preset_fit(rows: list) -> dict:
    """What radiosity_addon/estimates.py holds, from the Cornell rows (ours, visibility on, the solve
    "auto" picks: not the forced cluster-links rows): the log-log least-squares line of wall seconds
    against VPLs, and each quality preset's measured relative RMSE and time relative to Draft (the
    row at its spacing and threshold)."""
    from radiosity_addon.estimates import PRESETS, STUDY_DIAGONAL

    cornell = [r for r in rows if r["scene"] == "cornell" and r["method"] == "ours" and r["visibility"] != "off"
               and "cluster links" not in r["variant"]]
    elements = np.array([float(r["vpls"]) for r in cornell])
    seconds = np.array([float(r["seconds"]) for r in cornell])
    slope, intercept = np.polyfit(np.log(elements / 1000.0), np.log(seconds), 1)
    measured = {}
    for p in PRESETS:
        spacing = STUDY_DIAGONAL / p.texels_per_diagonal
        row = next((r for r in cornell if abs(float(r["spacing"]) - spacing) <= 1e-6 * spacing and float(r["threshold"]) == p.threshold), None)
        if row is not None:  # a --quick run measures fewer spacings
            measured[p.key] = (float(row["rel_rmse"]), float(row["p95_rel"]), float(row["seconds"]))
    draft = measured["DRAFT"][2] if "DRAFT" in measured else float("nan")
    return {
        "seconds_at_1000": float(math.exp(intercept)), "seconds_exponent": float(slope), "largest_vpls": int(elements.max()),
        "presets": {key: {"measured_rmse": rmse, "measured_p95": p95, "relative_cost": t / draft, "seconds": t}
                    for key, (rmse, p95, t) in measured.items()},
    }


def _preset_lines(fit: dict) -> list[str]:
    lines = ["## Quality presets and the time estimate (radiosity_addon/estimates.py)", "",
             f"Whole-bake seconds ~ {fit['seconds_at_1000']:.3g} x (VPLs / 1000)^{fit['seconds_exponent']:.3g} on this machine.", "",
             "| preset | rel RMSE | p95 rel | seconds | x Draft |", "|---|---|---|---|---|"]
    for key, p in fit["presets"].items():
        lines.append(f"| {key} | {p['measured_rmse']:.2%} | {p['measured_p95']:.1%} | {p['seconds']:.2f} | {p['relative_cost']:.2f} |")
    return lines + [""]


def publish(data: dict, out: Path, pictures: Path) -> None:
    """Ratio tables, CSVs and the JSON (into `out`), plots and a Markdown summary (into `pictures`)
    from the measured rows."""
    rows, ref_rows = data["rows"], data["reference"]
    scenes = [name for name in REFERENCE_SCENES if any(r["scene"] == name for r in ref_rows)]
    table = [entry for scene in scenes for metric, levels in ERROR_LEVELS.items() for entry in ratio_table(rows, scene, metric, levels)]
    tables = [out / "accuracy.csv", out / "accuracy_reference.csv", out / "accuracy_ratio.csv"]
    for path, table_rows in zip(tables, (rows, ref_rows, table)):
        write_csv(path, table_rows)
    pictures.mkdir(parents=True, exist_ok=True)
    drawn = plots(rows, ref_rows, pictures)
    data = results.write(out / "accuracy.json", dict(data, ratio=table), data["command"], pictures=drawn, tables=tables,
                         default=str)
    lines = [
        "# Accuracy study summary (generated by bench/accuracy_study.py; do not edit)",
        "",
        f"Command `{data['command']}`, engine commit {data['engine_commit']}, {data.get('cpus')} CPUs, "
        f"study took {data.get('total_seconds', 0) / 60:.1f} min "
        f"(load average at the end {', '.join(f'{x:.1f}' for x in data.get('load_average_at_end', []))}).",
        "",
        "Ratio tables: each method's Pareto front over all its measured settings (ours: spacing x threshold with visibility on; "
        "Cycles: spacing x samples), time interpolated linearly in log(time)-log(error) between the two front "
        "points around the level; '<= t' = the fastest measured setting already beats the level (an upper bound); "
        "'not reached' = no measured setting got there. Error = relative RMSE over the "
        "texels we own (all), or over the texels Cycles bakes itself (inner: chart-border texels Cycles leaves to "
        "its margin fill are left out).",
        "",
    ]
    for scene in scenes:
        lines += _ratio_lines(table, scene)
    if "cornell" in scenes:
        lines += _preset_lines(preset_fit(rows))
    if ref_rows:
        lines += _reference_lines(ref_rows)
    lines += _settings_lines(rows)
    (pictures / "accuracy_summary.md").write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Accuracy vs time study, ours and Cycles (see module docstring)")
    parser.add_argument("--quick", action="store_true", help=f"small smoke run of every step, into {QUICK_OUT.relative_to(ROOT)}/ "
                                                             "unless --out says otherwise (never bench/results/ or docs/)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--ref-samples", type=int, default=8192)
    parser.add_argument("--out", type=Path, help="one folder for everything (default: bench/results/ and docs/; with "
                                                   "--quick out/accuracy-quick/)")
    parser.add_argument("--skip-references", action="store_true", help="only the scenes with exact truth (no Cycles)")
    parser.add_argument("--replot", action="store_true", help="only redo tables, summary and plots from <out>/accuracy.json")
    parser.add_argument("--scenes", help="comma-separated reference scenes to measure again; their rows in <out>/accuracy.json "
                                         "are replaced, all other rows kept")
    args = parser.parse_args(argv)
    pictures = args.out or (QUICK_OUT if args.quick else DOCS)
    if args.out is None:
        args.out = QUICK_OUT if args.quick else RESULTS
    if args.quick and args.out.resolve() in (RESULTS.resolve(), DOCS.resolve()):
        parser.error("--quick does not write bench/results/ or docs/: its rows would replace the full study's "
                     "(give another --out)")
    if args.replot:
        data = json.loads((args.out / "accuracy.json").read_text())
        publish(dict(data, command=data["command"] + "; then " + results.command_line(__spec__.name, argv)),
                args.out, pictures)
        return 0
    cfg = argparse.Namespace(
        runs=args.runs,
        pair_spacings=[1 / 4, 1 / 8, 1 / 16, 1 / 32],
        furnace_spacings=[1 / 4, 1 / 8, 1 / 16],
        thresholds=[1e-2, 1e-3, 1e-4],
        reference_spacings={"cornell": [0.2, 0.14, 0.1, 0.07, 0.05], "doorway": [0.25, 0.18, 0.13, 0.09]},
        cycles_samples=[4, 16, 64, 256, 1024, 4096],
        ref_samples=args.ref_samples,
    )
    if args.quick:
        cfg.runs, cfg.pair_spacings, cfg.furnace_spacings = 1, [1 / 4, 1 / 8], [1 / 4]
        cfg.thresholds, cfg.cycles_samples, cfg.ref_samples = [1e-2, 1e-3], [4, 16], 256
        cfg.reference_spacings = {name: spacings[:1] for name, spacings in cfg.reference_spacings.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    command = results.command_line(__spec__.name, argv)
    if args.scenes:
        again = [name.strip() for name in args.scenes.split(",")]
        unknown = sorted(set(again) - set(REFERENCE_SCENES))
        if unknown:
            parser.error(f"unknown scene(s) {', '.join(unknown)}; choose from {', '.join(REFERENCE_SCENES)}")
        previous = json.loads((args.out / "accuracy.json").read_text())
        rows = [r for r in previous["rows"] if r["scene"] not in again]
        ref_rows = [r for r in previous["reference"] if r["scene"] not in again]
        command = previous["command"] + "; then " + command
    else:
        again = [] if args.skip_references else list(REFERENCE_SCENES)
        previous, rows, ref_rows = {}, [], []
        log("analytic pairs")
        study_pairs(cfg, rows)
        log("furnace")
        study_furnace(cfg, rows)
    for name in again:
        factory, title = REFERENCE_SCENES[name]
        log(title)
        study_reference(cfg, name, factory, cfg.reference_spacings[name], rows, ref_rows)
    total = time.perf_counter() - started + previous.get("total_seconds", 0.0)
    data = {
        "command": command, "config": vars(cfg), "total_seconds": total, "cpus": os.cpu_count(),
        "engine_commit": results.commit(), "load_average_at_end": os.getloadavg(), "rows": rows, "reference": ref_rows,
    }
    publish(data, args.out, pictures)
    log(f"done in {total / 60:.1f} min; wrote {args.out}/accuracy*.csv and accuracy.json, {pictures}/accuracy_summary.md, "
        "accuracy_rmse.png, " + ", ".join(f"accuracy_{name}.png" for name in REFERENCE_SCENES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
