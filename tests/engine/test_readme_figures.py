"""Every figure the README (and docs/accuracy.md) quotes is what the committed results hold.

Each document has its claims: strings built here from the results files under bench/results/ (and, for the
settings a figure belongs to, from the code that defines them), which must appear in the document
word for word. Once they are taken out, no number may be left in the prose or the tables of a strict
document (commands and code are not figures): a number the test cannot trace is a failure. For the
other documents the claims listed must hold, and the engine's dense-matrix limit must be stated as
the code has it wherever it is stated.
"""
from __future__ import annotations

import csv
import json
import math
import re
from functools import cache
from pathlib import Path

import pytest

from bench.accuracy_study import preset_fit
from radiosity_addon.estimates import PRESETS, STUDY_DIAGONAL
from radiosity_addon.solvers import solver

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
RESULTS = ROOT / "bench" / "results"

# A number in prose: digits with optional thousands commas, decimals and exponent, whatever follows
# (3.7x, 16k); not the tail of a word (x64, cp311).
NUMBER = re.compile(r"(?<![\w.])[-+−]?\d+(?:,\d{3})*(?:\.\d+)?(?:e[-+−]?\d+)?")


# ---------------------------------------------------------------- the results


def _csv(name: str) -> list[dict]:
    with open(RESULTS / name, newline="") as handle:
        return list(csv.DictReader(handle))


@cache
def study() -> list[dict]:
    return _csv("accuracy.csv")


@cache
def ratios() -> list[dict]:
    return _csv("accuracy_ratio.csv")


@cache
def references() -> list[dict]:
    return _csv("accuracy_reference.csv")


@cache
def study_json() -> dict:
    return json.loads((RESULTS / "accuracy.json").read_text())


@cache
def error_sources() -> dict:
    return json.loads((RESULTS / "error_sources.json").read_text())


@cache
def engine_bench() -> dict:
    return json.loads((RESULTS / "engine_bench.json").read_text())


def ratio(scene: str, metric: str, level: float) -> dict:
    return next(r for r in ratios() if r["scene"] == scene and r["texels"] == "all spacings"
                and r["metric"] == metric and math.isclose(float(r["error_level"]), level))


def ours(scene: str, spacing: float, variant: str) -> dict:
    return next(r for r in study() if r["scene"] == scene and r["method"] == "ours" and r["variant"] == variant
                and math.isclose(float(r["spacing"]), spacing, rel_tol=1e-9))


def cycles(scene: str, spacing: float, samples: int) -> dict:
    return next(r for r in study() if r["scene"] == scene and r["method"] == "cycles" and int(r["samples"]) == samples
                and math.isclose(float(r["spacing"]), spacing, rel_tol=1e-9))


def best_cycles(scene: str) -> dict:
    return min((r for r in study() if r["scene"] == scene and r["method"] == "cycles"), key=lambda r: float(r["rel_rmse"]))


# ---------------------------------------------------------------- how figures are written


def sig(value: float, digits: int = 2) -> str:
    """`digits` significant digits, trailing zeros kept (5.0, 0.76, 17)."""
    if value == 0:
        return "0"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
    return f"{value:.{decimals}f}"


def pct(fraction: float, digits: int = 2) -> str:
    return sig(100 * fraction, digits) + "%"


def secs(value: float) -> str:
    """Seconds as the documents write them: two decimals below 10 s, whole seconds above."""
    return f"{value:.2f} s" if value < 10 else f"{value:.0f} s"


def level(fraction: float) -> str:
    return f"{100 * fraction:g}%"


# ---------------------------------------------------------------- the claims of each document

# Not figures: names with digits and where the method comes from.
NOT_FIGURES = ["3D viewport", "Wallace, Elmquist & Haines, SIGGRAPH 89", "Hanrahan, Salzman & Aupperle 1991",
               "Smits, Arvo & Greenberg 1994"]


def percentile_of_the_p95_metric() -> int:
    """The percentile bench/truth.py scores as `p95_rel`."""
    return int(re.search(r"np\.percentile\(rel, (\d+)\)", (ROOT / "bench" / "truth.py").read_text()).group(1))



CLI_PRODUCTION = RESULTS / "cli_production.json"


@cache
def cli_production() -> dict:
    return json.loads(CLI_PRODUCTION.read_text())


def flags(row: dict) -> str:
    """The settings of a bench bake as the README's command column writes them."""
    return f"`--texel-size {row['texel_size']:g} --spacing {row['spacing']:g} --threshold {row['threshold']:g}`"


def speed_rows() -> list[str]:
    """The README's speed table: each lightmap size of bench/cli_production.py, each of our bakes on
    its Pareto front (error against the whole command's time) beside Cycles' time to that error."""
    rows = []
    for comp in cli_production()["compare"]:
        for o in sorted((o for o in comp["ours"] if o["on_front"]), key=lambda o: o["seconds"]):
            cycles_cell = secs(o["cycles_seconds"]) + (" (extrapolated)" if o["cycles"] == "extrapolated" else "")
            rows.append(f"| {comp['texels']:,} | {flags(dict(o, texel_size=comp['texel_size']))} | {pct(o['rel_rmse'])} | "
                        f"{secs(o['seconds'])} | {cycles_cell} | {sig(o['ratio'])} |")
    return rows


SPEED_HEADER = ("| Lightmap texels | `scripts/bake.py cornell.blend` | texel error | this bake | Cycles | this bake / Cycles |\n"
                "|---|---|---|---|---|---|")


def scale_claims() -> list[str]:
    """The README's sentence on bakes of about a million texels, one per scene of the bench."""
    data = cli_production()
    claims = []
    for row in data["scale"]:
        if row["scene"] == "office" and row["spacing"] != min(r["spacing"] for r in data["scale"] if r["scene"] == "office"):
            continue
        area = data["scenes"][row["scene"]]["area"]
        claims.append(f"{area:,.0f} m², {row['texels']:,} texels: {secs(row['wall_seconds'])}, "
                      f"{row['tree_peak_bytes'] / 1e9:.1f} GB")
    return claims


def readme_claims() -> list[str]:
    manifest = (ROOT / "blender_manifest.toml").read_text()
    major, minor, _ = re.search(r'blender_version_min = "(\d+)\.(\d+)\.(\d+)"', manifest).groups()
    python = re.search(r"python(\d+\.\d+)", (ROOT / ".ci" / "run").read_text()).group(1)
    rows = speed_rows()
    assert len(rows) >= 2  # two sizes, at least one bake on each front
    return [f"For Blender {major}.{minor} or newer", f"You need Python {python} with pip",
            f"on a {cli_production()['cpus']}-core machine", f"median of {cli_production()['config']['runs']} runs",
            *scale_claims(), SPEED_HEADER + "\n" + "\n".join(rows)]


def preset_claims() -> list[str]:
    """The quality presets' table and the study's Cycles comparison (docs/accuracy.md)."""
    claims = [f"| {percentile_of_the_p95_metric()}% of texels within |",
              "Each preset also sets the lightmap's texel size: scene diagonal / "
              + ", ".join(f"{p.lightmap_per_diagonal:.0f} ({p.label})" for p in PRESETS[:-1])
              + f" and {PRESETS[-1].lightmap_per_diagonal:.0f} ({PRESETS[-1].label})"]
    fit = preset_fit(study())
    for p in PRESETS:
        measured = fit["presets"][p.key]
        row = ours("cornell", STUDY_DIAGONAL / p.texels_per_diagonal, f"threshold {p.threshold:g}")
        claims.append(f"| {p.label} | scene diagonal / {p.texels_per_diagonal:.0f} | {level(p.threshold)} of light | "
                      f"{int(row['vpls']):,} | {sig(measured['seconds'])} s | {pct(measured['measured_rmse'])} | "
                      f"{pct(measured['measured_p95'])} |")

    two, one = ratio("cornell", "rel_rmse", 0.02), ratio("cornell", "rel_rmse", 0.01)
    assert two["ours_upper_bound"] == "True" and not one["cycles_seconds"]  # what the sentences say
    best = best_cycles("cornell")
    inner = ratio("cornell", "inner_rel_rmse", 0.01)
    assert float(inner["cycles_seconds"]) < float(inner["ours_seconds"])
    claims += [
        f"our bake reaches {level(0.02)} error in at most {secs(float(two['ours_seconds']))} and Cycles in "
        f"{secs(float(two['cycles_seconds']))}",
        f"At {level(0.01)} ours takes {secs(float(one['ours_seconds']))}",
        f"({pct(float(best['rel_rmse']), 3)} at {best['samples']} samples, in {secs(float(best['seconds']))})",
        f"Cycles is faster: {secs(float(inner['cycles_seconds']))} to our {secs(float(inner['ours_seconds']))} "
        f"at {level(0.01)}",
    ]
    return claims


def _ratio_cells(scene: str, metric: str, error_level: float) -> tuple[str, str, str]:
    """The ours / Cycles / ratio cells of one row of the ratio table in docs/accuracy.md."""
    r = ratio(scene, metric, error_level)
    bound = r["ours_upper_bound"] == "True"
    a = float(r["ours_seconds"])
    ours_cell = ("≤ " if bound else "") + secs(a)
    if not r["cycles_seconds"]:
        best = best_cycles(scene)
        value = best["inner_rel_rmse" if metric.startswith("inner") else metric]
        return ours_cell, f"not reached ({pct(float(value), 3)} at best)", "ours"
    b = float(r["cycles_seconds"])
    if not bound and abs(b / a - 1) < 0.05:
        return ours_cell, secs(b), "even"
    if b >= a:
        return ours_cell, secs(b), f"ours {'≥ ' if bound else ''}{sig(b / a)}x faster"
    return ours_cell, secs(b), f"Cycles {'≤ ' if bound else ''}{sig(a / b)}x faster"


RATIO_ROWS = [
    ("Cornell box", "cornell", "all texels", "rel_rmse", 0.02), ("Cornell box", "cornell", "all texels", "rel_rmse", 0.01),
    ("Cornell box", "cornell", "texels Cycles bakes itself", "inner_rel_rmse", 0.02),
    ("Cornell box", "cornell", "texels Cycles bakes itself", "inner_rel_rmse", 0.01),
    ("Cornell box", "cornell", "95th-percentile texel error", "p95_rel", 0.1),
    ("Cornell box", "cornell", "95th-percentile texel error", "p95_rel", 0.05),
    ("doorway rooms", "doorway", "all texels", "rel_rmse", 0.02), ("doorway rooms", "doorway", "all texels", "rel_rmse", 0.01),
    ("doorway rooms", "doorway", "texels Cycles bakes itself", "inner_rel_rmse", 0.02),
    ("doorway rooms", "doorway", "texels Cycles bakes itself", "inner_rel_rmse", 0.01),
    ("doorway rooms", "doorway", "95th-percentile texel error", "p95_rel", 0.1),
]


def accuracy_claims() -> list[str]:
    config = study_json()["config"]
    floors = [float(r["rel_floor"]) for r in references()]
    claims = preset_claims() + [
        f"at {config['ref_samples']} samples, twice",
        f"{pct(min(floors))}–{pct(max(floors))} of the mean",
        f"Cycles at {min(config['cycles_samples'])} to {max(config['cycles_samples'])} samples",
        f"median of {config['runs']} runs",
        f"{percentile_of_the_p95_metric()}th percentile",
    ]
    for title, scene, texels, metric, error_level in RATIO_ROWS:
        claims.append(f"| {title}, {texels} | {level(error_level)} | " + " | ".join(_ratio_cells(scene, metric, error_level)) + " |")

    finest = max((r for r in study() if r["scene"] == "cornell" and r["method"] == "ours"), key=lambda r: int(r["vpls"]))
    spacing = float(finest["spacing"])
    dense, links = ours("cornell", spacing, "threshold 0.01"), ours("cornell", spacing, "threshold 0.001, cluster links")
    top = max(config["cycles_samples"])
    cyc = cycles("cornell", spacing, top)
    claims += [
        f"spacing {spacing:g} ({int(dense['vpls']):,} points)",
        f"Our bake reaches {pct(float(dense['rel_rmse']))} in {sig(float(dense['seconds']))} s "
        f"({pct(float(links['rel_rmse']))} on the hierarchy links, in {secs(float(links['seconds']))})",
        f"Cycles at {top} samples reaches {pct(float(cyc['rel_rmse']), 3)} in {secs(float(cyc['seconds']))}, and "
        f"{pct(float(cyc['inner_rel_rmse']))} over the texels it bakes itself",
    ]

    at = {t: float(ours("cornell", 0.1, f"threshold {t:g}")["rel_rmse"]) for t in config["thresholds"]}
    claims.append("Cornell box, spacing 0.1: " + " / ".join(pct(at[t], 3) for t in config["thresholds"])
                  + " at " + " / ".join(f"{t:g}" for t in config["thresholds"]))
    for scene, name in (("cornell", "Cornell"), ("doorway", "doorway")):
        spacings = config["reference_spacings"][scene]
        coarse, fine = (float(ours(scene, s, "threshold 0.001")["rel_rmse"]) for s in (spacings[0], spacings[-1]))
        claims.append(f"{pct(coarse)} → {pct(fine)} ({name}, {spacings[0]:g} → {spacings[-1]:g})")
    on = [r for r in study() if r["method"] == "ours" and r["scene"] in ("cornell", "doorway") and r["visibility"] == "on"]
    off = [float(r["rel_rmse"]) for r in study() if r["method"] == "ours" and r["scene"] in ("cornell", "doorway")
           and r["visibility"] == "off"]
    claims.append(f"within {pct(max(float(r['mean_rel']) for r in on), 1)} of the reference")
    claims.append(f"Without visibility the error is {pct(min(off))}–{pct(max(off))}")

    sources = error_sources()
    base = sources["split"]["within half a texel of a block's base"]
    surfaces = [v["rel_rmse"] for k, v in sources["split"].items() if k != "within half a texel of a block's base"]
    claims += [
        f"at spacing {sources['spacing']:g}, {sources['texels']:,} texels, {pct(sources['rel_rmse'], 3)} RMSE",
        f"the {base['texels']} texels within half a texel of a block's base carry {pct(base['share_of_squared_error'])} "
        f"of the squared error (their RMSE is {pct(base['rel_rmse'])})",
        f"the rest is spread over floor, walls, ceiling and blocks ({pct(min(surfaces))}–{pct(max(surfaces))} each)",
        f"the reference's own noise floor there is {pct(sources['reference_rel_floor'])}",
    ]
    top_rows = [float(r["rel_rmse"]) for r in study() if r["scene"] == "cornell" and r["method"] == "cycles"
                and int(r["samples"]) == top]
    claims.append(f"stops at {pct(min(top_rows), 3)}–{pct(max(top_rows))} ({top} samples)")

    fit = preset_fit(study())
    claims.append(f"`{sig(fit['seconds_at_1000'])} s x (N / 1000)^{sig(fit['seconds_exponent'], 3)}` for N points up to "
                  f"{fit['largest_vpls']:,}")
    claims.append(f"grows as `N^{sig(engine_bench()['scaling_exponent'], 3)}`")
    return claims


# The engine bench's lever labels as benchmarks.md names them.
LEVER_NAMES = {"today's kernel, shooting": "kernel as in the dense bake, solved by shooting"}


def megabytes(value: float) -> str:
    return f"{value:.0f} MB" if value < 1000 else f"{value / 1024:.1f} GB"


def benchmark_claims() -> list[str]:
    bench = engine_bench()
    claims = []
    by_spacing: dict[float, dict] = {}
    for row in bench["scaling"]:
        by_spacing.setdefault(row["spacing"], {})[row["method"]] = row
    for spacing, methods in sorted(by_spacing.items(), reverse=True):
        links, dense = methods["hierarchical"], methods.get("accelerated")
        agree = bench["hierarchical_vs_dense"].get(str(spacing))
        claims.append(f"| {links['vpls']:,} | {secs(links['wall_seconds'])} | "
                      + (f"{secs(dense['wall_seconds'])} | {pct(agree['rmse_over_mean'])} |" if dense else "does not fit | — |")
                      + f" {megabytes(links['peak_rss_mb'])} |")
    steps = bench["scaling_steps"]
    first, last = steps[0], steps[-1]
    claims += [
        f"`N^{sig(first['exponent'], 3)}` from {first['from']:,} to {first['to']:,} VPLs and `N^{sig(last['exponent'], 3)}` "
        f"from {last['from']:,} to {last['to']:,}",
        f"`time(4N) / time(N)` = {sig(first['time_4n_over_n'])} and {sig(last['time_4n_over_n'])}",
        f"near {bench['crossover_vpls']:,.0f} VPLs",
    ]
    levers = bench["levers"]
    base_label = next(k for k in levers if k.startswith("baseline"))
    base = levers[base_label]
    claims.append(f"{base['vpls']:,} VPLs, against the baseline engine ({secs(base['wall_seconds'])})")
    for label, row in levers.items():
        if label == base_label:
            continue
        diff = row.get("max_difference_of_peak")
        claims.append(f"| {LEVER_NAMES.get(label, label)} | {secs(row['wall_seconds'])} | {sig(base['wall_seconds'] / row['wall_seconds'])}x | "
                      + ("the reference" if diff is None else "identical" if diff == 0 else f"{diff:.1e} of the peak") + " |")
    rays = bench["ray_phase"]
    claims.append(f"{sig(rays['accelerated']['median_ratio'])} of raw `EmbreeScene.run` on the same rays for the matrix and "
                  f"{sig(rays['hierarchical']['median_ratio'])} for the cluster walk")
    latency = [v for phases in bench["cancel_latency_seconds"].values() for v in phases.values() if v is not None]
    claims.append(f"within {1000 * max(latency):.0f} ms in every phase")

    effects = json.loads((RESULTS / "effects_bench.json").read_text())
    claims.append(f"median of {effects['runs']}")
    for case in effects["cases"]:
        auto_rays = f"{case['auto_rays']:,}" if case["auto_rays"] else "no"
        rays_note = f", {auto_rays} rays instead of {case['forced_rays']:,}" if case["auto_rays"] != case["forced_rays"] else ""
        difference = case["max_difference_relative_to_peak"]
        claims.append(f"| {case['case']} | {sig(case['auto_seconds'])} | {sig(case['forced_on_seconds'])} | "
                      f"{sig(case['speedup'])}x{rays_note} | {f'{difference:.0e} of the peak' if difference >= 1e-12 else 'none'} |")

    lamps = json.loads((RESULTS / "lamp_calibration.json").read_text())["cases"]
    plain = [r["factor"] for r in lamps if "diffuse_factor" not in r["case"]]
    claims.append(f"within {pct(max(abs(f - 1) for f in plain))} of 1")
    cases = json.loads((RESULTS / "hard_cases.json").read_text())["cases"]
    claims.append(f"{len(cases)} cases")
    return claims


def engine_claims() -> list[str]:
    return [f"`solver.DENSE_UP_TO` = {solver.DENSE_UP_TO:,} VPLs",
            f"near {engine_bench()['crossover_vpls']:,.0f} VPLs on the Cornell box"]


DOCUMENTS = {"README.md": (readme_claims, True), "docs/accuracy.md": (accuracy_claims, True),
             "docs/engine.md": (engine_claims, False), "docs/benchmarks.md": (benchmark_claims, False)}


# ---------------------------------------------------------------- checking


def prose(text: str) -> str:
    """The document without what is not a figure: code blocks and spans, link and image targets,
    ordered-list markers."""
    text = re.sub(r"(?ms)^```.*?^```", " ", text)
    text = re.sub(r"(?m)^(    |\t).*$", " ", text)  # indented code blocks
    text = re.sub(r"`[^`]*`", " ", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    return re.sub(r"(?m)^\s*\d+\.\s", " ", text)


def pattern(claim: str) -> re.Pattern:
    """A claim as it may be written: any run of white space (a line break in prose) for a space."""
    return re.compile(r"\s+".join(re.escape(part) for part in claim.split()))


def untraced(text: str, claims: list[str]) -> list[str]:
    for claim in claims + NOT_FIGURES:
        text = pattern(claim).sub(" ", text)
    text = prose(text)
    return [m.group(0) + " in: " + text[max(0, m.start() - 40):m.end() + 20].replace("\n", " ")
            for m in NUMBER.finditer(text)]


@pytest.mark.parametrize("document", list(DOCUMENTS))
def test_every_figure_is_what_the_results_hold(document):
    make_claims, strict = DOCUMENTS[document]
    text = (ROOT / document).read_text()
    claims = make_claims()
    missing = [claim for claim in claims if not pattern(claim).search(text)]
    assert not missing, "not in " + document + " as the results have them:\n" + "\n".join(missing)
    if strict:
        left = untraced(text, claims)
        assert not left, "figures in " + document + " that no results file gives:\n" + "\n".join(left)


def test_the_dense_matrix_limit_is_the_codes_wherever_it_is_stated():
    stated = []
    for path in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        for match in re.finditer(r"(?i)dense (?:factor )?matrix[^.|]*?up to\D{0,30}?([\d,]{4,}) VPLs", path.read_text()):
            stated.append((path.name, int(match.group(1).replace(",", ""))))
    assert stated, "the dense-matrix limit is stated nowhere"
    assert all(value == solver.DENSE_UP_TO for _, value in stated), stated


def test_the_checker_catches_an_untraced_figure():
    """A figure nobody can trace, or a claim the results do not hold, fails."""
    text = (ROOT / "README.md").read_text()
    assert untraced(text + "\nIt is 3.7x faster.\n", readme_claims())
    claim = readme_claims()[-1]
    assert pattern(claim).search(text) and not pattern(claim.replace("0", "9")).search(text)
    assert not untraced("Run `bake.py --spacing 0.05` and\n\n    python3 x.py 17\n\n1. Build [a](docs/x1.png)", [])
