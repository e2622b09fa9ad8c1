"""Production figures through the product: every bake is one `scripts/bake.py` command, as a user runs it.

    python -m bench.cli_production             # full run, ~1.5 h on the shared 2-core machine
    python -m bench.cli_production --quick     # small sizes and samples, a few minutes, into out/cli-production-quick/
    python -m bench.cli_production --resume    # a run that stopped: keep the bakes its checkpoint holds
    python -m bench.cli_production --replot    # tables and targets again from the results file
    python -m bench.cli_production --scenes DIR   # only write the scenes (cornell.blend, office.blend)

Writes bench/results/cli_production.json (stamped with commit, date and command) and prints the tables,
each row with its command.

The scenes are the engine's Cornell box (radiosity_addon.scenes.cornell_box, 25 m^2 of surface), the
furniture blockout (scripts/demo_scene.py build_furniture_scene: a table and a chair by a wall under a
low sun, a softbox and a dim sky, 104 m^2) and the open-plan office (scenes.office: 200 furniture boxes
and 12 ceiling panels, 1,305 m^2), written as .blend files by the bpy module (the engine's scenes
through scripts/demo_scene.py engine_scene_objects: Principled materials, Emission for the light
panels). Each bake runs

    python scripts/bake.py SCENE.blend --texel-size T --spacing S --threshold R --store radiosity
                           --report REPORT.json --output BAKED.blend --quiet

in its own process (`--store radiosity`: the texels hold the light leaving the surface, colour
included, which is what Cycles' Diffuse bake writes). Its wall time is the whole command's; its memory
is that of the process tree (bake.py, its worker, the worker's xatlas child): the peak of each process
(VmHWM, sampled every 0.1 s from /proc) summed over the tree (an upper bound on their simultaneous
use; also the largest sum of resident sets seen at one sample), and `os.wait4`'s ru_maxrss (the largest
single process of the waited-for tree), which must be at least the largest process peak the sampler
saw: that shows it sees the worker. Medians of `runs` runs.

1. Scale: about 1M texels on each scene (texel size ~ sqrt(area / 1e6)); targets 90 s and 3 GB, and the
   texel count within 20% of area / texel^2.
2. Against Cycles on the Cornell box at about 10k, 250k and 1M texels. Our lightmap is read out of the
   baked .blend (the image the extension tags as its atlas); Cycles bakes DIFFUSE (direct, indirect,
   colour) into the same texels through the lightmap coordinates the baked file renders with
   (tests/blender/lightmap_probe.py: every rendered copy realised with its atlas coordinates as a UV
   layer; margin 0, the image prefilled with alpha 0), with the materials made diffuse by the bake's
   albedo rule (each Principled BSDF's specular level set to 0: base colour is then Cycles' Lambertian
   albedo; metallic, transmission, coat and sheen are 0 in these scenes). The fair texels: those Cycles
   bakes itself in both reference seeds whose centre lies inside a face by more than 0.01 texel
   (lightmap_probe.texel_mask; chart borders excluded), the light panels' texels (they hold their own
   emission) left out. Reference = mean of two seeds at `ref_spp`; its noise from their difference
   (truth.pair_noise) is taken out of every error in quadrature (truth.metrics rel_rmse_above_floor).
   Cycles' own points: each sample count, two seeds, error against the reference (median of the seeds),
   and the reference pair itself (its error is its noise). Cycles' time is the bake operator's alone
   (kernels warm, the scene built), never its start-up or file reading, so the ratio is on our side
   pessimistic. For each of our bakes: Cycles' time to the same error on its Pareto front
   (accuracy_study.pareto, time_to_reach), or, beyond its measured front, extrapolated: its time per
   sample at the reference's sample count times the samples its noise law (sigma = c / sqrt(samples),
   c measured from its seed pairs) needs.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bench import results
from bench.accuracy_study import pareto, time_to_reach
from bench.production import error_against_time
from bench.results import RESULTS, ROOT
from bench.truth import metrics, pair_noise

QUICK_OUT = ROOT / "out" / "cli-production-quick"

BAKE = ROOT / "scripts" / "bake.py"
FULL = {
    "runs": 3,
    # scene, texel size, spacing, threshold: about 1M texels each
    "scale": [["cornell", 0.005, 0.1, 1e-3], ["furniture", 0.0102, 0.1, 1e-3], ["office", 0.036, 0.73, 1e-3],
              ["office", 0.036, 0.5, 1e-3]],
    # texel size, our (spacing, threshold) sweep (the presets' on the Cornell box: Draft, Medium, High,
    # Reference), reference samples (two seeds), Cycles' own sample counts (two seeds each)
    "compare": [
        {"name": "10k", "texel_size": 0.05, "ours": [[0.2, 1e-2], [0.14, 1e-3], [0.1, 1e-3], [0.07, 1e-4]],
         "ref_spp": 1024, "cycles_spp": [16, 64, 256]},
        {"name": "250k", "texel_size": 0.01, "ours": [[0.2, 1e-2], [0.14, 1e-3], [0.1, 1e-3], [0.07, 1e-4]],
         "ref_spp": 256, "cycles_spp": [16, 64]},
        {"name": "1M", "texel_size": 0.005, "ours": [[0.1, 1e-3]], "ref_spp": 32, "cycles_spp": []},
    ],
}
QUICK = {
    "runs": 1,
    "scale": [["cornell", 0.04, 0.2, 1e-2], ["office", 0.3, 1.5, 1e-2]],
    "compare": [{"name": "2k", "texel_size": 0.1, "ours": [[0.28, 1e-2], [0.2, 1e-3]], "ref_spp": 64, "cycles_spp": [4, 16]},
                {"name": "16k", "texel_size": 0.04, "ours": [[0.2, 1e-2]], "ref_spp": 8, "cycles_spp": []}],
}
TARGETS = {"seconds": 90.0, "peak_bytes": 3e9, "texels_over_area": 0.2, "ratio_250k": 0.3, "product_ratio": 0.1}
MILLION = 0.9e6  # a scale bake of at least this many texels is held to the 1M targets
SCENE_FILES = {"cornell": "cornell.blend", "furniture": "furniture.blend", "office": "office.blend"}


def log(message: str) -> None:
    print(message, flush=True)


def engine_scene(name: str):
    from radiosity_addon.scenes import cornell_box, office

    return {"cornell": cornell_box, "office": office}[name]()


# ---------------------------------------------------------------- in child processes (bpy)


def write_scenes(folder: Path) -> None:
    """The bench's scenes as .blend files, as a user would have them, and their surface areas (m^2,
    every mesh's faces in world space) in areas.json."""
    import bpy
    import bmesh

    from scripts.demo_scene import build_furniture_scene, engine_scene_objects

    folder.mkdir(parents=True, exist_ok=True)
    areas = {}
    for name, file in SCENE_FILES.items():
        bpy.ops.wm.read_homefile(use_empty=True)
        if name == "furniture":
            build_furniture_scene()
        else:
            engine_scene_objects(engine_scene(name))
        bpy.context.view_layer.update()  # the objects' world matrices follow their transforms
        areas[name] = 0.0
        for obj in bpy.context.scene.objects:
            if obj.type == "MESH":
                mesh = bmesh.new()
                mesh.from_mesh(obj.data)
                mesh.transform(obj.matrix_world)
                areas[name] += sum(face.calc_area() for face in mesh.faces)
                mesh.free()
        bpy.ops.wm.save_as_mainfile(filepath=str(folder / file))
    (folder / "areas.json").write_text(json.dumps(areas) + "\n")


def _diffuse_by_the_albedo_rule(materials) -> None:
    """Each Principled BSDF as the bake reads it: its specular level 0 leaves Cycles' Lambertian
    diffuse of the base colour; the scenes here have no metallic, transmission, coat or sheen."""
    for material in materials:
        for node in material.node_tree.nodes:
            if node.type == "BSDF_PRINCIPLED":
                for name in ("Metallic", "Transmission Weight", "Coat Weight", "Sheen Weight"):
                    if node.inputs[name].default_value != 0 or node.inputs[name].is_linked:
                        raise SystemExit(f"material '{material.name}': {name} is not 0; this bench's reference needs plain diffuse")
                node.inputs["Specular IOR Level"].default_value = 0.0


def _emits(material) -> bool:
    return material is not None and any(n.type == "EMISSION" for n in material.node_tree.nodes)


def cycles_child(spec: dict) -> dict:
    """Cycles' Diffuse bakes into the texels of our first baked file, and our texels of every file:
    the fair texels' values go to spec["out"] (npz), the timings are returned."""
    # The tests' reader of baked files (a module beside them, not a package): the texels are scored
    # as the tests read them.
    sys.path.insert(0, str(ROOT / "tests" / "blender"))
    import bpy

    from lightmap_probe import atlas, cycles_diffuse, pixels, rendered_copies, texel_mask
    from scripts.bake_worker import load_extension

    bpy.ops.wm.open_mainfile(filepath=spec["ours"][0])
    load_extension()
    bpy.context.scene.radiosity.view = "ORIGINAL"  # the materials' own shading, for Cycles
    ours = pixels(atlas())
    height, width = ours.shape[:2]
    copies = [c for c in rendered_copies() if c["shown"].any()]
    layout = np.concatenate([c["uv"] for c in copies])
    inside = np.zeros((height, width), dtype=bool)
    emitters = 0
    for copy in copies:
        mesh = copy["mesh"]
        mesh.calc_loop_triangles()
        loops = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
        mesh.loop_triangles.foreach_get("loops", loops)
        faces = np.empty(len(mesh.loop_triangles), dtype=np.int64)
        mesh.loop_triangles.foreach_get("polygon_index", faces)
        material_index = np.empty(len(mesh.polygons), dtype=np.int64)
        mesh.polygons.foreach_get("material_index", material_index)
        emitting = np.array([_emits(copy["materials"][i] if i < len(copy["materials"]) else None) for i in material_index[faces]], dtype=bool)
        emitters += int(texel_mask(copy["uv"], loops.reshape(-1, 3)[emitting], (width, height)).sum()) if emitting.any() else 0
        inside |= texel_mask(copy["uv"], loops.reshape(-1, 3)[~emitting], (width, height))
    _diffuse_by_the_albedo_rule({m for c in copies for m in c["materials"] if m is not None})
    mask = inside & (ours[..., 3] > 0)
    arrays = {"ours0": ours[mask]}
    cycles_diffuse(copies, 1, seed=0)  # warm-up: the reference scene is built, the kernels loaded
    bakes = []
    for k, (samples, seed) in enumerate(spec["bakes"]):
        start = time.perf_counter()
        image = cycles_diffuse(copies, samples, seed=seed)
        seconds = time.perf_counter() - start
        arrays[f"cycles{k}"] = image[mask]
        bakes.append({"samples": samples, "seed": seed, "seconds": seconds, "baked": int((image[..., 3] > 0.5).sum())})
        log(f"    cycles {samples:5d} spp seed {seed}: {seconds:7.1f} s")
    for k, path in enumerate(spec["ours"][1:], start=1):
        bpy.ops.wm.open_mainfile(filepath=path)
        other = np.concatenate([c["uv"] for c in rendered_copies() if c["shown"].any()])
        if other.shape != layout.shape or not np.array_equal(other, layout):
            raise SystemExit(f"{path}: its lightmap layout differs from {spec['ours'][0]}'s")
        arrays[f"ours{k}"] = pixels(atlas())[mask]
    np.savez(spec["out"], **arrays)
    return {"atlas": [width, height], "our_texels": int((ours[..., 3] > 0).sum()), "inside": int(mask.sum()),
            "emitter_texels": emitters, "bakes": bakes}


# ---------------------------------------------------------------- one CLI bake, measured


def _descendants(pid: int) -> list[int]:
    found, queue = [], [pid]
    while queue:
        p = queue.pop()
        found.append(p)
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as handle:
                    queue += [int(c) for c in handle.read().split()]
        except OSError:
            pass
    return found


def _status_kb(pid: int) -> tuple[int, int]:
    """(VmRSS, VmHWM) of a process in kB; zeros once it is gone."""
    rss = hwm = 0
    try:
        with open(f"/proc/{pid}/status") as handle:
            for line in handle:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1])
                elif line.startswith("VmHWM:"):
                    hwm = int(line.split()[1])
    except OSError:
        pass
    return rss, hwm


class TreeMemory(threading.Thread):
    """Samples a process tree's memory every `every` seconds until stopped: each process's peak
    (VmHWM) and the largest sum of resident sets at one sample."""

    def __init__(self, pid: int, every: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.pid, self.every, self.done = pid, every, threading.Event()
        self.peaks: dict[int, int] = {}
        self.largest_sum = 0

    def run(self) -> None:
        while not self.done.is_set():
            total = 0
            for pid in _descendants(self.pid):
                rss, hwm = _status_kb(pid)
                total += rss
                self.peaks[pid] = max(self.peaks.get(pid, 0), hwm)
            self.largest_sum = max(self.largest_sum, total)
            self.done.wait(self.every)


def cli_bake(scene_file: Path, texel_size: float, spacing: float, threshold: float, out: Path) -> dict:
    """One `scripts/bake.py` command: wall time, CPU time and memory of its process tree, its report."""
    report, baked, log_file = (out.parent / (out.name + suffix) for suffix in (".json", ".blend", ".log"))
    command = [sys.executable, str(BAKE), str(scene_file), "--texel-size", f"{texel_size:g}", "--spacing", f"{spacing:g}",
               "--threshold", f"{threshold:g}", "--store", "radiosity", "--report", str(report), "--output", str(baked), "--quiet"]
    load = os.getloadavg()[0]
    with open(log_file, "wb") as stderr:
        start = time.perf_counter()
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr)
        memory = TreeMemory(process.pid)
        memory.start()
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - start
        memory.done.set()
        memory.join()
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} exited {process.returncode}: {log_file.read_text()[-500:]}")
    r = json.loads(report.read_text())
    largest_sampled = max(memory.peaks.values()) * 1024
    return {"wall_seconds": wall, "cpu_seconds": usage.ru_utime + usage.ru_stime, "load_before": load,
            "maxrss_bytes": usage.ru_maxrss * 1024, "tree_peak_bytes": sum(memory.peaks.values()) * 1024,
            "tree_largest_sum_bytes": memory.largest_sum * 1024, "largest_process_peak_bytes": largest_sampled,
            "processes": len(memory.peaks), "texels": r["texel_count"], "elements": r["vpl_count"], "two_level": r["two_level"],
            "solve_method": r["solve_method"], "residual": r["residual"], "engine_seconds": r["total_seconds"],
            "phases": r["seconds"], "atlases": r["atlases"], "texels_by_area_report": sum(a["texels_by_area"] for a in r["atlases"]),
            "baked": str(baked)}


def shown_command(scene: str, texel_size: float, spacing: float, threshold: float) -> str:
    return (f"scripts/bake.py {SCENE_FILES[scene]} --texel-size {texel_size:g} --spacing {spacing:g} --threshold {threshold:g} "
            "--store radiosity --report report.json --output baked.blend")


class Bakes:
    """Our bakes by (scene, texel size, spacing, threshold): medians of cfg["runs"] commands; the
    first run's baked .blend is kept for the comparison."""

    def __init__(self, cfg: dict, work: Path, scenes: dict, rows: dict, checkpoint) -> None:
        self.cfg, self.work, self.scenes, self.rows, self.checkpoint = cfg, work, scenes, rows, checkpoint

    def get(self, scene: str, texel_size: float, spacing: float, threshold: float) -> dict:
        key = f"{scene}_{texel_size:g}_{spacing:g}_{threshold:g}"
        row = self.rows.get(key)
        if row is not None and Path(row["baked"]).exists():
            return row
        runs = [cli_bake(self.work / "scenes" / SCENE_FILES[scene], texel_size, spacing, threshold, self.work / f"{key}_run{k}")
                for k in range(self.cfg["runs"])]
        for extra in runs[1:]:
            Path(extra["baked"]).unlink(missing_ok=True)
        row = dict(runs[0], scene=scene, texel_size=texel_size, spacing=spacing, threshold=threshold,
                   command=shown_command(scene, texel_size, spacing, threshold), runs=[{k: r[k] for k in (
                       "wall_seconds", "cpu_seconds", "maxrss_bytes", "tree_peak_bytes", "tree_largest_sum_bytes",
                       "largest_process_peak_bytes", "engine_seconds", "load_before")} for r in runs])
        for name in row["runs"][0]:
            row[name] = statistics.median(r[name] for r in row["runs"])
        row["phases"] = {p: statistics.median(r["phases"].get(p, 0.0) for r in runs) for p in runs[0]["phases"]}
        row["texels_by_area"] = self.scenes[scene]["area"] / texel_size**2
        row["texels_over_area"] = row["texels"] / row["texels_by_area"]
        row["sees_the_worker"] = min(r["maxrss_bytes"] / r["largest_process_peak_bytes"] for r in row["runs"])
        self.rows[key] = row
        self.checkpoint()
        log(f"  {scene:7s} texel {texel_size:<6g} spacing {spacing:<5g} thr {threshold:<6g}: {row['texels']:>9,} texels "
            f"({row['texels_over_area']:.3f} x area / texel^2), {row['elements']:,} points; {row['wall_seconds']:6.1f} s "
            f"(runs {' '.join(format(r['wall_seconds'], '.1f') for r in row['runs'])}; engine {row['engine_seconds']:.1f} s, "
            f"CPU {row['cpu_seconds']:.1f} s), tree peak {row['tree_peak_bytes'] / 1e9:.2f} GB, largest process "
            f"{row['maxrss_bytes'] / 1e9:.2f} GB (wait4 / sampled {row['sees_the_worker']:.3f}); load {row['load_before']:.1f}")
        return row


# ---------------------------------------------------------------- 2. against Cycles


def compare(case: dict, bakes: Bakes, work: Path) -> dict:
    log(f"against Cycles at {case['name']} texels (texel size {case['texel_size']:g})")
    rows = [bakes.get("cornell", case["texel_size"], s, t) for s, t in case["ours"]]
    plan = [[case["ref_spp"], 1], [case["ref_spp"], 2]] + [[s, 100 + k] for s in case["cycles_spp"] for k in range(2)]
    spec = {"ours": [r["baked"] for r in rows], "bakes": plan, "out": str(work / f"compare_{case['name']}.npz")}
    done = subprocess.run([sys.executable, "-m", "bench.cli_production", "--cycles-child", json.dumps(spec)], cwd=ROOT,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"the Cycles bakes failed: {done.stderr.strip()[-1500:]}")
    meta = json.loads(done.stdout.strip().splitlines()[-1])
    data = np.load(spec["out"])
    a, b = data["cycles0"], data["cycles1"]
    fair = (a[:, 3] > 0.5) & (b[:, 3] > 0.5)
    truth = 0.5 * (a + b)[fair, :3]
    mean = float(truth.mean())
    one = pair_noise(a[fair, :3], b[fair, :3])
    floor = one / math.sqrt(2.0)
    ones = np.ones(int(fair.sum()))

    def error(values: np.ndarray) -> tuple[float, float]:
        m = metrics(values[fair, :3], truth, ones, floor)
        return m["rel_rmse_above_floor"], m["rel_rmse"]

    ours = []
    for k, row in enumerate(rows):
        above, raw = error(data[f"ours{k}"])
        ours.append({"spacing": row["spacing"], "threshold": row["threshold"], "seconds": row["wall_seconds"], "cpu_seconds": row["cpu_seconds"],
                     "engine_seconds": row["engine_seconds"], "elements": row["elements"], "rel_rmse": above, "rel_rmse_raw": raw,
                     "command": row["command"]})
        log(f"    ours spacing {row['spacing']:<5g} thr {row['threshold']:<6g}: {row['wall_seconds']:6.1f} s, fair RMSE {above:.2%} (raw {raw:.2%})")
    ref_seconds = [meta["bakes"][0]["seconds"], meta["bakes"][1]["seconds"]]
    cycles = [{"samples": case["ref_spp"], "seconds": statistics.median(ref_seconds), "seconds_runs": ref_seconds,
               "rel_rmse": one / mean, "rel_rmse_pair": one / mean, "rel_rmse_vs_ref": None}]
    for j, samples in enumerate(case["cycles_spp"]):
        k = 2 + 2 * j
        runs = [data[f"cycles{k}"], data[f"cycles{k + 1}"]]
        seconds = [meta["bakes"][k]["seconds"], meta["bakes"][k + 1]["seconds"]]
        vs_ref = statistics.median(error(r)[0] for r in runs)
        pair = pair_noise(runs[0][fair, :3], runs[1][fair, :3]) / mean
        cycles.append({"samples": samples, "seconds": statistics.median(seconds), "seconds_runs": seconds, "rel_rmse": vs_ref,
                       "rel_rmse_pair": pair, "rel_rmse_vs_ref": vs_ref})
        log(f"    cycles {samples:5d} spp: {cycles[-1]['seconds']:6.1f} s, fair RMSE {vs_ref:.2%} (seed pair {pair:.2%})")
    return {"name": case["name"], "texel_size": case["texel_size"], "atlas": meta["atlas"], "texels": rows[0]["texels"],
            "texels_written": meta["our_texels"],
            "texels_inside": meta["inside"], "texels_fair": int(fair.sum()), "emitter_texels": meta["emitter_texels"],
            "ref_spp": case["ref_spp"], "ref_rel_noise_one_bake": one / mean, "ref_rel_floor": floor / mean,
            "ours": ours, "cycles": cycles, "cycles_bakes": meta["bakes"]}


def cycles_at(comp: dict, level: float) -> tuple[float, str]:
    """Cycles' seconds to reach `level` here: on its measured Pareto front, or beyond it by its time
    per sample at the reference's samples and its noise law."""
    front = pareto([(c["seconds"], c["rel_rmse"]) for c in comp["cycles"]])
    if front[-1][1] <= level <= front[0][1]:
        return time_to_reach(front, level), "measured"
    noise_c = statistics.median(c["rel_rmse_pair"] * math.sqrt(c["samples"]) for c in comp["cycles"])
    per_sample = comp["cycles"][0]["seconds"] / comp["cycles"][0]["samples"]
    return per_sample * (noise_c / level) ** 2, "extrapolated"


# ---------------------------------------------------------------- results


def derive(data: dict) -> dict:
    for row in data["scale"]:
        row["texels_by_area"] = data["scenes"][row["scene"]]["area"] / row["texel_size"] ** 2
        row["texels_over_area"] = row["texels"] / row["texels_by_area"]
    for comp in data["compare"]:
        front = pareto([(o["seconds"], o["rel_rmse"]) for o in comp["ours"]])
        for o in comp["ours"]:
            o["cycles_seconds"], o["cycles"] = cycles_at(comp, o["rel_rmse"])
            o["ratio"] = o["seconds"] / o["cycles_seconds"]
            o["on_front"] = (o["seconds"], o["rel_rmse"]) in front
    targets = {}
    for row in data["scale"]:
        if row["texels"] < MILLION:
            continue
        name = f"{row['scene']} {row['texels']:,} texels spacing {row['spacing']:g}"
        targets[f"{name}: whole command <= {TARGETS['seconds']:g} s"] = [row["wall_seconds"], row["wall_seconds"] <= TARGETS["seconds"]]
        targets[f"{name}: process tree peak <= {TARGETS['peak_bytes'] / 1e9:g} GB"] = [row["tree_peak_bytes"] / 1e9,
                                                                                       row["tree_peak_bytes"] <= TARGETS["peak_bytes"]]
        off = abs(row["texels_over_area"] - 1)
        targets[f"{name}: texels within 20% of area / texel^2"] = [row["texels_over_area"], off <= TARGETS["texels_over_area"]]
    for comp in data["compare"]:
        worst = max((o["ratio"] for o in comp["ours"] if o["on_front"]), default=float("nan"))
        targets[f"{comp['name']}: ours / Cycles at equal error, worst of our Pareto front <= {TARGETS['ratio_250k']:g}"] = [
            worst, worst <= TARGETS["ratio_250k"]]
        targets[f"{comp['name']}: the same <= {TARGETS['product_ratio']:g} (product goal)"] = [worst, worst <= TARGETS["product_ratio"]]
    data["targets"] = targets
    loads = [x[1] for x in data.get("load", [])]
    data["load_median"] = statistics.median(loads) if loads else None
    data["load_max"] = max(loads, default=None)
    return data


def _secs(value: float) -> str:
    return f"{value:.2f} s" if value < 10 else f"{value:.0f} s"


def print_tables(data: dict) -> None:
    log(f"\n## 1M texels through the CLI (median of {data['config']['runs']} runs; memory: the process tree's)")
    log("| scene | surface | texels | texels / (area / texel^2) | whole command | engine | CPU | tree peak | largest process | command |")
    log("|---|---|---|---|---|---|---|---|---|---|")
    for row in data["scale"]:
        log(f"| {row['scene']} | {data['scenes'][row['scene']]['area']:,.0f} m^2 | {row['texels']:,} | {row['texels_over_area']:.3f} | "
            f"{_secs(row['wall_seconds'])} | {_secs(row['engine_seconds'])} | {_secs(row['cpu_seconds'])} | {row['tree_peak_bytes'] / 1e9:.2f} GB | "
            f"{row['maxrss_bytes'] / 1e9:.2f} GB | `{row['command']}` |")
    for row in data["scale"]:
        phases = ", ".join(f"{p} {s:.1f}" for p, s in row["phases"].items() if s >= 0.05)
        log(f"  {row['scene']} spacing {row['spacing']:g}: engine phases (s) {phases}; outside the engine (start-up, reading, saving) "
            f"{row['wall_seconds'] - row['engine_seconds']:.1f} s")
    for comp in data["compare"]:
        log(f"\n## Against Cycles, Cornell box at {comp['texels']:,} texels: fair texels {comp['texels_fair']:,} "
            f"(light panel {comp['emitter_texels']:,} and chart-border texels left out); reference 2 x {comp['ref_spp']} samples, "
            f"its noise {comp['ref_rel_floor']:.2%}")
        log("| point spacing | error bound | texel error | this bake | Cycles to that error | this bake / Cycles | command |")
        log("|---|---|---|---|---|---|---|")
        for o in comp["ours"]:
            log(f"| {o['spacing']:g} | {o['threshold']:g} | {o['rel_rmse']:.2%} | {_secs(o['seconds'])} | {_secs(o['cycles_seconds'])}"
                f"{' (extrapolated)' if o['cycles'] == 'extrapolated' else ''} | {o['ratio']:.2g}{'' if o['on_front'] else ' (dominated)'} | "
                f"`{o['command']}` |")
        log("  Cycles: " + "; ".join(f"{c['samples']} samples {_secs(c['seconds'])} {c['rel_rmse']:.2%}" for c in comp["cycles"]))
    log("\n## Targets")
    for name, (value, met) in data["targets"].items():
        log(f"  {'met   ' if met else 'MISSED'}  {name}: {value:.3g}")
    if data.get("load_median") is not None:
        log(f"  load average (1 min) over the run: median {data['load_median']:.1f}, max {data['load_max']:.1f} on {data['cpus']} CPUs")


def plot(data: dict, path: Path) -> None:
    """Texel error against the whole command's time, ours and Cycles', one panel per lightmap size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    comps = data["compare"]
    fig, axes = plt.subplots(1, len(comps), figsize=(6 * len(comps), 5), squeeze=False)
    for ax, comp in zip(axes[0], comps):
        ours = sorted(comp["ours"], key=lambda o: o["seconds"])
        ax.plot([o["seconds"] for o in ours], [o["rel_rmse"] for o in ours], "s-", color="tab:red", label="scripts/bake.py (spacing / error bound)")
        for o in ours:
            ax.annotate(f"{o['spacing']:g} / {o['threshold']:g}", (o["seconds"], o["rel_rmse"]), textcoords="offset points", xytext=(4, 4), fontsize=7)
        cycles = sorted(comp["cycles"], key=lambda c: c["seconds"])
        ax.plot([c["seconds"] for c in cycles], [c["rel_rmse"] for c in cycles], "^--", color="tab:blue", label="Cycles Diffuse bake (samples)")
        for c in cycles:
            ax.annotate(str(c["samples"]), (c["seconds"], c["rel_rmse"]), textcoords="offset points", xytext=(4, -10), fontsize=7, color="tab:blue")
        extrapolated = [o for o in ours if o["cycles"] == "extrapolated"]
        ax.plot([o["cycles_seconds"] for o in extrapolated], [o["rel_rmse"] for o in extrapolated], "^", mfc="none", color="tab:blue",
                label="Cycles at our error, extrapolated")
        ax.axhline(comp["ref_rel_floor"], color="0.5", lw=0.8, ls="-.", label="reference noise (taken out)")
        error_against_time(ax, "texel RMSE / mean (texels Cycles bakes itself)", f"Cornell box, {comp['texels']:,} lightmap texels")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def publish(data: dict, result: Path, picture: Path) -> None:
    data = derive(data)
    pictures = []
    if data["compare"]:
        plot(data, picture)
        pictures = [str(picture)]
    data = results.write(result, data, data["command"], pictures=pictures)
    print_tables(data)


def _stamp(argv: list[str]) -> dict:
    return results.stamped({}, results.command_line("bench.cli_production", argv))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and samples, into out/cli-production-quick/")
    parser.add_argument("--resume", action="store_true", help="keep the bakes the checkpoint of a stopped run holds")
    parser.add_argument("--replot", action="store_true", help="tables and targets again from the results file")
    parser.add_argument("--scenes", type=Path, metavar="DIR", help="only write the scenes' .blend files into DIR")
    parser.add_argument("--parts", default="scale,compare", help="which parts to run (comma-separated: scale, compare)")
    parser.add_argument("--sizes", help="which lightmap sizes the comparison runs (comma-separated names, as 10k,250k; "
                                        "default all)")
    args = parser.parse_args(argv)
    if args.scenes:
        write_scenes(args.scenes)
        return 0
    out = QUICK_OUT if args.quick else RESULTS
    work = ROOT / "out" / ("cli-production-quick-work" if args.quick else "cli-production-work")
    result, partial = out / "cli_production.json", work / "partial.json"
    picture = (QUICK_OUT if args.quick else ROOT / "docs") / "cli_production_vs_cycles.png"
    if args.replot:
        publish(json.loads(result.read_text()), result, picture)
        return 0
    cfg = QUICK if args.quick else FULL
    parts = set(args.parts.split(","))
    out.mkdir(parents=True, exist_ok=True)
    (work / "scenes").mkdir(parents=True, exist_ok=True)
    data = {**_stamp(argv), "config": cfg, "cpus": os.cpu_count(), "load": [], "bakes": {}, "scale": [], "compare": []}
    if args.resume and partial.exists():
        kept = json.loads(partial.read_text())
        data.update(bakes=kept["bakes"], compare=kept["compare"], load=kept["load"])
        data["command"] = kept["command"] + "; then " + data["command"]
    started = time.perf_counter()

    def checkpoint() -> None:
        partial.write_text(json.dumps(data, default=float) + "\n")

    loads = threading.Event()

    def watch_load() -> None:
        while not loads.wait(15.0):
            data["load"].append([round(time.time()), *os.getloadavg()])

    threading.Thread(target=watch_load, daemon=True).start()
    done = subprocess.run([sys.executable, "-m", "bench.cli_production", "--scenes", str(work / "scenes")], cwd=ROOT,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"writing the scenes failed: {done.stderr.strip()[-1500:]}")
    areas = json.loads((work / "scenes" / "areas.json").read_text())
    data["scenes"] = {name: {"file": file, "area": areas[name]} for name, file in SCENE_FILES.items()}
    bakes = Bakes(cfg, work, data["scenes"], data["bakes"], checkpoint)
    if "scale" in parts:
        log("1. about 1M texels")
        data["scale"] = [bakes.get(*case) for case in cfg["scale"]]
    if "compare" in parts:
        log("2. against Cycles")
        sizes = set(args.sizes.split(",")) if args.sizes else {case["name"] for case in cfg["compare"]}
        for case in (case for case in cfg["compare"] if case["name"] in sizes):
            if not any(c["name"] == case["name"] for c in data["compare"]):
                data["compare"].append(compare(case, bakes, work))
                checkpoint()
    loads.set()
    data["total_seconds"] = time.perf_counter() - started
    publish(data, result, picture)
    partial.unlink(missing_ok=True)
    log(f"\ndone in {data['total_seconds'] / 60:.1f} min; wrote {result}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--cycles-child":
        print(json.dumps(cycles_child(json.loads(sys.argv[2]))), flush=True)
        os._exit(0)  # the bpy module's own exit is slow
    sys.exit(main(sys.argv[1:]))
