"""The quality presets and the time estimate hold what the committed accuracy study measured
(docs/accuracy.csv, bench/accuracy_study.py), to the rounding they are written with."""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from radiosity_addon import estimates

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

from accuracy_study import preset_fit  # noqa: E402


@pytest.fixture(scope="module")
def fit() -> dict:
    with open(ROOT / "docs" / "accuracy.csv", newline="") as handle:
        return preset_fit(list(csv.DictReader(handle)))


def test_presets_carry_the_measured_error_and_cost(fit):
    """Errors and costs are written to 2 significant digits: within 5% of the study."""
    for p in estimates.PRESETS:
        measured = fit["presets"][p.key]
        assert p.measured_rmse == pytest.approx(measured["measured_rmse"], rel=0.05), p.key
        assert p.measured_p95 == pytest.approx(measured["measured_p95"], rel=0.05), p.key
        assert p.relative_cost == pytest.approx(measured["relative_cost"], rel=0.05), p.key


def test_time_estimate_is_the_studys_fit(fit):
    assert estimates.SECONDS_AT_1000 == pytest.approx(fit["seconds_at_1000"], rel=0.05)
    assert estimates.SECONDS_EXPONENT == pytest.approx(fit["seconds_exponent"], abs=0.02)
    assert estimates.STUDY_LARGEST == fit["largest_vpls"]


def test_presets_get_finer_and_dearer_in_order():
    spacings = [p.spacing(1.0) for p in estimates.PRESETS]
    costs = [p.relative_cost for p in estimates.PRESETS]
    assert spacings == sorted(spacings, reverse=True) and costs == sorted(costs)


def test_vpl_estimate_is_area_over_texel_area():
    assert estimates.estimate_vpl_count(24.0, 0.1) == 2400
    assert estimates.estimate_vpl_count(1e-9, 0.1) == 1


def test_time_estimate_is_continuous_past_the_study_and_follows_the_engine_bench():
    """Past the study's largest bake the estimate grows without a jump, as N^LARGE_EXPONENT: the
    hierarchical solve's largest exponent in the committed engine bench (to the 0.05 it is rounded to)."""
    edge = estimates.STUDY_LARGEST
    assert estimates.estimate_seconds(edge + 1) == pytest.approx(estimates.estimate_seconds(edge), rel=1e-3)
    assert estimates.estimate_seconds(2 * edge) == pytest.approx(2**estimates.LARGE_EXPONENT * estimates.estimate_seconds(edge))
    bench = json.loads((ROOT / "docs" / "engine_bench.json").read_text())
    assert estimates.LARGE_EXPONENT == pytest.approx(bench["scaling_exponent"], abs=0.05)
