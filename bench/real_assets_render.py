"""Real assets rendered through their lightmaps against Cycles path tracing, per pixel: the figure an
artist sees. One command:

    python -m bench.real_assets_render [ASSET...] [--texel-size S] [--samples N] [--size WxH] [--reference-cache DIR]

ASSET is a glTF file (imported with Blender's own importer), `room` (the furnished room of
bench/real_assets_blender.py) or `furniture` (the furniture blockout of scripts/demo_scene.py);
without any, the two built here. The public assets stay out of git (under /work/assets/ here):
`sponza_s_lod4.glb` from nakamura196/3d-progressive-loading-react and
`DamagedHelmet/glTF-Binary/DamagedHelmet.glb` from vilbeyli/VQModels. Each glTF asset gets the sun,
sky and camera of bench/real_assets.py's SETUPS; meshes without a material get a grey one.

Each asset runs in its own process: set up, baked by the sidebar's operator at the default preset
(Draft for Sponza, whose Medium bake takes minutes), with the preset's lightmap resolution, or, with
--texel-size, at Custom from the preset with the Lightmap Resolution set to one texel per S. Then bench/render_compare.py renders it through its lightmaps and Cycles
renders the scene from the same camera (two seeds, bounce limits and clamps lifted; REFERENCE_SAMPLES
a seed, and ours at the same samples, so that neither picture's pixel filter is coarser):
- diffuse only (both with every Principled BSDF made diffuse by the bake's albedo rule): the pixel
  RMSE over the reference mean, the mean ratio, the share of pixels more than 25% off and the RMSE
  over the shadow-edge and contact pixels, with Cycles' own noise on the same figures;
- whole materials (the bake's materials as a user gets them, specular response included, against
  the scene as shaded): the same figures, for how a metal asset looks after a bake; only for an
  asset with a Principled BSDF (with Diffuse BSDFs alone both modes render the same).
A side-by-side picture with the error map per asset and mode goes to docs/real_assets_render_<asset>.png
(`_whole` for whole materials); the figures to bench/results/real_assets_render.json (stamped with the
commit, the date and the command, and so is each asset's entry: a run of some assets replaces their
entries and keeps the others'). With --texel-size or --out the pictures and JSON go to --out
(default out/real-assets-render/), never docs/.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from bench import results as stamped_results
from bench.real_assets_scenes import asset_key
from bench.results import DOCS, RESULTS, ROOT

SCRATCH = ROOT / "out" / "real-assets-render"  # out/ is git-ignored
BUILT = ("room", "furniture")
PRESET = {"sponza": "DRAFT"}  # every other asset: the sidebar's default preset
# Cycles' samples per pixel of each reference seed, enough for its noise to stay a few percent of the
# picture: the room's ceiling lamp shines from inside an open shade, so most of its light comes by
# paths Cycles finds rarely (17% noise at 256 samples, 6% at 2048). Every other asset: 256.
REFERENCE_SAMPLES = {"room": 2048}
DEFAULT_SAMPLES = 256


def log(message: str) -> None:
    print(message, flush=True)


# ---------------------------------------------------------------- one asset, in its own process


def _bake(preset: str, texel_size: float | None) -> dict:
    """The open scene baked by the sidebar's operator at `preset`, or, with `texel_size`, at Custom
    from that preset with the Lightmap Resolution set to one texel per `texel_size`."""
    import bpy

    from scripts import bake_worker

    extension = bake_worker.load_extension()
    scene, view_layer = bpy.context.scene, bpy.context.view_layer
    props = scene.radiosity
    props.quality = preset
    view_layer.update()
    if texel_size is not None:
        props.quality = "CUSTOM"  # starts from the preset's values
        props.resolution = 1.0 / texel_size
    start = time.perf_counter()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    seconds = time.perf_counter() - start
    report = extension.operators.bake.last_report(scene)
    return {"preset": preset, "spacing": report.get("spacing"), "threshold": report.get("threshold"),
            "texel_size": report.get("texel_size"), "custom_texel_size": texel_size,
            "elements": report.get("vpl_count"), "texels": report.get("texel_count"), "bake_seconds": seconds}


def measure(asset: str, cfg: argparse.Namespace, out: Path) -> dict:
    import bpy

    from bench.render_compare import compare_renders, side_by_side

    key = asset_key(asset)
    if key == "furniture":
        from scripts.demo_scene import build_furniture_scene

        bpy.ops.wm.read_homefile(use_empty=True)
        build_furniture_scene()
    else:
        from bench.real_assets_blender import set_up

        set_up(asset)
    bake = _bake(PRESET.get(key, cfg.preset), cfg.texel_size)
    log(f"  {key}: baked at {bake['preset'].title()} in {bake['bake_seconds']:.1f} s, {bake['texels']:,} texels")
    entry = {"asset": key, "path": asset if key not in BUILT else None, **bake, "modes": {}}
    what = f"{bake['preset'].title()}" + (f", texels {cfg.texel_size:g}" if cfg.texel_size else "")
    principled = any(n.bl_idname == "ShaderNodeBsdfPrincipled" for m in bpy.data.materials if m.node_tree is not None
                     for n in m.node_tree.nodes)
    for whole in (False, True) if principled else (False,):  # without one, both modes render the same
        mode = "whole_materials" if whole else "diffuse_only"
        cache = None if cfg.reference_cache is None else str(Path(cfg.reference_cache) / f"{key}_{mode}")
        samples = cfg.samples or REFERENCE_SAMPLES.get(key, DEFAULT_SAMPLES)
        # ours at the reference's samples: the pixel filter then averages each pixel's textures and
        # edges as finely in both (at 16, the helmet's fine albedo alone made 10% RMSE)
        result = compare_renders(bpy.context.scene, samples, ours_samples=cfg.ours_samples or samples, size=cfg.size,
                                 whole_materials=whole, reference_cache=cache)
        picture = out / f"real_assets_render_{key}{'_whole' if whole else ''}.png"
        kind = "whole materials" if whole else "diffuse only (albedo rule)"
        side_by_side(result, str(picture), title=f"{key}: {what}; {kind}")
        entry["modes"][mode] = dict(result.figures, picture=str(picture.relative_to(ROOT)) if picture.is_relative_to(ROOT)
                                    else str(picture))
        f = result.figures
        log(f"  {key} {mode}: RMSE {f['rmse']:.1%}, mean {f['mean_ratio']:.3f}, {f['off_share']:.1%} > 25% off, "
            f"edges {f['edge_rmse']:.1%} ({f['edge_share']:.1%} of pixels); Cycles' noise {f['noise']['rmse']:.1%}, "
            f"edges {f['noise']['edge_rmse']:.1%}; renders {f['seconds']['cycles']:.0f} s a seed")
    return entry


def main_one(args: argparse.Namespace) -> int:
    try:
        entry = measure(args.one, args, args.out)
    finally:
        from scripts import bake_worker

        for module in bake_worker._registered:
            module.unregister()
    print("RESULT " + json.dumps(entry, default=float), flush=True)
    return 0


# ---------------------------------------------------------------- the benchmark


def run_one(asset: str, argv: list[str], log_path: Path) -> dict:
    """The asset measured in a child process (a fresh Blender each); its figures are printed as they come."""
    lines = []
    with log_path.open("a") as handle:
        child = subprocess.Popen([sys.executable, "-m", __spec__.name, "--one", asset, *argv], cwd=ROOT,
                                 stdout=subprocess.PIPE, stderr=handle, text=True)
        for line in child.stdout:
            handle.write(line)
            if line.startswith("  "):
                log(line.rstrip())
            elif line.startswith("RESULT "):
                lines.append(line)
        child.wait()
    if child.returncode != 0 or not lines:
        raise RuntimeError(f"{asset}: failed (exit {child.returncode}); see {log_path}")
    return json.loads(lines[-1][len("RESULT "):])


def table(results: list[dict]) -> str:
    lines = ["| asset | preset | texels | bake s | materials | pixel RMSE | mean ratio | > 25% off | edge RMSE (share) | "
             "Cycles noise: RMSE, edges |", "|---|---|---|---|---|---|---|---|---|---|"]
    for e in results:
        for mode, f in e["modes"].items():
            lines.append(f"| {e['asset']} | {e['preset'].lower()}{' texel ' + format(e['custom_texel_size'], 'g') if e.get('custom_texel_size') else ''} | "
                         f"{e['texels']:,} | {e['bake_seconds']:.1f} | {mode.replace('_', ' ')} | {f['rmse']:.1%} | "
                         f"{f['mean_ratio']:.3f} | {f['off_share']:.1%} | {f['edge_rmse']:.1%} ({f['edge_share']:.1%}) | "
                         f"{f['noise']['rmse']:.1%}, {f['noise']['edge_rmse']:.1%} |")
    return "\n".join(lines)


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description="Real assets rendered through their lightmaps against Cycles "
                                                 "(see the module docstring for where to get the assets)")
    parser.add_argument("assets", nargs="*", help="glTF files, 'room' or 'furniture' (default: room furniture)")
    parser.add_argument("--preset", default="MEDIUM", choices=("DRAFT", "MEDIUM", "HIGH", "REFERENCE"),
                        help="the preset of every asset but Sponza (Draft); default the sidebar's, Medium")
    parser.add_argument("--texel-size", type=float, help="bake through the engine with this lightmap texel size")
    parser.add_argument("--samples", type=int, help="Cycles' samples per pixel of each reference seed (default: "
                                                    f"{DEFAULT_SAMPLES}, the room {REFERENCE_SAMPLES['room']})")
    parser.add_argument("--ours-samples", type=int, help="samples per pixel of the baked view's renders (default: "
                                                         "the reference's)")
    parser.add_argument("--size", default="400x250", help="render size WxH")
    parser.add_argument("--out", type=Path, help="pictures and JSON here instead of docs/ and bench/results/")
    parser.add_argument("--reference-cache", help="keep Cycles' renders in this folder and reuse them on the next run "
                                                  "(the reference does not depend on the bake)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.size = tuple(int(v) for v in args.size.lower().split("x"))
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    if args.one:
        args.out = args.out or DOCS
        return main_one(args)
    assets = args.assets or list(BUILT)
    for asset in assets:
        if asset not in BUILT and not Path(asset).is_file():
            raise SystemExit(f"no such asset file: {asset}")
    scratch = args.out is not None or args.texel_size is not None
    pictures, results_dir = (args.out or SCRATCH, args.out or SCRATCH) if scratch else (DOCS, RESULTS)
    pictures.mkdir(parents=True, exist_ok=True)
    results_dir.mkdir(parents=True, exist_ok=True)
    SCRATCH.mkdir(parents=True, exist_ok=True)
    log_path = SCRATCH / "children.log"
    child_argv = ["--preset", args.preset, "--size", "x".join(map(str, args.size)), "--out", str(pictures)]
    for flag, value in (("--samples", args.samples), ("--ours-samples", args.ours_samples)):
        if value is not None:
            child_argv += [flag, str(value)]
    if args.texel_size is not None:
        child_argv += ["--texel-size", repr(args.texel_size)]
    if args.reference_cache is not None:
        child_argv += ["--reference-cache", str(Path(args.reference_cache).resolve())]
    started = time.perf_counter()
    command = stamped_results.command_line(__spec__.name, argv)
    results = []
    for asset in assets:
        log(f"{asset_key(asset)}: {asset}")
        # each asset's entry says which run measured it: a run of some assets keeps the others' entries
        results.append(dict(stamped_results.stamped({}, command), **run_one(asset, child_argv, log_path),
                            load_average_at_end=os.getloadavg(), config={
                                "samples": args.samples, "ours_samples": args.ours_samples, "size": list(args.size),
                                "preset": args.preset, "texel_size": args.texel_size}))
    path = results_dir / "real_assets_render.json"
    kept = json.loads(path.read_text())["assets"] if path.exists() else []
    ran = {e["asset"] for e in results}
    results = [e for e in kept if e["asset"] not in ran] + results
    data = {"cpus": os.cpu_count(), "total_seconds": time.perf_counter() - started, "assets": results}
    pictures = [m["picture"] for e in results for m in e["modes"].values()]
    stamped_results.write(path, data, command, pictures=pictures, default=float)
    log(table(results))
    log(f"wrote {path} and {len(pictures)} pictures in {data['total_seconds'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
