"""Engine benchmark: how the bake's time grows with the number of VPLs, its memory, what each speed
lever bought, the ray phase against raw Embree on the same rays, and how fast a cancel is honoured
in each phase. Cornell box, threshold 1e-3, occlusion on.

    .venv/bin/python -m bench.engine_bench [--runs 3] [--baseline 80d0671]   # ~14 min; writes bench/results/, docs/
    .venv/bin/python -m bench.engine_bench --quick    # every step on small bakes, ~2 min; writes out/engine-bench-quick/
    .venv/bin/python -m bench.engine_bench --replot   # derived figures and the plot again from bench/results/engine_bench.json

Prints the figures and writes bench/results/engine_bench.json (stamped) and the plot
docs/engine_scaling.png (`--replot` recomputes the derived figures from the JSON's rows and redraws
it). `--quick`, or an `--out` of its own, writes both into that folder, never docs/. Not a timed test: numbers depend on the machine
and on what else runs on it, so every comparison is a ratio within one run of this script, each bake
in its own process (peak memory is that process's maximum resident set), medians over the runs.

- Scaling: spacings giving about 5k, 10k, 19k and 77k VPLs, each solved on the cluster links
  (method "hierarchical") and, where the dense matrix fits, on it (method "accelerated"): where they
  cross (`crossover_elements`, interpolated in log-log) sets solver.DENSE_UP_TO. time(4N) / time(N) from the hierarchical rows about 4x apart; the
  two methods' radiosities are compared wherever both ran (RMSE over the mean, reflectors).
- Levers, at spacing 0.1 (2,977 VPLs): the baseline engine as of `--baseline` (plain progressive
  shooting with per-shooter factors, extracted with `git archive` into a temporary directory), today's kernel solved by shooting
  (method "southwell": factors per shooter, each pair traced from both ends), the factor matrix
  with one thread and with one per CPU, and the cluster links. Radiosity differences are against
  the default bake.
- Ray phase: the matrix assembly (and, separately, the cluster walk) on one thread records the first K calls of
  `Visibility.visible_lifted` (the exact float32 arrays handed to `EmbreeScene.run`, and the time of
  the whole call, set-up included); the same arrays are then replayed through the same `run` call
  by call. Ratio = raw seconds / visible_lifted seconds on the same rays (target >= 0.70).
- Cancel: a bake of about 10k VPLs in a thread (dense matrix), and one of about 19k on the cluster
  links, is cancelled the first time its progress names each phase; the latency is the time from
  the cancel flag to BakeCancelled.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench import results
from bench.results import DOCS, RESULTS, ROOT

SCALING_SPACINGS = (0.077, 0.055, 0.0385, 0.01925)  # about 5k, 10k, 19k, 77k VPLs on the Cornell box
QUICK_SCALING_SPACINGS = (0.2, 0.1)  # about 0.9k and 3k VPLs: every step of the bench, in minutes
RESULT = RESULTS / "engine_bench.json"
PLOT = DOCS / "engine_scaling.png"
QUICK_OUT = ROOT / "out" / "engine-bench-quick" / "engine_bench.json"  # out/ is git-ignored
DENSE_LARGEST_SPACING = 0.03  # finer than this the dense matrix does not fit (77k VPLs: 24 GB)
LEVER_SPACING = 0.1


def child(package_root: str, spacing: float, method: str, workers: int, save: str | None) -> dict:
    """One bake in this process (run by `measure` in a fresh interpreter), by the engine under
    `package_root`: this repository's, or the baseline's copy that `git archive` extracted."""
    sys.path.insert(0, package_root)  # which engine is measured: the one path edit this bench makes
    import radiosity_addon.bake as bake_module
    from radiosity_addon.scenes import cornell_box
    from radiosity_addon.settings import BakeSettings

    if method != "default" or workers:  # this repository's engine only: the stages are where the bake calls them
        from radiosity_addon.stages import lighting, transport

        solve, kernel = lighting.solve, transport.ShotKernel
        lighting.solve = lambda *a, **k: solve(*a, **({**k, "method": method} if method != "default" else k))
        if workers:
            transport.ShotKernel = lambda *a, **k: kernel(*a, **{**k, "workers": workers})
    start = time.perf_counter()
    result = bake_module.bake(cornell_box(), BakeSettings(spacing=spacing, threshold=1e-3, visibility="on"))
    wall = time.perf_counter() - start
    if save:
        np.save(save, result.element_radiosity)
    report = result.report
    return {
        "wall_seconds": wall,
        "solve_seconds": report.seconds.get("solve", 0.0),
        "vpls": report.vpl_count,
        "shots": report.shots,
        "gathers": getattr(report, "gathers", 0),
        "method": getattr(report, "solve_method", ""),
        "links": getattr(report, "links", 0),
        "rays": report.rays_cast,
        "residual": report.residual,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def measure(package_root: Path, spacing: float, method: str = "default", workers: int = 0, runs: int = 1,
            save: str | None = None) -> dict:
    """Median of `runs` bakes, each in a fresh process."""
    rows = []
    for k in range(runs):
        command = [sys.executable, "-m", __spec__.name, "--child", str(package_root), str(spacing), method, str(workers),
                   save if k == 0 and save else ""]
        done = subprocess.run(command, capture_output=True, text=True, check=True, cwd=ROOT)
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    out = dict(rows[0])
    for key in ("wall_seconds", "solve_seconds", "peak_rss_mb"):
        out[key] = statistics.median(r[key] for r in rows)
    out["wall_seconds_runs"] = [r["wall_seconds"] for r in rows]
    return out


@contextlib.contextmanager
def auto_picks(method: str):
    """While inside, the solver's "auto" picks `method` ("accelerated": the dense matrix,
    "hierarchical": the cluster links, "auto": as usual) by moving solver.DENSE_UP_TO."""
    from radiosity_addon.solvers import solver

    kept = solver.DENSE_UP_TO
    solver.DENSE_UP_TO = {"auto": kept, "accelerated": 10**9, "hierarchical": 0}[method]
    try:
        yield
    finally:
        solver.DENSE_UP_TO = kept


def ray_phase(spacing: float, keep: int, runs: int, method: str = "accelerated") -> dict:
    import radiosity_addon.bake as bake_module
    from radiosity_addon.scenes import cornell_box
    from radiosity_addon.settings import BakeSettings
    from radiosity_addon.solvers.kernel import ShotKernel
    from radiosity_addon.stages import transport as stage  # where the bake makes its tracers and kernel
    from radiosity_addon.transport.visibility import Visibility

    class Recording(Visibility):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.raw = self._scene
            self.calls, self.seconds = [], []
            outer = self

            class Scene:
                def run(self, origins, directions, query="OCCLUDED", dists=None, **more):
                    if query == "OCCLUDED" and len(outer.calls) < keep:  # visible_lifted's rays, not the probes
                        outer.calls.append((origins, directions, dists))
                    return outer.raw.run(origins, directions, query=query, dists=dists, **more)

            self._scene = Scene()

        def visible_lifted(self, start, end):
            before = len(self.calls)
            t = time.perf_counter()
            result = super().visible_lifted(start, end)
            if len(self.calls) > before:
                self.seconds.append(time.perf_counter() - t)
            return result

    results, made = [], []
    for _ in range(runs):
        made.clear()
        stage.Visibility = lambda *a, **k: made.append(Recording(*a, **k)) or made[-1]
        stage.ShotKernel = lambda *a, **k: ShotKernel(*a, **{**k, "workers": 1})
        try:
            with auto_picks(method):
                bake_module.bake(cornell_box(), BakeSettings(spacing=spacing, threshold=1e-3, visibility="on"))
        finally:
            stage.Visibility, stage.ShotKernel = Visibility, ShotKernel
        vis = made[0]
        n = len(vis.seconds)
        calls = vis.calls[:n]
        solver_seconds = float(sum(vis.seconds))
        raw = []
        for _ in range(3):
            t = time.perf_counter()
            for origins, directions, dists in calls:
                vis.raw.run(origins, directions, query="OCCLUDED", dists=dists)
            raw.append(time.perf_counter() - t)
        rays = int(sum(len(c[0]) for c in calls))
        results.append({"calls": n, "rays": rays, "visible_lifted_seconds": solver_seconds, "raw_seconds": min(raw),
                        "ratio": min(raw) / solver_seconds})
    return {"spacing": spacing, "method": method, "median_ratio": statistics.median(r["ratio"] for r in results),
            "target_ratio": 0.70, "runs": results}


def cancel_latency(spacing: float, method: str = "auto") -> dict:
    return {phase: cancel_latency_in(phase, spacing, method)
            for phase in ("lightmap UVs", "effects", "form factors", "shooting")}


def cancel_latency_in(phase: str, spacing: float, method: str) -> float | None:
    """Seconds from the first progress of `phase` to the bake's BakeCancelled (None: the phase
    never reported progress)."""
    from radiosity_addon.bake import bake
    from radiosity_addon.scenes import cornell_box
    from radiosity_addon.settings import BakeCancelled, BakeSettings

    flag = {"at": None}

    def progress(p):
        if p.phase == phase and flag["at"] is None:
            flag["at"] = time.perf_counter()

    def should_cancel():
        return flag["at"] is not None

    outcome = {}

    def run():
        try:
            bake(cornell_box(), BakeSettings(spacing=spacing, threshold=1e-3, visibility="on"), progress, should_cancel)
            outcome["finished"] = time.perf_counter()
        except BakeCancelled:
            outcome["cancelled"] = time.perf_counter()

    with auto_picks(method):
        worker = threading.Thread(target=run)
        worker.start()
        worker.join()
    return outcome["cancelled"] - flag["at"] if "cancelled" in outcome else None


def scaling_steps(rows: list) -> list[dict]:
    """Growth between the rows about 4x the VPLs apart (5k -> 19k -> 77k): time ratio, exponent,
    time(4N) / time(N) at that exponent, and the peak-memory ratio."""
    steps = []
    for small in rows:
        large = min((r for r in rows if r["vpls"] >= 3 * small["vpls"]), key=lambda r: r["vpls"], default=None)
        if large is None:
            continue
        growth = large["wall_seconds"] / small["wall_seconds"]
        exponent = float(np.log(growth) / np.log(large["vpls"] / small["vpls"]))
        steps.append({"from": small["vpls"], "to": large["vpls"], "time_ratio": growth, "exponent": exponent,
                      "time_4n_over_n": 4 ** exponent, "memory_ratio": large["peak_rss_mb"] / small["peak_rss_mb"]})
    return steps


def crossover_elements(rows: list) -> float | None:
    """VPL count where the dense matrix stops being faster than the cluster links: the ratio of their
    wall times at each spacing both ran, interpolated linearly in log(VPLs)-log(ratio) between the
    last spacing where dense wins and the first where it loses; None if it never loses."""
    dense = {r["spacing"]: r for r in rows if r.get("method") == "accelerated"}
    points = sorted((r["vpls"], dense[r["spacing"]]["wall_seconds"] / r["wall_seconds"])
                    for r in rows if r.get("method") == "hierarchical" and r["spacing"] in dense)
    for (n0, q0), (n1, q1) in zip(points, points[1:]):
        if q0 < 1.0 <= q1:
            f = -np.log(q0) / (np.log(q1) - np.log(q0))
            return float(np.exp(np.log(n0) + f * (np.log(n1) - np.log(n0))))
    return None


def derived(data: dict) -> dict:
    """The figures computed from the rows (by a run and again by --replot)."""
    steps = scaling_steps([r for r in data["scaling"] if r.get("method") == "hierarchical"])
    exponent = max(step["exponent"] for step in steps)
    return {"scaling_steps": steps, "scaling_exponent": exponent, "time_4n_over_n": 4 ** exponent,
            "crossover_vpls": crossover_elements(data["scaling"])}


def plot_scaling(data: dict, path: Path) -> None:
    """Whole-bake seconds against VPLs: the engine on the cluster links and on the dense matrix
    (this bench) beside the baseline engine, plain progressive shooting (the accuracy study's rows
    kept in bench/results/accuracy_baseline.json; Cornell box, threshold 1e-3), with
    slopes N^1.5 (the sub-quadratic target, time(4N) <= 8 time(N)) and N^2 for reference,
    drawn from the hierarchical curve's first point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for method, colour, label in (("hierarchical", "tab:red", "cluster links + GMRES (this bench)"),
                                  ("accelerated", "tab:orange", "dense factor matrix + GMRES (this bench)")):
        rows = [r for r in data["scaling"] if r.get("method", "accelerated") == method]
        if rows:
            ax.plot([r["vpls"] for r in rows], [r["wall_seconds"] for r in rows], "o-", color=colour, label=label)
    rows = [r for r in data["scaling"] if r.get("method", "accelerated") == "hierarchical"] or data["scaling"]
    n = np.array([r["vpls"] for r in rows], dtype=float)
    t = np.array([r["wall_seconds"] for r in rows])
    lever = data["levers"]
    shooting = next((v for k, v in lever.items() if k.startswith("baseline")), None)
    baseline_path = RESULTS / "accuracy_baseline.json"
    if baseline_path.exists():
        before = sorted((r["vpls"], r["seconds"]) for r in json.loads(baseline_path.read_text())["rows"] if r["scene"] == "cornell")
        ax.plot([b[0] for b in before], [b[1] for b in before], "s-", color="0.5", label="baseline: progressive shooting (accuracy_baseline.json)")
    if shooting is not None:
        ax.plot([shooting["vpls"]], [shooting["wall_seconds"]], "s", color="0.3", label="baseline, re-run by this bench")
    grid = np.geomspace(n.min(), n.max(), 20)
    for power, style in ((1.5, ":"), (2.0, "--")):
        ax.plot(grid, t[0] * (grid / n[0]) ** power, style, color="tab:blue", lw=0.8, label=f"slope N^{power:g} from the first point")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("VPLs (Cornell box, residual 1e-3)")
    ax.set_ylabel("whole bake, s (median of runs)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Bake time against VPLs: cluster links' largest exponent {data['scaling_exponent']:.2f} (target <= 1.5)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _arguments(argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--baseline", default="80d0671", help="commit of the baseline engine (progressive shooting)")
    parser.add_argument("--rays-calls", type=int, default=40, help="visible_lifted calls whose rays are recorded")
    parser.add_argument("--out", type=Path, help="results JSON, the plot beside it (default bench/results/engine_bench.json "
                                                   "and docs/engine_scaling.png; with --quick out/engine-bench-quick/)")
    parser.add_argument("--quick", action="store_true", help="every step on small bakes, one run each (never docs/)")
    parser.add_argument("--replot", action="store_true", help="only recompute the derived figures and redraw the plot from --out")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = QUICK_OUT if args.quick else RESULT
    if args.quick and args.out.resolve() == RESULT.resolve():
        parser.error("--quick does not write bench/results/: give another --out")
    if args.quick:
        args.runs = 1
    return args


def main(argv=None) -> int:
    args = _arguments(argv)
    spacings = QUICK_SCALING_SPACINGS if args.quick else SCALING_SPACINGS
    plot_path = PLOT if args.out.resolve() == RESULT.resolve() else args.out.with_name(PLOT.name)
    command = results.command_line(__spec__.name, argv)
    if args.replot:  # the derived figures are recomputed from the rows, then drawn
        data = json.loads(args.out.read_text())
        data.update(derived(data))
        results.write(args.out, data, data["command"] + "; then " + command, pictures=[plot_path], indent=2)
        plot_scaling(data, plot_path)
        print(f"wrote {plot_path}")
        return 0

    scaling, agreement = _scaling(spacings, args.runs)
    figures = _print_scaling(scaling, agreement)
    levers = _levers(args.runs, args.baseline)

    rays = {}
    for method, calls in (("accelerated", args.rays_calls), ("hierarchical", 10 * args.rays_calls)):
        print(f"ray phase vs raw EmbreeScene.run, {method}, Cornell box at spacing {LEVER_SPACING}, first {calls} calls")
        rays[method] = ray_phase(LEVER_SPACING, calls, args.runs, method)
        for r in rays[method]["runs"]:
            print(f"  {r['rays']:,} rays in {r['calls']} calls: visible_lifted {r['visible_lifted_seconds']:.3f} s, raw {r['raw_seconds']:.3f} s, ratio {r['ratio']:.2f}")
        print(f"  median ratio {rays[method]['median_ratio']:.2f} (target >= 0.70)")

    latency = {}
    for method, spacing in ((("accelerated", 0.1), ("hierarchical", 0.1)) if args.quick else
                            (("accelerated", 0.055), ("hierarchical", 0.0385))):
        print(f"cancel latency, {method}, Cornell box at spacing {spacing}")
        latency[method] = cancel_latency(spacing, method)
        for phase, seconds in latency[method].items():
            print(f"  {phase:<14} " + (f"{seconds * 1000:.0f} ms" if seconds is not None else "no progress report in this phase"))

    out = {
        "machine": {"python": platform.python_version(), "processor": platform.processor(), "cpus": os.cpu_count()},
        "scaling": scaling,
        **figures,
        "hierarchical_vs_dense": agreement,
        "levers": levers,
        "ray_phase": rays,
        "cancel_latency_seconds": latency,
    }
    out = results.write(args.out, out, command, pictures=[plot_path], indent=2)
    plot_scaling(out, plot_path)
    print(f"wrote {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out} and {plot_path.name}")
    return 0


def _scaling(spacings, runs: int) -> tuple[list[dict], dict]:
    """Bake time against VPLs: a row per spacing and method, and where both methods baked, how far
    the cluster links are from the dense matrix."""
    print("scaling: Cornell box, threshold 1e-3, median of runs (one run past 10k VPLs), each bake in its own process")
    print(f"  {'method':>12} {'spacing':>8} {'VPLs':>7} {'gathers':>7} {'links':>12} {'rays':>13} {'wall s':>8} {'solve s':>8} {'peak MB':>8}")
    scaling = []
    with tempfile.TemporaryDirectory() as scratch:
        saved = {}
        for spacing in spacings:
            for method in ("hierarchical", "accelerated"):
                if method == "accelerated" and spacing < DENSE_LARGEST_SPACING:
                    continue
                save = str(Path(scratch) / f"{method}-{spacing}.npy")
                row = measure(ROOT, spacing, method, runs=runs if spacing > 0.05 else 1, save=save)
                saved[(method, spacing)] = save
                scaling.append(row | {"spacing": spacing, "method": method})
                print(f"  {method:>12} {spacing:>8g} {row['vpls']:>7} {row['gathers']:>7} {row['links']:>12,} {row['rays']:>13,} "
                      f"{row['wall_seconds']:>8.2f} {row['solve_seconds']:>8.2f} {row['peak_rss_mb']:>8.0f}")
        agreement = {}
        for spacing in spacings:
            if ("accelerated", spacing) in saved:
                a, b = np.load(saved[("accelerated", spacing)]), np.load(saved[("hierarchical", spacing)])
                reflector = a.max(axis=1) < 0.5 * a.max()
                agreement[str(spacing)] = {
                    "rmse_over_mean": float(np.sqrt(np.mean((b - a)[reflector] ** 2)) / a[reflector].mean()),
                    "max_difference_of_peak": float(np.abs(b - a).max() / a.max())}
    return scaling, agreement


def _print_scaling(scaling: list[dict], agreement: dict) -> dict:
    """Print what the scaling rows show; returns the figures derived from them."""
    for spacing, agree in agreement.items():
        print(f"  spacing {spacing}: cluster links against the dense matrix: RMSE / mean {agree['rmse_over_mean']:.2e}, "
              f"largest difference {agree['max_difference_of_peak']:.1e} of the peak")
    hier = [r for r in scaling if r["method"] == "hierarchical"]
    dense = {r["spacing"]: r for r in scaling if r["method"] == "accelerated"}
    for r in hier:
        if r["spacing"] in dense:
            print(f"  {r['vpls']:>6} VPLs: dense / hierarchical time = {dense[r['spacing']]['wall_seconds'] / r['wall_seconds']:.2f}")
    figures = derived({"scaling": scaling})
    steps = figures["scaling_steps"]
    for step in steps:
        print(f"  hierarchical time({step['to']}) / time({step['from']}) = {step['time_ratio']:.1f} for {step['to'] / step['from']:.2f}x the VPLs: "
              f"exponent {step['exponent']:.2f}, time(4N) / time(N) = {step['time_4n_over_n']:.1f} (target <= 8); memory x{step['memory_ratio']:.1f}")
    if figures["crossover_vpls"] is not None:
        print(f"  the dense matrix stops being faster near {figures['crossover_vpls']:,.0f} VPLs")
    return figures


def _levers(runs: int, baseline: str) -> dict:
    """The Cornell box at LEVER_SPACING baked by the baseline engine and by each of today's methods,
    each compared with the dense bake."""
    print(f"levers: Cornell box at spacing {LEVER_SPACING}, median of {runs} runs")
    levers = {}
    with tempfile.TemporaryDirectory() as scratch:
        baseline_root = Path(scratch) / "baseline"
        baseline_root.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", baseline, "radiosity_addon"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(baseline_root)], input=archive.stdout, check=True)
        cases = [
            ("baseline engine (" + baseline + ", shooting)", baseline_root, "default", 0),
            ("today's kernel, shooting", ROOT, "southwell", 0),
            ("factor matrix, 1 thread", ROOT, "accelerated", 1),
            ("factor matrix, one thread per CPU", ROOT, "accelerated", 0),
            ("cluster links (hierarchical), one thread per CPU", ROOT, "hierarchical", 0),
        ]
        reference = str(Path(scratch) / "reference.npy")
        for label, package, method, workers in [cases[3]] + [c for c in cases if c is not cases[3]]:  # the dense bake is the reference
            save = reference if not levers else str(Path(scratch) / "other.npy")
            row = measure(package, LEVER_SPACING, method, workers, runs=runs, save=save)
            if levers:
                a, b = np.load(reference), np.load(save)
                row["max_difference_of_peak"] = float(np.abs(a - b).max() / a.max())
            levers[label] = row
    base = levers[cases[0][0]]["wall_seconds"]
    for label, *_ in cases:
        row = levers[label]
        diff = row.get("max_difference_of_peak")
        print(f"  {label:<42} {row['wall_seconds']:>7.2f} s  {base / row['wall_seconds']:>5.1f}x  rays {row['rays']:>10,}"
              + (f"  differs by {diff:.1e} of the peak" if diff is not None else "  (reference)"))
    return levers


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        root, spacing, method, workers, save = sys.argv[2:7] if len(sys.argv) > 6 else (*sys.argv[2:6], "")
        print(json.dumps(child(root, float(spacing), method, int(workers), save or None)))
        sys.exit(0)
    sys.exit(main())
