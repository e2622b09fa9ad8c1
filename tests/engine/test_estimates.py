"""The quality presets and the time estimate hold what the committed accuracy study measured
(bench/results/accuracy.csv, bench/accuracy_study.py), to the rounding they are written with."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from bench.accuracy_study import preset_fit
from radiosity_addon import costs, estimates

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def fit() -> dict:
    with open(ROOT / "bench" / "results" / "accuracy.csv", newline="") as handle:
        return preset_fit(list(csv.DictReader(handle)))


def test_presets_carry_the_measured_error_and_cost(fit):
    """Errors and costs are written to 2 significant digits: within 5% of the study."""
    for p in estimates.PRESETS:
        measured = fit["presets"][p.key]
        assert p.measured_rmse == pytest.approx(measured["measured_rmse"], rel=0.05), p.key
        assert p.measured_p95 == pytest.approx(measured["measured_p95"], rel=0.05), p.key
        assert p.relative_cost == pytest.approx(measured["relative_cost"], rel=0.05), p.key


def test_presets_get_finer_and_dearer_in_order():
    spacings = [p.spacing(1.0) for p in estimates.PRESETS]
    costs = [p.relative_cost for p in estimates.PRESETS]
    assert spacings == sorted(spacings, reverse=True) and costs == sorted(costs)


def _stats_of(scene) -> estimates.SceneStats:
    """What the panel reads of a scene (scene_io.scene_extent), from the engine's own surfaces."""
    from radiosity_addon.preparation.checks import surface_area

    objects = tuple(estimates.ObjectStats.of(surface_area(s), s.patch_count) for s in scene.surfaces)
    return estimates.SceneStats(objects, sum(lamp.power > 0 for lamp in scene.lamps), bool(scene.sky.max() > 0))


@pytest.mark.parametrize("spacing", [0.25, 0.2, 0.14])
def test_the_point_estimate_follows_what_the_engine_places(spacing):
    """On the Cornell box, whose faces are each a chart of the atlas: the elements and (one level:
    none) texels the engine builds, within 10% (the faces' borders on texel centres)."""
    from radiosity_addon.bake import bake
    from radiosity_addon.scenes import cornell_box
    from radiosity_addon.settings import BakeSettings

    scene = cornell_box()
    counts = estimates.estimate_counts(_stats_of(scene), spacing)
    report = bake(scene, BakeSettings(spacing=spacing, threshold=0.5)).report
    assert counts.elements == pytest.approx(report.vpl_count, rel=0.1)
    assert counts.texels == 0 and not report.two_level
    assert counts.patches == report.patch_count


@pytest.mark.parametrize("texel_size", [0.05, 0.1])
def test_detailed_meshes_are_estimated_as_merged_elements_and_an_atlas(texel_size):
    """A finely cut sphere (many triangles per element) is solved on merged elements: fewer points
    than its area over the spacing squared, and a lightmap of texels lit from them. The estimate
    meets what the engine builds within the 30% the sidebar promises."""
    from radiosity_addon.bake import bake
    from radiosity_addon.preparation.checks import surface_area
    from radiosity_addon.scene import Lamp, Scene, Surface
    from radiosity_addon.settings import BakeSettings

    rings, sides = 24, 48
    theta, phi = np.meshgrid(np.linspace(0, np.pi, rings + 1), np.linspace(0, 2 * np.pi, sides, endpoint=False), indexing="ij")
    points = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1).reshape(-1, 3)
    index = np.arange((rings + 1) * sides).reshape(rings + 1, sides)
    quads = np.stack([index[:-1], np.roll(index[:-1], -1, axis=1), np.roll(index[1:], -1, axis=1), index[1:]], axis=-1).reshape(-1, 4)
    sphere = Surface("Sphere", points, quads, reflectance=0.5, emission=0.0)
    stats = estimates.SceneStats((estimates.ObjectStats.of(surface_area(sphere), sphere.patch_count),), lamps=1)
    spacing = 0.4
    counts = estimates.estimate_counts(stats, spacing, texel_size)
    sun = Lamp("sun", "sun", power=3.0)
    report = bake(Scene([sphere], [sun]), BakeSettings(spacing=spacing, texel_size=texel_size, threshold=0.5)).report
    assert report.two_level and counts.texels == pytest.approx(report.texel_count, rel=0.3)
    assert counts.elements == pytest.approx(report.vpl_count, rel=0.3) and counts.elements < surface_area(sphere).sum() / spacing**2
    assert counts.rays_per_receiver == 64
    fine = estimates.estimate_counts(stats, 0.02)  # texels far smaller than its faces: each texel an element
    assert fine.texels == 0 and fine.elements > surface_area(sphere).sum() / 0.02**2


def test_an_object_with_nan_or_infinite_vertices_leaves_the_estimate_to_the_checks():
    good = estimates.ObjectStats.of(np.array([1.0, 1.0]), 2)
    for bad in (np.nan, np.inf):
        stats = estimates.SceneStats((good, estimates.ObjectStats.of(np.array([1.0, bad]), 2)))
        counts, alone = estimates.estimate_counts(stats, 0.1), estimates.estimate_counts(estimates.SceneStats((good,)), 0.1)
        assert (counts.elements, counts.texels) == (alone.elements, alone.texels)
    assert estimates.estimate_counts(estimates.SceneStats((good,)), float("nan")).elements == 1


def test_throughput_is_a_range_until_a_machine_agrees_with_itself(tmp_path):
    counts = estimates.Counts(2000, 0, 20, 0)
    model = estimates.model_seconds(counts)
    path = str(tmp_path / "folder" / "throughput.json")
    fresh = estimates.Throughput(path)
    assert fresh.seconds(counts) == (model * estimates.UNSURE_RANGE[0], model * estimates.UNSURE_RANGE[1])
    fresh.record(counts, 3.0 * model)
    fresh.record(counts, 3.3 * model)
    again = estimates.Throughput(path)  # kept on disk
    assert again.ratios == pytest.approx([3.0, 3.3])
    low, high = again.seconds(estimates.Counts(4000, 0, 20, 0))
    assert low == high == pytest.approx(3.15 * estimates.model_seconds(estimates.Counts(4000, 0, 20, 0)))
    again.record(counts, 9.0 * model)  # a bake three times slower than the others: unsure again
    assert again.seconds(counts) == pytest.approx((3.0 * model, 9.0 * model))
    for _ in range(estimates.REMEMBERED_BAKES):
        again.record(counts, 2.0 * model)
    assert estimates.Throughput(path).ratios == pytest.approx([2.0] * estimates.REMEMBERED_BAKES)
    (tmp_path / "broken.json").write_text("{not json")
    assert estimates.Throughput(str(tmp_path / "broken.json")).ratios == []


def test_durations_read_as_an_artist_says_them():
    assert estimates.duration(0.2) == "about 1 s" and estimates.duration(59.4) == "about 59 s"
    assert estimates.duration(150) == "about 2 min" and estimates.duration(5400) == "about 1.5 h"
    assert estimates.duration_range(10, 10.2) == "about 10 s"
    assert estimates.duration_range(10, 40) == "10 s to 40 s" and estimates.duration_range(30, 200) == "30 s to 3 min"


def test_the_costs_are_the_benchs_fit():
    """costs.py's seconds per unit are what bench/estimates_bench.py fitted (bench/results/estimates.json,
    to the 2 significant digits they are written with), and there the estimate met the real time: within
    30% when one number, inside the range otherwise."""
    data = json.loads((ROOT / "bench" / "results" / "estimates.json").read_text())
    assert len(data["costs"]) >= 8
    for name, value in data["costs"].items():
        assert getattr(costs, name) == pytest.approx(value, rel=0.05, abs=1e-12), name
    fitted = data["clustered"]
    assert estimates.MERGED_ELEMENTS == pytest.approx(fitted["clustered_elements"], abs=0.005)
    assert estimates.CHART_TEXELS == pytest.approx(fitted["chart_texels"], abs=0.005)
    scenes = {row["scene"] for row in data["table"]}
    assert {"demo", "cornell"} <= scenes and len(scenes) >= 4
    for row in data["table"]:
        assert abs(row["points_error"]) <= 0.3 or row["scene"] not in ("demo", "cornell"), row


def test_the_estimate_and_the_progress_bar_share_one_cost_model():
    """The sidebar's estimate of a bake is the sum of the phases the progress bar shares its bar by
    (costs.phase_seconds), whatever the counts."""
    for elements, texels, patches in ((800, 90_000, 18), (5_000, 0, 4_000), (40_000, 2_000_000, 250_000)):
        counts = estimates.Counts(elements, texels, patches, 128)
        phases = costs.phase_seconds(patches, elements, texels or elements, 128)
        assert estimates.model_seconds(counts) == pytest.approx(phases.total)
        assert min(phases.direct, phases.assembly, phases.solve, phases.write) > 0


def test_the_hierarchys_links_follow_the_engine_bench():
    """Past the dense matrix's limit the model's node links are the committed engine bench's: their
    growth exponent between its two largest hierarchical bakes (to the 0.01 it is written to), their count
    per element at the limit carried from the bake nearest it by that growth and the seconds per link
    (gathers included) among those its bakes took, each to the 2 digits it is written with."""
    bench = json.loads((ROOT / "bench" / "results" / "engine_bench.json").read_text())
    hierarchical = [row for row in bench["scaling"] if row["method"] == "hierarchical"]
    below, largest = hierarchical[-2:]
    nearest = min(hierarchical, key=lambda row: abs(np.log(row["vpls"] / costs.DENSE_UP_TO)))
    exponent = np.log(largest["links"] / below["links"]) / np.log(largest["vpls"] / below["vpls"])
    assert costs.LINKS_EXPONENT == pytest.approx(exponent, abs=0.01)
    per_element = nearest["links"] / nearest["vpls"] * (costs.DENSE_UP_TO / nearest["vpls"]) ** (exponent - 1)
    assert costs.LINKS_PER_ELEMENT == pytest.approx(per_element, rel=0.01)
    per_link = [row["solve_seconds"] / row["links"] for row in hierarchical]
    assert min(per_link) <= costs.SECONDS_PER_LINK <= max(per_link)
    assert costs.node_links(2 * costs.DENSE_UP_TO) == pytest.approx(2**costs.LINKS_EXPONENT * costs.node_links(costs.DENSE_UP_TO))
    dense_edge, beyond = (costs.phase_seconds(0, n, 0, 0) for n in (costs.DENSE_UP_TO, costs.DENSE_UP_TO + 1))
    assert beyond.assembly + beyond.solve == pytest.approx(costs.node_links(costs.DENSE_UP_TO + 1) * costs.SECONDS_PER_LINK)
    assert dense_edge.assembly > 0
