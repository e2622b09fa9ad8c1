"""Production-size lightmaps: how far the bake scales, how it compares with Cycles on the texels
Cycles bakes itself, and how far it is from the raw speed of its ray work.

    .venv/bin/python -m bench.production           # full run, 60 min here at load ~10 on 2 cores: scale 13,
                                                   # Cycles at 10k 16, 250k 26, 1M 5, rays and profile 1
    .venv/bin/python -m bench.production --quick   # small sizes and samples, ~1.5 min, into out/production-quick/
    .venv/bin/python -m bench.production --replot  # tables and plots again from bench/results/production.json
    .venv/bin/python -m bench.production --resume  # a run that stopped: keep the parts its checkpoint holds
    .venv/bin/python -m bench.production --keep-winding --parts compare --sizes 10k   # diagnostic, into out/

Writes bench/results/production.json (stamped), docs/production_scaling.png and
docs/production_vs_cycles.png (or all three into --out). Every bake of
ours runs in its own process (`--child`): its wall time is that of the `bake()` call, its peak memory the
child's maximum resident set (resource.getrusage); medians of 3 runs where a run takes under a minute.

1. Scale: the Cornell box at three texel sizes 2x apart (about 62k, 250k, 1M texels) with the solve
   elements at fixed spacings, and an office of 200 furniture boxes (scenes.office) at 1M texels, all to
   a residual of 1e-3: wall time, peak memory, bytes per texel, time(4N) / time(N) per step (the texel
   counts are not exactly 4x apart, so the step's exponent is measured and 4^exponent reported), and
   the phases of `report.seconds`.
2. Against Cycles (bench/cycles_ref.py bakes Cycles into our lightmap texels). The fair metric: texels
   the plain layout's margin-0 bake writes itself (pre-filled with a sentinel, so a texel left to the
   margin shows), i.e. chart-border texels excluded. Reference = mean of two seeds at `ref_spp`; its noise
   comes from their difference (truth.pair_noise), and every error is the RMSE against the reference
   less that noise in quadrature (an unbiased estimate of the RMSE against the converged answer), over
   the reference's mean. Cycles' own error at a sample count is measured against the reference where it
   has fewer samples than the reference, and from its seed pairs (it is unbiased, so its error is its
   noise) everywhere, which also makes the reference pair itself a Cycles point. Pareto fronts of (time,
   error) as bench/accuracy_study.py draws them give each side's time at each error level; the speed
   targets take the worst ratio over the levels from 5% down that our front reaches (`level_ratios`:
   where our fastest bake already beats a level, its time and the ratio are upper bounds). 1M texels:
   Cycles' time is extrapolated as t = a + b x texels x samples (least squares over every Cycles bake of
   this run, relative residuals) with the samples the error needs from the noise law sigma = c / sqrt(spp),
   c measured at 1M from a low-sample seed pair, which is also the reference our 1M error is measured
   against. The all-texels metric (Cycles baked with its default margin, 16 px, adjacent faces; the
   border texels' truth from a mirrored-layout bake) stands beside it at the smallest size.
3. The raw Embree bound: in one 1M-texel bake per scene every `EmbreeScene.run` call is counted and timed
   by phase (a wrapper installed by this bench only); then raw embreex casts the same number of random rays
   of each kind (segments between random surface points for occlusion, random directions from surface
   points for first hits) in the same scene, on one and on two threads. Bound = that time; reported: our
   wall time over it. A cProfile run of the Cornell 1M bake gives the top entries (main thread only).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench import results
from bench.accuracy_study import pareto, time_to_reach
from bench.results import DOCS, RESULTS, ROOT
from bench.truth import metrics, pair_noise

QUICK_OUT = ROOT / "out" / "production-quick"  # where --quick writes (out/ is git-ignored)

FULL = {
    "runs": 3, "repeat_below_seconds": 60.0, "threshold": 1e-3,
    "cornell_texel_sizes": [0.0202, 0.0101, 0.00505], "cornell_spacings": [0.1, 0.05, 0.2],
    "office_texel_size": 0.0373, "office_spacings": [0.5],
    # texel size, our (spacing, threshold) sweep, reference samples, Cycles samples -> seeds, mirror bake
    "compare": [
        {"name": "10k", "texel_size": 0.05, "ours": [[0.2, 1e-2], [0.2, 1e-3], [0.14, 1e-3], [0.1, 1e-2], [0.1, 1e-3], [0.05, 1e-2], [0.05, 1e-3]],
         "ref_spp": 1024, "cycles": {"16": 2, "64": 2, "256": 2, "1024": 2, "4096": 1}, "all_texels": True},
        {"name": "250k", "texel_size": 0.0101, "ours": [[0.2, 1e-2], [0.2, 1e-3], [0.14, 1e-3], [0.1, 1e-2], [0.1, 1e-3], [0.05, 1e-3]],
         "ref_spp": 256, "cycles": {"16": 2, "64": 2}, "all_texels": False},
        {"name": "1M", "texel_size": 0.00505, "ours": [[0.2, 1e-3], [0.1, 1e-3], [0.05, 1e-3]],
         "ref_spp": 32, "cycles": {}, "all_texels": False, "extrapolate": True},
    ],
    "ray_cases": [["cornell", 0.00505, 0.1], ["office", 0.0373, 0.5]], "profile_case": ["cornell", 0.00505, 0.1],
}
QUICK = dict(FULL, runs=1, cornell_texel_sizes=[0.08, 0.04, 0.02], cornell_spacings=[0.2], office_texel_size=0.2, office_spacings=[1.0],
             compare=[{"name": "1k", "texel_size": 0.14, "ours": [[0.28, 1e-3], [0.14, 1e-3]], "ref_spp": 64, "cycles": {"4": 2, "16": 2}, "all_texels": True},
                      {"name": "4k", "texel_size": 0.07, "ours": [[0.28, 1e-3]], "ref_spp": 8, "cycles": {}, "all_texels": False, "extrapolate": True}],
             ray_cases=[["cornell", 0.04, 0.2], ["office", 0.2, 1.0]], profile_case=["cornell", 0.04, 0.2])
LEVELS = [0.2, 0.1, 0.05, 0.03, 0.02, 0.015, 0.01, 0.007, 0.005]  # error levels of the tables (relative RMSE)
# The levels the speed targets hold at: a lightmap is baked to a texel RMSE of 5% or finer (coarser
# levels show as noise, and Cycles reaches them with a handful of samples).
TARGET_LEVELS = [level for level in LEVELS if level <= 0.05]
TARGETS = {"seconds_1m": 180.0, "peak_bytes_1m": 4e9, "bytes_per_texel": 4096.0, "time_4n_over_n": 4.6,
           "ratio_10k": 0.5, "ratio_250k": 0.1}


def log(message: str) -> None:
    print(message, flush=True)


def scene_of(name: str):
    from radiosity_addon.scenes import cornell_box, office

    return {"cornell": cornell_box, "office": office}[name]()


# ---------------------------------------------------------------- one bake in a child process


class RayTally:
    """Counts and times every EmbreeScene.run call by bake phase: Visibility's Embree scene is wrapped
    when it is made, and the engine's phase functions, as the pipeline modules (bake, texel_light) call
    them, set the label (one label for all threads: a phase running beside another may count as it)."""

    PHASES = {"prepare": "orientation probes", "ShotKernel": "footprint probes", "lamp_irradiance": "lamps",
              "sky_irradiance": "sky", "solve": "solve", "emitter_irradiance": "texel direct light",
              "interpolation_stencil": "texel bounce stencil"}

    def __init__(self) -> None:
        self.phase, self.lock, self.counts, self.scenes = "other", threading.Lock(), {}, []

    def install(self, bake_module) -> None:
        from radiosity_addon.lightmaps import texel_light
        from radiosity_addon.transport import visibility

        tally, original = self, visibility.Visibility.__init__

        class Counting:
            def __init__(self, raw, index):
                self.raw, self.index = raw, index

            def run(self, origins, directions, *args, **kwargs):
                start = time.perf_counter()
                out = self.raw.run(origins, directions, *args, **kwargs)
                key = f"{tally.phase}|{self.index}|{kwargs.get('query', 'INTERSECT')}"
                with tally.lock:
                    entry = tally.counts.setdefault(key, [0, 0, 0.0])
                    entry[0], entry[1], entry[2] = entry[0] + 1, entry[1] + len(origins), entry[2] + time.perf_counter() - start
                return out

        def init(vis, triangles, *args, **kwargs):
            original(vis, triangles, *args, **kwargs)
            unit = ((np.asarray(triangles, dtype=np.float64) - vis.centre) * vis._unit).astype(np.float32)
            tally.scenes.append((vis._scene, unit, vis.offset))
            vis._scene = Counting(vis._scene, len(tally.scenes) - 1)

        visibility.Visibility.__init__ = init
        for name, label in self.PHASES.items():  # wrapped where the pipeline calls it from
            for module in (bake_module, texel_light):
                if hasattr(module, name):
                    setattr(module, name, self._labelled(getattr(module, name), label))

    def _labelled(self, function, label):
        def call(*args, **kwargs):
            kept, self.phase = self.phase, label
            try:
                return function(*args, **kwargs)
            finally:
                self.phase = kept
        return call

    def summary(self) -> list[dict]:
        return [{"phase": k.split("|")[0], "scene": int(k.split("|")[1]), "query": k.split("|")[2], "calls": c, "rays": r, "seconds": s}
                for k, (c, r, s) in sorted(self.counts.items())]


def _random_rays(triangles: np.ndarray, offset: float, count: int, query: str, rng) -> tuple:
    """`count` random rays in a unit-scaled scene: occlusion segments between two random surface
    points (area-uniform), or first-hit rays from a surface point in a random direction."""
    a, b, c = triangles[:, 0].astype(np.float64), triangles[:, 1].astype(np.float64), triangles[:, 2].astype(np.float64)
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    normal = cross / np.where(area > 0, area, 1.0)[:, None]

    def points(n):
        tri = np.searchsorted(np.cumsum(area) / area.sum(), rng.random(n))
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        return a[tri] + u[:, None] * (b - a)[tri] + v[:, None] * (c - a)[tri] + offset * normal[tri]

    start = points(count)
    if query == "OCCLUDED":  # trimmed at both ends by the ray offset, as Visibility.visible_lifted does
        direction = points(count) - start
        trim = offset / np.maximum(np.linalg.norm(direction, axis=1), 1e-12)
        start = start + trim[:, None] * direction
        return start.astype(np.float32), direction.astype(np.float32), (1.0 - 2.0 * trim).astype(np.float32)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    return start.astype(np.float32), direction.astype(np.float32), np.full(count, 2.0, dtype=np.float32)


def _cast(raw, origins, directions, dists, query: str, calls: list, share: int) -> None:
    """`share` times, the pool's rays in `calls` chunks through raw EmbreeScene.run."""
    for _ in range(share):
        for s, e in calls:
            raw.run(origins[s:e], directions[s:e], query=query, dists=dists[s:e].copy())


def raw_bound(tally: RayTally, pool: int = 1 << 20, chunk: int = 1 << 17, most: int = 1 << 25) -> dict:
    """Seconds raw EmbreeScene.run takes for as many random rays of each kind, in the same scene, as
    the bake cast: one thread, and two threads each casting half (a pool of rays replayed; beyond
    `most` rays of a kind the time of `most` is scaled linearly)."""
    rng = np.random.default_rng(7)
    kinds = {}
    for row in tally.summary():
        kinds[(row["scene"], row["query"])] = kinds.get((row["scene"], row["query"]), 0) + row["rays"]
    out = []
    for (index, query), rays in sorted(kinds.items()):
        raw, triangles, offset = tally.scenes[index]
        origins, directions, dists = _random_rays(triangles, offset, pool, query, rng)
        calls = [(s, min(s + chunk, pool)) for s in range(0, pool, chunk)]
        needed = max(1, math.ceil(min(rays, most) / pool))
        rays_of_kind = (raw, origins, directions, dists, query, calls)
        times = {}
        for threads in (1, 2):
            start = time.perf_counter()
            workers = [threading.Thread(target=_cast, args=(*rays_of_kind, math.ceil(needed / threads)))
                       for _ in range(threads)]
            for w in workers:
                w.start()
            for w in workers:
                w.join()
            cast_rays = threads * math.ceil(needed / threads) * pool
            times[threads] = (time.perf_counter() - start) * rays / cast_rays
        out.append({"scene": index, "query": query, "rays": rays, "triangles": len(triangles),
                    "seconds_1_thread": times[1], "seconds_2_threads": times[2], "rays_per_second_1_thread": rays / times[1]})
    return {"kinds": out, "seconds_1_thread": sum(k["seconds_1_thread"] for k in out),
            "seconds_2_threads": sum(k["seconds_2_threads"] for k in out)}


def child(spec: dict) -> dict:
    import radiosity_addon.bake as bake_module
    from radiosity_addon.settings import BakeSettings

    scene = scene_of(spec["scene"])
    if spec.get("keep_winding"):  # diagnostic: no face is turned before the bake
        from radiosity_addon.preparation import prepare
        from radiosity_addon.preparation.orientation import Orientation

        def kept(scene, *args, **kwargs):
            unturned = [np.zeros(s.patch_count, dtype=bool) for s in scene.surfaces]
            return Orientation(unturned, unturned, unturned, [])

        prepare.orient = kept
    settings = BakeSettings(spacing=spec["spacing"], texel_size=spec["texel_size"], threshold=spec["threshold"])
    tally = RayTally() if spec.get("rays") else None
    if tally is not None:
        tally.install(bake_module)
    profiler = None
    if spec.get("profile"):
        import cProfile

        profiler = cProfile.Profile()
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    start = time.perf_counter()
    if profiler is not None:
        profiler.enable()
    result = bake_module.bake(scene, settings)
    if profiler is not None:
        profiler.disable()
    wall = time.perf_counter() - start
    r = result.report
    out = {"wall_seconds": wall, "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
           "rss_before_bytes": rss_before, "texels": r.texel_count or r.vpl_count, "two_level": r.texel_count > 0,
           "elements": r.vpl_count, "solve_method": r.solve_method, "gathers": r.gathers, "links": r.links,
           "report_rays_cast": r.rays_cast, "residual": r.residual, "converged": r.converged, "phases": r.seconds,
           "occlusion": next((e.enabled for e in r.effects if e.name == "occlusion"), None), "notes": r.notes}
    if spec.get("save"):
        arrays = {}
        for k, lm in enumerate(result.lightmaps):
            if lm is not None:
                arrays[f"px{k}"], arrays[f"uv{k}"] = lm.pixels, lm.uv
        np.savez(spec["save"], **arrays)
    if tally is not None:
        out["rays"] = tally.summary()
        out["raw_bound"] = raw_bound(tally)
    if profiler is not None:
        import pstats

        stats = pstats.Stats(profiler).stats
        entries = [{"function": f"{Path(f).name}:{line}({name})", "calls": nc, "tottime": tt, "cumtime": ct}
                   for (f, line, name), (cc, nc, tt, ct, _) in stats.items()]
        out["profile"] = {"by_tottime": sorted(entries, key=lambda e: -e["tottime"])[:20],
                          "by_cumtime": sorted(entries, key=lambda e: -e["cumtime"])[:20]}
    return out


def run_child(spec: dict, timeout: float = 1800.0) -> dict:
    load = os.getloadavg()[0]
    done = subprocess.run([sys.executable, "-m", __spec__.name, "--child", json.dumps(spec)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)
    if done.returncode != 0:
        raise RuntimeError(f"bake {spec} failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}")
    return json.loads(done.stdout.strip().splitlines()[-1]) | {"load_before": load}


class Bakes:
    """Our bakes by (scene, texel size, spacing, threshold), each measured once per run of this bench:
    medians of cfg runs (more than one only while a run takes under repeat_below_seconds); the first
    run's lightmaps saved when asked (a later request for them bakes the case again if needed)."""

    def __init__(self, cfg: dict, scratch: Path) -> None:
        self.cfg, self.scratch, self.rows = cfg, scratch, {}

    def get(self, scene: str, texel_size: float, spacing: float, threshold: float, save: bool = False) -> dict:
        key = f"{scene}|{texel_size:g}|{spacing:g}|{threshold:g}"
        row = self.rows.get(key)
        if row is not None and (row["lightmaps"] or not save):
            return row
        path = str(self.scratch / f"{key.replace('|', '_')}.npz") if save else None
        spec = {"scene": scene, "texel_size": texel_size, "spacing": spacing, "threshold": threshold, "save": path,
                "keep_winding": self.cfg.get("keep_winding", False)}
        counted = [scene, texel_size, spacing] in self.cfg["ray_cases"] and threshold == self.cfg["threshold"]
        runs = [run_child(dict(spec, rays=counted))]  # counting adds a lock and a clock read per Embree call
        while len(runs) < self.cfg["runs"] and runs[0]["wall_seconds"] < self.cfg["repeat_below_seconds"]:
            runs.append(run_child(dict(spec, save=None)))
        row = dict(runs[0], scene=scene, texel_size=texel_size, spacing=spacing, threshold=threshold, lightmaps=path,
                   wall_runs=[r["wall_seconds"] for r in runs], load_runs=[r["load_before"] for r in runs])
        for name in ("wall_seconds", "peak_rss_bytes"):
            row[name] = statistics.median(r[name] for r in runs)
        row["phases"] = {p: statistics.median(r["phases"].get(p, 0.0) for r in runs) for p in runs[0]["phases"]}
        row["bytes_per_texel"] = row["peak_rss_bytes"] / row["texels"]
        row["net_bytes_per_texel"] = (row["peak_rss_bytes"] - runs[0]["rss_before_bytes"]) / row["texels"]
        self.rows[key] = row
        log(f"  {scene:7s} texel {texel_size:<7g} spacing {spacing:<5g} thr {threshold:<6g}: {row['texels']:>9,} texels "
            f"({row['elements']:,} elements, {row['solve_method']}), {row['wall_seconds']:7.1f} s "
            f"(runs {' '.join(f'{w:.1f}' for w in row['wall_runs'])}), {row['peak_rss_bytes'] / 1e6:6.0f} MB, "
            f"{row['bytes_per_texel']:.0f} B/texel; " + " ".join(f"{p} {s:.1f}" for p, s in row["phases"].items() if s >= 0.05))
        return row


# ---------------------------------------------------------------- 1. scale


def scaling_steps(rows: list[dict]) -> list[dict]:
    """Per spacing, growth between consecutive texel counts: exponent and time(4N) / time(N)."""
    steps = []
    for spacing in sorted({r["spacing"] for r in rows}):
        line = sorted((r for r in rows if r["spacing"] == spacing), key=lambda r: r["texels"])
        for small, large in zip(line, line[1:]):
            growth = math.log(large["texels"] / small["texels"])
            time_exp = math.log(large["wall_seconds"] / small["wall_seconds"]) / growth
            memory_exp = math.log(large["peak_rss_bytes"] / small["peak_rss_bytes"]) / growth
            steps.append({"spacing": spacing, "from": small["texels"], "to": large["texels"], "time_exponent": time_exp,
                          "time_4n_over_n": 4 ** time_exp, "memory_4n_over_n": 4 ** memory_exp})
    return steps


# ---------------------------------------------------------------- 2. against Cycles


def _lightmaps_from(path: str, scene):
    from radiosity_addon.lightmaps.textures import Lightmap

    data = np.load(path)
    out = []
    for k, surface in enumerate(scene.surfaces):
        px = data[f"px{k}"]
        out.append(Lightmap(surface.name, px.shape[1], px.shape[0], px, data[f"uv{k}"]))
    return out


def _texel_sets(scene, lightmaps) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per surface: the texels our receivers use (centres on a triangle) and their emitted radiance."""
    from radiosity_addon.lightmaps.receivers import texel_receivers

    sets = []
    for k, (surface, lm) in enumerate(zip(scene.surfaces, lightmaps)):
        rec = texel_receivers(replace(surface, lightmap_uv=lm.uv, lightmap_size=(lm.width, lm.height)), k)
        sets.append((rec.texel, rec.emission / np.pi))
    return sets


def _gather(images, sets, channels: int = 3) -> np.ndarray:
    return np.concatenate([img.reshape(-1, img.shape[-1])[texel, :channels].astype(np.float64) for img, (texel, _) in zip(images, sets)])


def compare(cfg: dict, case: dict, bakes: Bakes) -> dict:
    """Ours (the sweep) and Cycles (sample counts, seeds) at one texel size, scored on the fair texels."""
    from bench.cycles_ref import SENTINEL, CyclesBaker

    log(f"compare at {case['name']} texels (texel size {case['texel_size']:g})")
    ours_rows = [bakes.get("cornell", case["texel_size"], s, t, save=True) for s, t in case["ours"]]
    scene = scene_of("cornell")
    lightmaps = _lightmaps_from(ours_rows[0]["lightmaps"], scene)
    for row in ours_rows[1:]:
        other = _lightmaps_from(row["lightmaps"], scene)
        assert all(np.array_equal(a.uv, b.uv) for a, b in zip(lightmaps, other)), "lightmap UVs differ between our bakes"
    sets = _texel_sets(scene, lightmaps)
    emitted = np.concatenate([e for _, e in sets])
    baker = CyclesBaker(scene, lightmaps)
    baker.bake(1, seed=0)  # warm-up: kernels and caches
    cycles_bakes = []  # (samples, seed, seconds, values, margin)

    def cycles(samples: int, seed: int, **kwargs) -> np.ndarray:
        """One Cycles bake: its values at our texels (SENTINEL where it baked nothing), emission not added."""
        images, seconds = baker.bake(samples, seed=seed, **kwargs)
        values = _gather(images, sets)
        cycles_bakes.append({"samples": samples, "seed": seed, "seconds": seconds, "texels": int((values > SENTINEL / 2).all(axis=1).sum()),
                             "margin": kwargs.get("margin", 0)})
        log(f"    cycles {samples:5d} spp seed {seed}{' mirrored' if kwargs.get('mirror') else ''}: {seconds:7.1f} s")
        return values

    a, b = cycles(case["ref_spp"], 1), cycles(case["ref_spp"], 2)
    inner = (a > SENTINEL / 2).all(axis=1) & (b > SENTINEL / 2).all(axis=1)
    truth = 0.5 * (a + b)[inner] + emitted[inner]
    mean = float(truth.mean())
    one = pair_noise(a[inner], b[inner])
    floor = one / math.sqrt(2.0)
    ones = np.ones(int(inner.sum()))

    def error(values: np.ndarray) -> dict:
        m = metrics(values[inner], truth, ones, floor)
        return {"rel_rmse_raw": m["rel_rmse"], "rel_rmse": m["rel_rmse_above_floor"], "p95_rel_raw": m["p95_rel"]}

    out = {"name": case["name"], "texel_size": case["texel_size"], "texels_ours": int(len(emitted)), "texels_fair": int(inner.sum()),
           "ref_spp": case["ref_spp"], "ref_rel_noise_one_bake": one / mean, "ref_rel_floor": floor / mean, "ours": [], "cycles": []}
    # The reference pair is itself a Cycles point: its error is its noise.
    ref_seconds = [c["seconds"] for c in cycles_bakes[-2:]]
    out["cycles"].append({"samples": case["ref_spp"], "seconds": statistics.median(ref_seconds), "seconds_runs": ref_seconds,
                          "rel_rmse": one / mean, "rel_rmse_pair": one / mean, "rel_rmse_vs_ref": None, "margin": 0})
    all_texels = None
    if case["all_texels"]:
        mirrored = cycles(case["ref_spp"], 3, mirror=True)
        covered = inner | (mirrored > SENTINEL / 2).all(axis=1)
        border = covered & ~inner
        truth_all = np.where(inner[:, None], 0.5 * (a + b), mirrored)[covered] + emitted[covered]
        floor_all = math.sqrt((inner.sum() * floor**2 + border.sum() * one**2) / covered.sum())
        all_texels = {"covered": covered, "truth": truth_all, "floor": floor_all, "mean": float(truth_all.mean())}
        out.update(texels_all=int(covered.sum()), texels_border=int(border.sum()))

    def error_all(values: np.ndarray) -> float | None:
        if all_texels is None:
            return None
        m = metrics(values[all_texels["covered"]], all_texels["truth"], np.ones(len(all_texels["truth"])), all_texels["floor"])
        return m["rel_rmse_above_floor"]

    for row in ours_rows:
        values = _gather([lm.pixels for lm in _lightmaps_from(row["lightmaps"], scene)], sets)
        out["ours"].append({"spacing": row["spacing"], "threshold": row["threshold"], "seconds": row["wall_seconds"], "elements": row["elements"],
                            "two_level": row["two_level"], **error(values), "rel_rmse_all": error_all(values)})
        e = out["ours"][-1]
        log(f"    ours spacing {row['spacing']:<5g} thr {row['threshold']:<6g}: {row['wall_seconds']:6.1f} s  fair RMSE {e['rel_rmse']:.2%} "
            f"(raw {e['rel_rmse_raw']:.2%})" + (f", all texels {e['rel_rmse_all']:.2%}" if e["rel_rmse_all"] is not None else ""))
    for samples, seeds in case["cycles"].items():
        runs = [cycles(int(samples), 100 + s, margin=16, margin_type="ADJACENT_FACES") for s in range(seeds)]
        seconds = [c["seconds"] for c in cycles_bakes[-seeds:]]
        scores = [error(v + emitted) for v in runs]
        vs_ref = statistics.median(s["rel_rmse"] for s in scores)  # unbiased whichever side has more samples
        pair = pair_noise(runs[0][inner], runs[1][inner]) / mean if seeds >= 2 else None
        out["cycles"].append({"samples": int(samples), "seconds": statistics.median(seconds), "seconds_runs": seconds, "margin": 16,
                              "rel_rmse": vs_ref if vs_ref is not None else pair, "rel_rmse_vs_ref": vs_ref, "rel_rmse_pair": pair,
                              "rel_rmse_raw": statistics.median(s["rel_rmse_raw"] for s in scores),
                              "rel_rmse_all": statistics.median(error_all(v + emitted) for v in runs) if all_texels is not None else None})
        c = out["cycles"][-1]
        log(f"    cycles {samples:>5s} spp: {c['seconds']:6.1f} s  fair RMSE {c['rel_rmse']:.2%} (vs reference {vs_ref:.2%}, seed pair "
            + (f"{pair:.2%}" if pair is not None else "-") + ")")
    out["cycles_bakes"] = [dict(c, texel_count=len(emitted)) for c in cycles_bakes]
    out["cycles_noise_c"] = [c["rel_rmse_pair"] * math.sqrt(c["samples"]) for c in out["cycles"] if c["rel_rmse_pair"] is not None]
    out["extrapolate"] = bool(case.get("extrapolate"))
    return out


def cycles_time_model(comparisons: list[dict]) -> dict:
    """t = a + b x texels x samples over every Cycles bake, least squares in relative terms."""
    rows = [(c["texel_count"] * c["samples"], c["seconds"]) for comp in comparisons for c in comp["cycles_bakes"] if c["samples"] > 1]
    x, t = np.array([r[0] for r in rows], dtype=float), np.array([r[1] for r in rows])
    design = np.stack([np.ones_like(x), x], axis=1) / t[:, None]
    (a, b), *_ = np.linalg.lstsq(design, np.ones_like(t), rcond=None)
    residual = (a + b * x) / t - 1.0
    return {"a_seconds": float(a), "b_seconds_per_texel_sample": float(b), "bakes": len(rows), "largest_relative_residual": float(np.abs(residual).max())}


def fronts_table(comp: dict, levels: list[float], model: dict | None, metric: str = "rel_rmse") -> list[dict]:
    """Per error level: each side's time to reach it on its Pareto front (None: not reached; bound:
    its fastest point already beats the level), and where the comparison extrapolates Cycles, its
    time from the model at the samples the noise law asks for."""
    ours = pareto([(o["seconds"], o[metric]) for o in comp["ours"] if o.get(metric) is not None])
    cyc = pareto([(c["seconds"], c[metric]) for c in comp["cycles"] if c.get(metric) is not None])
    noise_c = statistics.median(comp["cycles_noise_c"]) if comp["cycles_noise_c"] else None
    table = []
    for level in levels:
        a, b = time_to_reach(ours, level), time_to_reach(cyc, level)
        modelled = None
        if model is not None and noise_c is not None:
            modelled = model["a_seconds"] + model["b_seconds_per_texel_sample"] * comp["texels_ours"] * (noise_c / level) ** 2
        table.append({"level": level, "ours_seconds": a, "ours_bound": bool(ours and level >= ours[0][1]),
                      "cycles_seconds": b, "cycles_bound": bool(cyc and level >= cyc[0][1]), "cycles_model_seconds": modelled,
                      "ours_over_cycles": a / b if a and b else None,
                      "ours_over_cycles_model": a / modelled if a and modelled else None})
    return table


# ---------------------------------------------------------------- publishing


def derive(data: dict) -> dict:
    """The figures computed from the measured rows (also what --replot recomputes)."""
    scale = data["scale"]
    cornell = [r for r in scale if r["scene"] == "cornell"]
    data["scaling_steps"] = scaling_steps(cornell)
    data["cycles_model"] = cycles_time_model(data["compare"]) if data["compare"] else None
    for comp in data["compare"]:
        comp["table"] = fronts_table(comp, LEVELS, data["cycles_model"])
        if any(o.get("rel_rmse_all") is not None for o in comp["ours"]):
            comp["table_all_texels"] = fronts_table(comp, LEVELS, None, "rel_rmse_all")
    spreads = [max(r["wall_runs"]) / min(r["wall_runs"]) - 1 for r in data.get("our_bakes", scale) if len(r["wall_runs"]) > 1]
    loads = [x[1] for x in data.get("load", [])]
    data["noise"] = {"runs_spread_median": statistics.median(spreads) if spreads else None, "runs_spread_max": max(spreads, default=None),
                     "load1_median": statistics.median(loads) if loads else None, "load1_max": max(loads, default=None)}
    targets = {}
    for r in scale:
        if r["texels"] >= 0.9e6:
            name = f"{r['scene']} {r['texels'] / 1e6:.2f}M spacing {r['spacing']:g}"
            targets[f"{name}: seconds <= 180"] = [r["wall_seconds"], r["wall_seconds"] <= TARGETS["seconds_1m"]]
            targets[f"{name}: peak <= 4 GB"] = [r["peak_rss_bytes"] / 1e9, r["peak_rss_bytes"] <= TARGETS["peak_bytes_1m"]]
    production = [r for r in scale if r["texels"] >= 0.9e6]
    worst = max(production, key=lambda r: r["bytes_per_texel"]) if production else None
    if worst is not None:
        targets["largest peak bytes per texel at 1M texels <= 4096"] = [worst["bytes_per_texel"], worst["bytes_per_texel"] <= TARGETS["bytes_per_texel"]]
    if data["scaling_steps"]:
        step = max(data["scaling_steps"], key=lambda s: s["time_4n_over_n"])
        targets["largest time(4N)/time(N) <= 4.6"] = [step["time_4n_over_n"], step["time_4n_over_n"] <= TARGETS["time_4n_over_n"]]
    for comp, goal in zip(data["compare"], (TARGETS["ratio_10k"], TARGETS["ratio_250k"], TARGETS["ratio_250k"])):
        comp["ratios"] = level_ratios(comp)
        worst = max(comp["ratios"], key=lambda r: r["ratio"], default=None)
        name = (f"{comp['name']}: ours / Cycles at equal fair RMSE <= {goal:g} at every level from "
                f"{TARGET_LEVELS[0]:.0%} down that ours reaches (worst level)")
        targets[name] = [worst["ratio"], worst["ratio"] <= goal] if worst else [float("nan"), False]  # nan: no common level
    data["targets"] = targets
    return data


def level_ratios(comp: dict) -> list[dict]:
    """Ours over Cycles at each of TARGET_LEVELS that our front reaches: Cycles' measured time where
    it was measured to that level (and the size is not extrapolated), else its time by the model.
    Where our fastest bake already beats the level, its time is an upper bound on ours, and so is
    the ratio ("ours_bound")."""
    rows = []
    for e in comp["table"]:
        if e["level"] not in TARGET_LEVELS or e["ours_seconds"] is None:
            continue
        measured = e["cycles_seconds"] is not None and not e["cycles_bound"] and not comp.get("extrapolate")
        cycles_seconds = e["cycles_seconds"] if measured else e["cycles_model_seconds"]
        if cycles_seconds:
            rows.append({"level": e["level"], "ours_seconds": e["ours_seconds"], "ours_bound": e["ours_bound"],
                         "cycles_seconds": cycles_seconds, "cycles": "measured" if measured else "model",
                         "ratio": e["ours_seconds"] / cycles_seconds})
    return rows


def _fmt(seconds, bound=False) -> str:
    return "-" if seconds is None else (f"<={seconds:.1f}" if bound else f"{seconds:.1f}")


def print_tables(data: dict) -> None:
    log("\n## Scale (residual 1e-3; median wall of the runs; peak RSS of the child)")
    log("| scene | texel size | spacing | texels | elements | solve | wall s | runs s | peak MB | B/texel | phases s |")
    log("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(data["scale"], key=lambda r: (r["scene"], r["spacing"], r["texels"])):
        phases = ", ".join(f"{p} {s:.1f}" for p, s in r["phases"].items() if s >= 0.05)
        log(f"| {r['scene']} | {r['texel_size']:g} | {r['spacing']:g} | {r['texels']:,} | {r['elements']:,} | {r['solve_method']} | "
            f"{r['wall_seconds']:.1f} | {' '.join(f'{w:.1f}' for w in r['wall_runs'])} | {r['peak_rss_bytes'] / 1e6:.0f} | {r['bytes_per_texel']:.0f} | {phases} |")
    log("\n| spacing | texels from -> to | time exponent | time(4N)/time(N) | memory(4N)/memory(N) |")
    log("|---|---|---|---|---|")
    for s in data["scaling_steps"]:
        log(f"| {s['spacing']:g} | {s['from']:,} -> {s['to']:,} | {s['time_exponent']:.2f} | {s['time_4n_over_n']:.2f} | {s['memory_4n_over_n']:.2f} |")
    for comp in data["compare"]:
        log(f"\n## Against Cycles at {comp['name']} texels: fair texels {comp['texels_fair']:,} of {comp['texels_ours']:,}; reference 2 x "
            f"{comp['ref_spp']} spp, noise of one bake {comp['ref_rel_noise_one_bake']:.2%}, of their mean {comp['ref_rel_floor']:.2%}")
        for key, label in (("table", "fair texels"), ("table_all_texels", "all texels, Cycles with its default margin")):
            if key not in comp:
                continue
            log(f"| error ({label}) | ours s | Cycles s | ours / Cycles | Cycles s by the model | ours / model |")
            log("|---|---|---|---|---|---|")
            for e in comp[key]:
                ratio = "-" if e["ours_over_cycles"] is None or (e["ours_bound"] and e["cycles_bound"]) else f"{e['ours_over_cycles']:.2f}"
                model_ratio = "-" if e["ours_over_cycles_model"] is None else f"{e['ours_over_cycles_model']:.3f}"
                log(f"| {e['level']:.1%} | {_fmt(e['ours_seconds'], e['ours_bound'])} | {_fmt(e['cycles_seconds'], e['cycles_bound'])} | {ratio} | "
                    f"{_fmt(e['cycles_model_seconds'])} | {model_ratio} |")
    if data.get("cycles_model"):
        m = data["cycles_model"]
        log(f"\nCycles time model: t = {m['a_seconds']:.2f} s + {m['b_seconds_per_texel_sample'] * 1e6:.3f} us x texels x samples "
            f"({m['bakes']} bakes, largest relative residual {m['largest_relative_residual']:.0%})")
    for case in data.get("rays", []):
        b = case["raw_bound"]
        log(f"\n## Raw Embree bound, {case['scene']} at {case['texels']:,} texels (spacing {case['spacing']:g}): bake {case['wall_seconds']:.1f} s, "
            f"{sum(r['rays'] for r in case['rays']) / 1e6:.1f} M rays (report.rays_cast {case['report_rays_cast'] / 1e6:.1f} M); raw bound "
            f"{b['seconds_1_thread']:.2f} s on one thread, {b['seconds_2_threads']:.2f} s on two: ours / bound = "
            f"{case['wall_seconds'] / b['seconds_1_thread']:.1f} / {case['wall_seconds'] / b['seconds_2_threads']:.1f}")
        for r in case["rays"]:
            log(f"  {r['phase']:22s} scene {r['scene']} {r['query']:9s} {r['rays'] / 1e6:8.2f} M rays in {r['calls']:6d} calls, "
                f"{r['seconds']:.2f} s inside run ({r['rays'] / max(r['seconds'], 1e-9) / 1e6:.1f} M/s)")
    log("\n## Targets")
    for name, (value, met) in data["targets"].items():
        log(f"  {'met ' if met else 'MISSED'}  {name}: {value:.3g}")
    n = data["noise"]
    if n["load1_median"] is not None:
        log(f"  noise: 1-min load average median {n['load1_median']:.1f}, max {n['load1_max']:.1f} on {data['cpus']} CPUs; "
            f"spread of repeated runs (max/min - 1) median {n['runs_spread_median'] or 0:.0%}, max {n['runs_spread_max'] or 0:.0%}")
    if data.get("profile"):
        log("\n## cProfile, top by own time (main thread)")
        for e in data["profile"]["by_tottime"][:15]:
            log(f"  {e['tottime']:7.2f} s own {e['cumtime']:7.2f} s cum {e['calls']:>9} calls  {e['function']}")


def plots(data: dict, out: Path) -> list[Path]:
    """The scaling and the against-Cycles plots (those the run has parts for); returns them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    drawn = []
    if data["scale"]:
        drawn.append(_plot_scaling(data, out, plt))
    if data["compare"]:
        drawn.append(_plot_cycles(data, out, plt))
    return drawn


def _plot_scaling(data: dict, out: Path, plt) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    for ax, key, scale, label in ((axes[0], "wall_seconds", 1.0, "whole bake, s"), (axes[1], "peak_rss_bytes", 1e-9, "peak memory, GB")):
        for scene, marker in (("cornell", "o"), ("office", "s")):
            for spacing in sorted({r["spacing"] for r in data["scale"] if r["scene"] == scene}):
                rows = sorted((r for r in data["scale"] if r["scene"] == scene and r["spacing"] == spacing), key=lambda r: r["texels"])
                ax.plot([r["texels"] for r in rows], [r[key] * scale for r in rows], marker=marker, ls="-" if len(rows) > 1 else "",
                        label=f"{scene}, elements at spacing {spacing:g}")
        n = np.geomspace(min(r["texels"] for r in data["scale"]), max(r["texels"] for r in data["scale"]), 10)
        first = min(data["scale"], key=lambda r: r["texels"])
        ax.plot(n, first[key] * scale * (n / first["texels"]) ** 1.1, ":", color="0.5", label="slope N^1.1 (target)")
        ax.axhline({"wall_seconds": TARGETS["seconds_1m"], "peak_rss_bytes": TARGETS["peak_bytes_1m"]}[key] * scale, color="red", lw=0.8, ls="--",
                   label="target at 1M texels")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("lightmap texels")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Bake time and peak memory against lightmap texels (residual 1e-3, each bake in its own process)")
    fig.tight_layout()
    fig.savefig(out / "production_scaling.png", dpi=110)
    plt.close(fig)
    return out / "production_scaling.png"


def error_against_time(ax, ylabel: str, title: str) -> None:
    """A panel of texel error against wall time, both logarithmic, with its labels and legend."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time, s")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def _plot_cycles(data: dict, out: Path, plt) -> Path:
    comps = data["compare"]
    fig, axes = plt.subplots(1, len(comps), figsize=(6.5 * len(comps), 5.2), squeeze=False)
    for ax, comp in zip(axes[0], comps):
        ours = sorted(comp["ours"], key=lambda o: o["seconds"])
        ax.plot([o["seconds"] for o in ours], [o["rel_rmse"] for o in ours], "s", color="tab:red", label="ours (spacing, threshold)")
        front = pareto([(o["seconds"], o["rel_rmse"]) for o in ours])
        ax.plot([p[0] for p in front], [p[1] for p in front], "-", color="tab:red", lw=0.8)
        for o in ours:
            ax.annotate(f"{o['spacing']:g}/{o['threshold']:g}", (o["seconds"], o["rel_rmse"]), textcoords="offset points", xytext=(3, 3), fontsize=6)
        cyc = sorted((c for c in comp["cycles"] if c["rel_rmse"] is not None), key=lambda c: c["seconds"])
        ax.plot([c["seconds"] for c in cyc], [c["rel_rmse"] for c in cyc], "^--", color="tab:blue", label="Cycles (samples per texel)")
        for c in cyc:
            ax.annotate(f"{c['samples']}", (c["seconds"], c["rel_rmse"]), textcoords="offset points", xytext=(3, -9), fontsize=6, color="tab:blue")
        model = data.get("cycles_model")
        if model and comp["cycles_noise_c"]:
            c_noise = statistics.median(comp["cycles_noise_c"])
            spp = np.geomspace(8, 8192, 30)
            ax.plot(model["a_seconds"] + model["b_seconds_per_texel_sample"] * comp["texels_ours"] * spp, c_noise / np.sqrt(spp), ":",
                    color="tab:blue", lw=0.8, label="Cycles by the time model and noise law")
        ax.axhline(comp["ref_rel_floor"], color="0.5", lw=0.8, ls="-.", label="reference noise (subtracted)")
        error_against_time(ax, "texel RMSE / mean, fair texels, reference noise removed",
                           f"Cornell box, {comp['texels_ours']:,} texels")
    fig.tight_layout()
    fig.savefig(out / "production_vs_cycles.png", dpi=110)
    plt.close(fig)
    return out / "production_vs_cycles.png"


def publish(data: dict, out: Path, pictures: Path) -> None:
    """production.json into `out`, stamped, and the plots into `pictures`."""
    data = derive(data)
    pictures.mkdir(parents=True, exist_ok=True)
    drawn = plots(data, pictures)
    results.write(out / "production.json", data, data["command"], pictures=drawn, default=float)
    print_tables(data)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and samples, written to a scratch folder "
                                                             "(never bench/results/ or docs/)")
    parser.add_argument("--replot", action="store_true", help="tables and plots again from <out>/production.json")
    parser.add_argument("--out", type=Path, default=None, help="one folder for the JSON and the plots (default "
                                                                "bench/results/ and docs/, or out/production-quick/ with --quick)")
    parser.add_argument("--parts", default="scale,compare,rays", help="which parts to run (comma-separated: scale, compare, rays)")
    parser.add_argument("--resume", action="store_true", help="keep the parts the checkpoint production-partial.json (in out/, or --out) holds "
                                                              "(written after each part) and run the rest")
    parser.add_argument("--sizes", help="comma-separated names of the Cycles comparisons to run (default all: "
                                        + ", ".join(c["name"] for c in FULL["compare"]) + ")")
    parser.add_argument("--keep-winding", action="store_true", help="diagnostic: our bakes turn no face before baking "
                                                                   "(prepare.orient stubbed out); never writes to docs/")
    return parser


def _config(args: argparse.Namespace, parser: argparse.ArgumentParser) -> dict:
    """The configuration to run: QUICK or FULL, with only the Cycles comparisons --sizes names."""
    cfg = dict(QUICK if args.quick else FULL, keep_winding=args.keep_winding)
    if args.sizes:
        names = args.sizes.split(",")
        unknown = sorted(set(names) - {c["name"] for c in cfg["compare"]})
        if unknown:
            parser.error(f"unknown size(s) {', '.join(unknown)}; choose from {', '.join(c['name'] for c in cfg['compare'])}")
        cfg["compare"] = [c for c in cfg["compare"] if c["name"] in names]
    return cfg


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    scratch = QUICK_OUT if args.quick else ROOT / "out" / "production-keep-winding" if args.keep_winding else None
    out, pictures = args.out or scratch or RESULTS, args.out or scratch or DOCS
    if scratch is not None and {out.resolve(), pictures.resolve()} & {RESULTS.resolve(), DOCS.resolve()}:
        parser.error("--quick and --keep-winding never write to bench/results/ or docs/")
    parts = set(args.parts.split(","))
    out.mkdir(parents=True, exist_ok=True)
    command = results.command_line(__spec__.name, argv)
    if args.replot:
        data = json.loads((out / "production.json").read_text())
        publish(dict(data, command=data["command"] + "; then " + command), out, pictures)
        return 0
    cfg = _config(args, parser)
    started = time.perf_counter()
    data = {"command": command, "config": cfg, "engine_commit": results.commit(), "cpus": os.cpu_count(),
            "part_seconds": {}, "load": [],
            "scale": [], "compare": [], "rays": [], "profile": None, "our_bakes": []}
    partial = (ROOT / "out" if out == RESULTS else out) / "production-partial.json"  # a checkpoint, not a result
    partial.parent.mkdir(parents=True, exist_ok=True)
    if args.resume and partial.exists():
        kept = json.loads(partial.read_text())
        data.update({k: kept[k] for k in ("scale", "compare", "rays", "profile", "our_bakes", "part_seconds", "load")})
        data["command"] = kept["command"] + "; then " + data["command"]
        started -= sum(kept["part_seconds"].values())

    def checkpoint() -> None:
        partial.write_text(json.dumps(dict(data, load=list(data["load"])), default=float) + "\n")

    loads = threading.Event()

    def watch_load():
        while not loads.wait(15.0):
            data["load"].append([time.perf_counter() - started, *os.getloadavg()])

    threading.Thread(target=watch_load, daemon=True).start()
    with tempfile.TemporaryDirectory(prefix="production_") as scratch:
        bakes = Bakes(cfg, Path(scratch))
        for row in data["our_bakes"]:  # resumed: measured already (their lightmaps are gone)
            bakes.rows[f"{row['scene']}|{row['texel_size']:g}|{row['spacing']:g}|{row['threshold']:g}"] = dict(row, lightmaps=None)
        if "scale" in parts and not data["scale"]:
            _scale_part(cfg, parts, data, bakes, checkpoint)
        if "compare" in parts:
            _compare_part(cfg, data, bakes, checkpoint)
    if "rays" in parts and not data["rays"]:
        _rays_part(cfg, data, bakes, checkpoint)
    loads.set()
    data["total_seconds"] = time.perf_counter() - started
    publish(data, out, pictures)
    partial.unlink(missing_ok=True)  # the run is whole: production.json holds it
    log(f"\ndone in {data['total_seconds'] / 60:.1f} min ({', '.join(f'{k} {v / 60:.1f}' for k, v in data['part_seconds'].items())} min); "
        f"load average over the run: median {statistics.median(x[1] for x in data['load']) if data['load'] else float('nan'):.1f}, "
        f"max {max((x[1] for x in data['load']), default=float('nan')):.1f}; wrote {out}/production.json and the plots")
    return 0


def _scale_part(cfg: dict, parts: set[str], data: dict, bakes: Bakes, checkpoint: Callable[[], None]) -> None:
    """Part 1: our bakes of the Cornell box and the office at every size (saving the lightmaps the
    Cycles comparisons will read)."""
    log("1. scale")
    t = time.perf_counter()
    compared = [c["texel_size"] for c in cfg["compare"]] if "compare" in parts else []
    for spacing in cfg["cornell_spacings"]:
        for texel_size in cfg["cornell_texel_sizes"]:
            bakes.get("cornell", texel_size, spacing, cfg["threshold"], save=texel_size in compared)
    for spacing in cfg["office_spacings"]:
        bakes.get("office", cfg["office_texel_size"], spacing, cfg["threshold"])
    data["scale"] = [r for r in bakes.rows.values() if r["threshold"] == cfg["threshold"]]
    data["part_seconds"]["scale"] = time.perf_counter() - t
    data["our_bakes"] = list(bakes.rows.values())
    checkpoint()


def _compare_part(cfg: dict, data: dict, bakes: Bakes, checkpoint: Callable[[], None]) -> None:
    """Part 2: each Cycles comparison not done yet, checkpointed one by one."""
    log("2. against Cycles")
    for case in cfg["compare"]:
        if any(c["name"] == case["name"] for c in data["compare"]):
            continue
        t = time.perf_counter()
        data["compare"].append(compare(cfg, case, bakes))
        data["part_seconds"][f"compare {case['name']}"] = time.perf_counter() - t
        data["our_bakes"] = list(bakes.rows.values())
        checkpoint()


def _rays_part(cfg: dict, data: dict, bakes: Bakes, checkpoint: Callable[[], None]) -> None:
    """Part 3: the ray phase against the raw Embree bound, and a profiled bake."""
    log("3. raw Embree bound and profile")
    t = time.perf_counter()
    common = {"threshold": cfg["threshold"], "keep_winding": cfg["keep_winding"]}
    for scene, texel_size, spacing in cfg["ray_cases"]:
        row = bakes.rows.get(f"{scene}|{texel_size:g}|{spacing:g}|{cfg['threshold']:g}")  # part 1 counted its rays
        if row is None or "rays" not in row:  # not baked by part 1
            row = run_child({"scene": scene, "texel_size": texel_size, "spacing": spacing, "rays": True, **common})
        data["rays"].append({k: v for k, v in row.items() if k != "profile"} | {"scene": scene, "texel_size": texel_size, "spacing": spacing})
    scene, texel_size, spacing = cfg["profile_case"]
    profiled = run_child({"scene": scene, "texel_size": texel_size, "spacing": spacing, "profile": True, **common})
    data["profile"] = profiled["profile"] | {"scene": scene, "texel_size": texel_size, "spacing": spacing, "wall_seconds": profiled["wall_seconds"]}
    data["part_seconds"]["rays_and_profile"] = time.perf_counter() - t
    checkpoint()


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        print(json.dumps(child(json.loads(sys.argv[2])), default=float))
        sys.exit(0)
    sys.exit(main())
