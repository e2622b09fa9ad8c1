"""Real assets: what a bake costs against the surface area over the spacing squared, and its light
against Cycles, on meshes nobody here modelled. One command:

    .venv/bin/python -m bench.real_assets ASSET...           # every asset, all four presets; ~40 min on 2 cores
    .venv/bin/python -m bench.real_assets --quick [ASSET]    # one asset (default: the room), Draft, few
                                                             # samples; writes out/real-assets-quick/, never docs/

ASSET is a glTF file imported with Blender's own importer (`bpy.ops.import_scene.gltf`). The public
assets stay out of git; the ones measured in bench/results/real_assets.json are
- `sponza_s_lod4.glb`, a decimated Crytek Sponza (187k triangles, one mesh without material,
  inside-out), in the GitHub repository nakamura196/3d-progressive-loading-react;
- `DamagedHelmet.glb` (15k triangles, textured metal), complete in the GitHub repository vilbeyli/VQModels;
- `Lantern/Lantern.gltf` (three meshes, a thin chain), from Khronos' glTF sample assets.
A furnished room built here in code (walls with a window, table, chairs, shelves, a box sofa,
smooth-shaded curved objects; about 3k faces) is always measured too, so the benchmark runs without them.

Each asset is set up once (import; grey diffuse material on meshes without one; a sun and a sky for
Sponza, the helmet and the lantern, the room's own sun, sky and ceiling lamp; a camera), read into an
engine Scene with the extension's own scene reader (operators/scene_io.read_scene), and then:
- Cost: one bake per quality preset (radiosity_addon/estimates.py PRESETS, spacing = the panel's scene
  diagonal / texels_per_diagonal), each in its own process: triangles, lightmap charts (connected
  pieces of the lightmap UVs the bake returns), solve elements (report.vpl_count), texels
  (report.texel_count, or the elements when every texel is one), area / spacing^2, wall time and peak
  resident memory (os.wait4's rusage of the child). Against the models behind them: the panel's point
  estimate (estimates.estimate_counts of the panel's scene statistics), its uncalibrated time
  estimate (estimates.model_seconds of those counts: the panel shows a range around it until it has
  timed bakes of its own), and the memory check's need (checks.check_scene) over the memory of a child that only
  loads the scene. And the share of the surface area whose lightmap texel (under each triangle's UV
  centroid) is black, or holds nothing at all: what renders black.
- Light: Cycles' Diffuse bake (bench/cycles_ref.py: the same albedos, every texture flattened to its
  value at each face's centroid in both bakes; our lightmap UVs; bounce and clamp limits lifted;
  margin 0 and a sentinel prefill, so only texels Cycles bakes itself count) of the scene as the engine
  bakes it (radiosity_addon.preparation.prepare: recentred, faces turned to the side the scene is on), twice (two
  seeds, same layout: its own noise), plus a direct-light-only bake. Scored over texels Cycles bakes
  itself whose eight neighbours it bakes too (chart borders excluded): ratio of mean luminance and
  texel relative RMSE (bench/truth.metrics), over all those texels and over the bounce-only ones
  (direct light under 1% of the texel's light). A diagnostic bake with every back side absorbing
  (the engine reflects light off front sides only; Cycles off both) gives the share of Cycles' light
  that one-sided reflection keeps.
- A picture: our bake rendered as scripts/bake.py renders it (Cycles, emission-only view of the bake)
  beside Cycles' path-traced render of the original scene, from the same camera.
Writes bench/results/real_assets.json (stamped) and docs/real_assets_<asset>.png and prints the table.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench import results
from bench.real_assets_scenes import LUMINANCE, SETUPS, asset_key, flattened, scene_from_plain
from bench.results import DOCS, RESULTS, ROOT

QUICK_OUT = ROOT / "out" / "real-assets-quick"  # out/ is git-ignored
PRESET_KEYS = ("DRAFT", "MEDIUM", "HIGH", "REFERENCE")


def log(message: str) -> None:
    print(message, flush=True)


def unlit_area(surface, lightmap) -> tuple[float, float]:
    """Surface area whose lightmap texel (the one under each triangle's UV centroid) holds nothing
    (alpha 0, not reached by the dilation either) and whose texel is black: what renders black."""
    tris, patch_of_tri = surface.triangles()
    corners = surface.positions[tris]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    uv = lightmap.uv[patch_of_tri[:, None], surface.triangle_corner_slots()].mean(axis=1)
    x = np.clip((uv[:, 0] * lightmap.width).astype(np.int64), 0, lightmap.width - 1)
    y = np.clip((uv[:, 1] * lightmap.height).astype(np.int64), 0, lightmap.height - 1)
    texel = lightmap.pixels[y, x]
    return float(area[texel[:, 3] <= 0].sum()), float(area[(texel[:, :3] @ LUMINANCE) <= 0].sum())


def lightmap_charts(surface, uv: np.ndarray) -> int:
    """Connected pieces of a surface's lightmap UVs: patches sharing a vertex at the same UV."""
    corners = surface.patch_corners
    live = corners >= 0
    patch = np.repeat(np.arange(len(corners)), 4).reshape(-1, 4)[live]
    texel = np.round(uv[live] * 2**20).astype(np.int64)
    key = np.stack([corners[live], texel[:, 0], texel[:, 1]], axis=1)
    _, node = np.unique(key, axis=0, return_inverse=True)
    node = node.reshape(-1)
    label = np.arange(len(corners))
    while True:  # each patch takes the smallest label of the corners it shares
        corner_label = np.full(int(node.max()) + 1, len(corners))
        np.minimum.at(corner_label, node, label[patch])
        updated = label.copy()
        np.minimum.at(updated, patch, corner_label[node])
        updated = updated[updated]
        if np.array_equal(updated, label):
            return int(len(np.unique(label)))
        label = updated


# ---------------------------------------------------------------- stages, each run in its own process


def run_stage(args: list[str], log_path: Path) -> tuple[dict, float, float]:
    """Run `-m bench.real_assets --stage ...` in a child; returns its RESULT, wall seconds, peak RSS (bytes)."""
    start = time.perf_counter()
    with log_path.open("a") as handle:
        child = subprocess.Popen([sys.executable, "-m", __spec__.name, *args], stdout=subprocess.PIPE,
                                 stderr=handle, text=True, cwd=ROOT)
        out = child.stdout.read()
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        handle.write(out)
    wall = time.perf_counter() - start
    lines = [line for line in out.splitlines() if line.startswith("RESULT ")]
    if child.returncode != 0 or not lines:
        raise RuntimeError(f"stage {' '.join(args[:2])} failed (exit {child.returncode}); see {log_path}")
    return json.loads(lines[-1][len("RESULT "):]), wall, usage.ru_maxrss * 1024.0


def stage_load(work: Path) -> dict:
    """Only load the scene: the resident memory every bake process starts from."""
    import radiosity_addon.bake  # noqa: F401  (the engine's imports, embreex and xatlas included)

    scene = scene_from_plain(pickle.loads((work / "scene.pkl").read_bytes())["scene"])
    return {"surfaces": len(scene.surfaces)}


def stage_bake(work: Path, key: str, flat: bool) -> dict:
    from radiosity_addon.bake import bake
    from radiosity_addon.estimates import preset
    from radiosity_addon.preparation.checks import BYTES_PER_ELEMENT, BYTES_PER_TEXEL, surface_area
    from radiosity_addon.settings import BakeSettings

    saved = pickle.loads((work / "scene.pkl").read_bytes())
    scene = scene_from_plain(saved["scene"])
    if flat:
        scene = flattened(scene)
    chosen = preset(key)
    spacing = chosen.spacing(saved["diagonal"])
    settings = BakeSettings(spacing=spacing, threshold=chosen.threshold)
    start = time.perf_counter()
    result = bake(scene, settings)
    seconds = time.perf_counter() - start
    report = result.report
    areas = [float(surface_area(s).sum()) for s in scene.surfaces]
    # The memory check's need (checks.check_scene): elements and an atlas of padded charts.
    atlas = sum(int(4 * a / spacing**2 + 64) for a in areas)
    need = sum(areas) / spacing**2 * BYTES_PER_ELEMENT + atlas * BYTES_PER_TEXEL
    lightmaps = [(lm.width, lm.height, lm.pixels, lm.uv) if lm is not None else None for lm in result.lightmaps]
    (work / f"bake_{key.lower()}{'_flat' if flat else ''}.pkl").write_bytes(pickle.dumps({"lightmaps": lightmaps}))
    charts = sum(lightmap_charts(s, lm.uv) for s, lm in zip(scene.surfaces, result.lightmaps) if lm is not None)
    unlit = np.array([unlit_area(s, lm) for s, lm in zip(scene.surfaces, result.lightmaps) if lm is not None]).sum(axis=0)
    return {"preset": key, "spacing": spacing, "threshold": chosen.threshold, "elements": report.vpl_count,
            "texels": report.texel_count or report.vpl_count, "two_level": bool(report.texel_count), "charts": charts,
            "engine_area": sum(areas), "empty_area_share": unlit[0] / sum(areas), "black_area_share": unlit[1] / sum(areas),
            "bake_seconds": seconds, "phases": report.seconds, "check_need_bytes": need,
            "solve": report.solve_summary(), "residual": report.residual, "notes": report.notes[:12],
            "effects": [e.describe() for e in report.effects]}


def main_stage(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--stage", required=True)
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--asset", default="")
    parser.add_argument("--preset", default="DRAFT")
    parser.add_argument("--flat", action="store_true")
    parser.add_argument("--samples", type=int, default=1024)
    parser.add_argument("--picture-samples", type=int, default=64)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if args.stage == "load":
        result = stage_load(args.work)
    elif args.stage == "bake":
        result = stage_bake(args.work, args.preset, args.flat)
    else:
        from bench import real_assets_blender as blender_side

        if args.stage == "setup":
            result = blender_side.stage_setup(args.asset, args.work)
        elif args.stage == "cycles":
            result = blender_side.stage_cycles(args.work, args.preset, args.flat, args.samples)
        elif args.stage == "picture":
            result = blender_side.stage_picture(args.work, args.preset, args.out, args.picture_samples)
        else:
            parser.error(f"unknown stage {args.stage}")
    print("RESULT " + json.dumps(result, default=float), flush=True)
    return 0


# ---------------------------------------------------------------- the benchmark


def measure_asset(path: str, work: Path, cfg: argparse.Namespace, pictures: Path) -> dict:
    from radiosity_addon.estimates import ObjectStats, SceneStats, estimate_counts, model_seconds

    name = asset_key(path)
    work.mkdir(parents=True, exist_ok=True)
    log_path = work / "stages.log"
    log(f"{name}: {path}")
    setup, setup_wall, _ = run_stage(["--stage", "setup", "--asset", path, "--work", str(work)], log_path)
    log(f"  {setup['triangles']:,} triangles in {setup['objects']} objects, area {setup['area']:.4g}, diagonal "
        f"{setup['diagonal']:.4g} (set up and read in {setup_wall:.0f} s); {len(setup['notes'])} reader notes")
    _, _, baseline = run_stage(["--stage", "load", "--work", str(work)], log_path)
    entry = {"asset": name, "path": path, **setup, "load_only_peak_bytes": baseline, "presets": [], "cycles": []}
    setting = SETUPS.get(name, {})
    for key in cfg.presets:
        bake, wall, peak = run_stage(["--stage", "bake", "--work", str(work), "--preset", key], log_path)
        per = setup["area"] / bake["spacing"] ** 2
        stats = pickle.loads((work / "scene.pkl").read_bytes())["stats"]
        stats = SceneStats(tuple(ObjectStats(**o) for o in stats["objects"]), stats["lamps"], stats["sky"])
        counts = estimate_counts(stats, bake["spacing"])
        estimate = counts.elements
        row = {**bake, "process_seconds": wall, "peak_bytes": peak, "area_over_spacing2": per, "estimate": estimate,
               "estimate_error": bake["elements"] / estimate - 1.0, "elements_per_area": bake["elements"] / per,
               "estimate_texels": counts.texels, "texels_per_area": bake["texels"] / per, "estimate_seconds": model_seconds(counts),
               "seconds_over_estimate": bake["bake_seconds"] / model_seconds(counts),
               "memory_over_check": (peak - baseline) / bake["check_need_bytes"]}
        entry["presets"].append(row)
        log(f"  {key:9s} spacing {bake['spacing']:.4g}: {bake['elements']:7,} elements, {bake['texels']:8,} texels, "
            f"{bake['charts']:6,} charts, area/h^2 {per:8,.0f}, estimate {estimate:7,} ({row['estimate_error']:+.0%}); "
            f"{bake['bake_seconds']:6.1f} s (estimate {row['estimate_seconds']:.1f} s), peak {peak / 2**30:.2f} GB; "
            f"{bake['black_area_share']:.1%} of the area black ({bake['empty_area_share']:.1%} on empty texels)")
    textured = setup["textured"]
    for key in [k for k in cfg.presets if k in (setting.get("compare", ("DRAFT",)) if not cfg.quick else ("DRAFT",))]:
        if textured:
            run_stage(["--stage", "bake", "--work", str(work), "--preset", key, "--flat"], log_path)
        cmp_, wall, _ = run_stage(["--stage", "cycles", "--work", str(work), "--preset", key, "--samples", str(cfg.samples)]
                                  + (["--flat"] if textured else []), log_path)
        entry["cycles"].append(cmp_)
        a, b = cmp_["all"], cmp_["bounce_only"]
        log(f"  Cycles {key:9s} {cfg.samples} spp x 2 ({cmp_['cycles_seconds']:.0f} s a bake): {a['texels']:,} texels, mean ratio "
            f"{a['mean_ratio']:.3f}, RMSE {a['rel_rmse']:.1%} (Cycles' noise {a['rel_floor']:.1%}); bounce-only {b['texels']:,}: "
            f"{b['mean_ratio']:.3f}, {b['rel_rmse']:.1%} ({b['rel_floor']:.1%}); Cycles one-sided / two-sided "
            f"{cmp_['one_sided_over_two_sided']:.3f} (bounce-only {cmp_['one_sided_over_two_sided_bounce_only']:.3f})")
    picture = pictures / f"real_assets_{name}.png"
    shot, wall, _ = run_stage(["--stage", "picture", "--work", str(work), "--preset", cfg.picture_preset, "--out", str(picture),
                               "--picture-samples", str(cfg.picture_samples)], log_path)
    entry["picture"] = {"file": picture.name, "preset": cfg.picture_preset, **shot}
    log(f"  picture {picture} ({wall:.0f} s)")
    return entry


def verdicts(entry: dict) -> dict:
    """The issue's rules, each as measured: true or false, never left out."""
    rows = entry["presets"]
    def within2(x: float) -> bool:
        return 0.5 <= x <= 2.0

    out = {
        "elements_follow_area": all(within2(r["elements_per_area"]) for r in rows),
        "texels_follow_area": all(within2(r["texels_per_area"]) for r in rows),
        "time_follows_estimate": all(within2(r["seconds_over_estimate"]) for r in rows),
        "memory_follows_check": all(within2(r["memory_over_check"]) for r in rows),
        "estimate_within_30_percent": all(abs(r["estimate_error"]) <= 0.3 for r in rows),
    }
    for c in entry["cycles"]:
        for part in ("all", "bounce_only"):
            m = c[part]
            if m["texels"]:
                out[f"cycles_{c['preset'].lower()}_{part}_mean_within_3_percent"] = abs(m["mean_ratio"] - 1) <= 0.03
                out[f"cycles_{c['preset'].lower()}_{part}_rmse_within_10_percent"] = m["rel_rmse"] <= 0.10
    if entry["asset"] == "sponza":
        draft = next((r for r in rows if r["preset"] == "DRAFT"), None)
        if draft is not None:
            out["sponza_draft_within_2_min_and_3_gb"] = draft["process_seconds"] <= 120 and draft["peak_bytes"] <= 3e9
    return out


def table(results: list[dict]) -> str:
    lines = ["| asset | triangles | preset | spacing | charts | elements (/ area/h^2) | texels (/ area/h^2) | area/h^2 | "
             "elements vs estimate | bake s (estimate) | peak GB (/ check) | area black (on empty texels) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in results:
        for r in e["presets"]:
            lines.append(f"| {e['asset']} | {e['triangles']:,} | {r['preset'].lower()} | {r['spacing']:.3g} | {r['charts']:,} | "
                         f"{r['elements']:,} ({r['elements_per_area']:.2f}x) | {r['texels']:,} ({r['texels_per_area']:.2f}x) | "
                         f"{r['area_over_spacing2']:,.0f} | {r['estimate']:,} ({r['estimate_error']:+.0%}) | "
                         f"{r['bake_seconds']:.1f} ({r['estimate_seconds']:.1f}) | {r['peak_bytes'] / 2**30:.2f} ({r['memory_over_check']:.1f}x) | "
                         f"{r['black_area_share']:.1%} ({r['empty_area_share']:.1%}) |")
    lines += ["", "Cycles comparison: texels inside charts (all / bounce-only), then every texel Cycles bakes itself "
              "(chart borders included). RMSE relative to Cycles' mean over those texels; in brackets Cycles' own noise.", "",
              "| asset | preset | spp x 2 | texels | mean ratio | texel RMSE (noise) | bounce-only texels | mean ratio | "
              "texel RMSE (noise) | with borders: texels | mean ratio | texel RMSE |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in results:
        for c in e["cycles"]:
            a, b, w = c["all"], c["bounce_only"], c["with_borders"]
            lines.append(f"| {e['asset']} | {c['preset'].lower()} | {c['samples']} | {a['texels']:,} | {a['mean_ratio']:.3f} | "
                         f"{a['rel_rmse']:.1%} ({a['rel_floor']:.1%}) | {b['texels']:,} | {b['mean_ratio']:.3f} | "
                         f"{b['rel_rmse']:.1%} ({b['rel_floor']:.1%}) | {w['texels']:,} | {w['mean_ratio']:.3f} | {w['rel_rmse']:.1%} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--stage" in argv:
        return main_stage(argv)
    parser = argparse.ArgumentParser(description="Real assets: cost against area / spacing^2 and light against Cycles "
                                                 "(see the module docstring for where to get the assets)")
    parser.add_argument("assets", nargs="*", help="glTF files to measure (the built-in room is always measured too)")
    parser.add_argument("--quick", action="store_true", help="one asset (the first given, else the room), Draft, "
                                                             "few samples; writes out/real-assets-quick/, never docs/")
    parser.add_argument("--out", type=Path, help="one folder for the JSON and the pictures (default bench/results/ "
                                                   "and docs/)")
    parser.add_argument("--work", type=Path, help="scratch folder for scenes and bakes (default out/real-assets-work)")
    parser.add_argument("--samples", type=int, default=1024, help="Cycles samples per texel of each comparison bake")
    parser.add_argument("--picture-samples", type=int, default=32, help="Cycles samples of the original scene's picture")
    args = parser.parse_args(argv)
    for path in args.assets:
        if not Path(path).is_file():
            parser.error(f"no such asset file: {path}")
    if args.quick:
        args.out = args.out or QUICK_OUT
        if args.out.resolve() in (RESULTS.resolve(), DOCS.resolve()):
            parser.error("--quick does not write bench/results/ or docs/: give another --out")
        pictures = args.out
        assets = (args.assets or ["room"])[:1]
        cfg = argparse.Namespace(presets=("DRAFT",), samples=min(args.samples, 16), picture_samples=min(args.picture_samples, 8),
                                 picture_preset="DRAFT", quick=True)
    else:
        pictures = args.out or DOCS
        args.out = args.out or RESULTS
        assets = list(args.assets) + ["room"]
        cfg = argparse.Namespace(presets=PRESET_KEYS, samples=args.samples, picture_samples=args.picture_samples,
                                 picture_preset="MEDIUM", quick=False)
    work_root = args.work or (ROOT / "out" / ("real-assets-quick-work" if args.quick else "real-assets-work"))
    pictures.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    entries = []
    for path in assets:
        entries.append(measure_asset(path, work_root / asset_key(path), cfg, pictures))
        entries[-1]["verdicts"] = verdicts(entries[-1])
    total = time.perf_counter() - started
    data = {"cpus": os.cpu_count(), "total_seconds": total, "load_average_at_end": os.getloadavg(), "config": vars(cfg),
            "assets": entries}
    results.write(args.out / "real_assets.json", data, results.command_line(__spec__.name, argv),
                  pictures=[e["picture"]["file"] for e in entries], default=float)
    log(table(entries))
    for e in entries:
        failed = [k for k, v in e["verdicts"].items() if not v]
        log(f"{e['asset']}: {'all rules hold' if not failed else 'not met: ' + ', '.join(failed)}")
    log(f"done in {total / 60:.1f} min; wrote {args.out / 'real_assets.json'} and the pictures into {pictures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
