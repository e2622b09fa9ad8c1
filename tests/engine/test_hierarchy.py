"""The hierarchy (hierarchy.py, tree.py): its tree bounds, its links against the dense matrix, and
hierarchical bakes against dense ones."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from radiosity_addon import scenes
from radiosity_addon.bake import bake
from radiosity_addon.settings import BakeCancelled, BakeSettings
from radiosity_addon.solvers import solver
from radiosity_addon.solvers.assembly import factor_matrix, gather, hierarchy_factors
from radiosity_addon.solvers.kernel import ShotKernel
from radiosity_addon.solvers.solver import solve
from radiosity_addon.solvers.stop import StopRule
from radiosity_addon.stages import lighting
from radiosity_addon.transport import hierarchy, tree

RESULTS = Path(__file__).resolve().parents[2] / "bench" / "results"


def cornell_kernel(monkeypatch, spacing: float, visibility: str = "on"):
    """The kernel, reflectance and emission bake() hands the solver for the Cornell box."""
    caught = {}

    def stop(kernel, reflectance, emission, *args, **kwargs):
        caught.update(kernel=kernel, reflectance=reflectance, emission=emission)
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(lighting, "solve", stop)
        with pytest.raises(KeyboardInterrupt):
            bake(scenes.cornell_box(), BakeSettings(spacing=spacing, visibility=visibility))
    kernel = caught["kernel"]
    kernel.prepare(float(caught["reflectance"].max()))
    return kernel, caught["reflectance"], caught["emission"]


def tree_of(kernel: ShotKernel, emission: np.ndarray) -> tree.ElementTree:
    v = kernel.elements
    return tree.build_tree(v.position, v.normal, v.area, np.sqrt(kernel.footprint_area / np.pi),
                                    emission.max(axis=1) > 0)


def test_every_node_bound_holds_for_every_member(monkeypatch):
    """What the walk relies on, checked member by member on the Cornell box: ranges nest, each
    VPL has its leaf, the centroid is area-weighted, no member lies beyond the radius or outside the
    slab or the normal cone, emitters are never grouped with other VPLs, and the level-wise sums
    (sum_up, sum_down) equal sums over the members."""
    kernel, _, emission = cornell_kernel(monkeypatch, 0.2)
    v = kernel.elements
    t = tree_of(kernel, emission)
    source = emission.max(axis=1) > 0
    inner = np.flatnonzero(t.children[:, 0] >= 0)
    first, second = t.children[inner, 0], t.children[inner, 1]
    assert np.array_equal(t.start[first], t.start[inner]) and np.array_equal(t.end[first], t.start[second])
    assert np.array_equal(t.end[second], t.end[inner])
    assert np.array_equal(t.order[t.start[t.leaf]], np.arange(len(v))) and np.all(t.end[t.leaf] - t.start[t.leaf] == 1)
    values = np.random.default_rng(0).random((len(v), 2))
    up = t.sum_up(values)
    down_in = np.random.default_rng(1).random((len(t), 2))
    down = t.sum_down(down_in)
    expected_down = np.zeros((len(v), 2))
    for k in range(len(t)):
        members = t.order[t.start[k] : t.end[k]]
        np.testing.assert_allclose(up[k], values[members].sum(axis=0), rtol=1e-12)
        expected_down[members] += down_in[k]
        a = v.area[members]
        assert np.isclose(t.area[k], a.sum(), rtol=1e-12)
        if a.sum() > 0:
            np.testing.assert_allclose(t.centroid[k], a @ v.position[members] / a.sum(), rtol=1e-9, atol=1e-12)
        offset = v.position[members] - t.centroid[k]
        assert np.linalg.norm(offset, axis=1).max() <= t.radius[k] * (1 + 1e-12) + 1e-12
        height = offset @ t.normal[k]
        assert height.min() >= t.slab[k, 0] - 1e-12 and height.max() <= t.slab[k, 1] + 1e-12
        angle = np.arccos(np.clip(v.normal[members] @ t.normal[k], -1, 1))
        assert angle.max() <= t.cone[k] + 1e-9
        assert source[members].all() or not source[members].any() or t.children[k, 0] >= 0
        assert t.source[k] == source[members].any()
    np.testing.assert_allclose(down, expected_down, rtol=1e-12)


def test_with_no_node_linked_the_links_are_the_dense_matrix(monkeypatch):
    """With clusters never linked as a whole, the walk must hand every pair to single evaluation
    exactly once per direction: the operator then equals the dense matrix (both store float32
    factors computed in float64, so to float32 rounding), its per-VPL scaling included."""
    kernel, _, emission = cornell_kernel(monkeypatch, 0.2)
    monkeypatch.setattr(hierarchy, "NODE_RADII", np.inf)
    monkeypatch.setattr(hierarchy, "SOURCE_NODE_RADII", np.inf)
    links = hierarchy_factors(kernel, source=emission.max(axis=1) > 0)
    assert len(links.factor) == 0 and len(links.pair_factor) > 0
    matrix = factor_matrix(kernel)
    x = np.random.default_rng(2).random((len(kernel.elements), 3))
    np.testing.assert_allclose(links.product(x), gather(matrix, x), rtol=2e-6)


def test_linked_nodes_converge_at_second_order(monkeypatch):
    """Each link's transfer is exact to first order and its factor second-order accurate, so the
    error of F x against the dense matrix (no occlusion: only the cluster approximation differs)
    is a (1 / NODE_RADII)^2 + b. The part that shrinks must shrink 4x per doubling of the radii
    (checked on differences, so b cancels: e(6) - e(12) >= 3 (e(12) - e(24)), 3 for some third-order
    slack). b is the dense far field's own kernel difference: the point-disc kernel
    A cos cos / (pi d^2 + A) sits below the point kernel the clusters integrate by A / (pi d^2) of
    a factor, at most 1 / MID_FIELD_RADII^2 beyond the mid field, which bounds what is left at 24.
    x is the emission plus a linear ramp, so the emitter's edge and the gradients both count."""
    kernel, _, emission = cornell_kernel(monkeypatch, 0.1, visibility="off")
    v = kernel.elements
    x = emission[:, :1] + (1.0 + v.position[:, :1] + 0.5 * v.position[:, 2:3])
    exact = gather(factor_matrix(kernel), x)[:, 0]
    errors = []
    for radii in (6.0, 12.0, 24.0):
        monkeypatch.setattr(hierarchy, "NODE_RADII", radii)
        monkeypatch.setattr(hierarchy, "SOURCE_NODE_RADII", max(radii, 32.0))
        links = hierarchy_factors(kernel, source=emission.max(axis=1) > 0)
        assert len(links.factor) > 0
        errors.append(np.sqrt(np.mean((links.product(x)[:, 0] - exact) ** 2)) / exact.mean())
    assert errors[0] - errors[1] >= 3.0 * (errors[1] - errors[2]) > 0.0, errors
    assert errors[2] <= 1.0 / kernel.mid_field_radii**2, errors


def test_the_link_factors_keep_the_power_bound(monkeypatch):
    """The solver's residual bound needs F >= 0 and sum_i A_i F_ij <= A_j. The operator is
    materialised column by column on a small Cornell box (with clusters linked) and checked entry by
    entry; `delivered` must equal its area-weighted column sums."""
    kernel, _, emission = cornell_kernel(monkeypatch, 0.2)
    links = hierarchy_factors(kernel, source=emission.max(axis=1) > 0)
    assert len(links.factor) > 0
    n = len(kernel.elements)
    full = np.concatenate([links.product(np.eye(n)[:, s : s + 128]) for s in range(0, n, 128)], axis=1)
    assert full.min() >= 0.0
    area = kernel.elements.area
    np.testing.assert_allclose(area @ full, links.delivered(), rtol=1e-9, atol=1e-15)
    assert np.all(area @ full <= area * (1 + 1e-9))


def _measured_rows(kernel, every: int = 5, seed: int = 3):
    """Rows that replace every `every`-th receiver's factors: 12 distinct random shooters each, each
    row summing to at most 1, as rays measure them (lightmaps/stand_ins.py)."""
    from radiosity_addon.solvers.kernel import MeasuredFactors

    n = len(kernel.elements)
    rng = np.random.default_rng(seed)
    receivers = np.arange(0, n, every)
    rows = np.repeat(receivers, 12)
    shooters = np.flatnonzero(kernel.elements.area > 0)  # rays land on elements with an open footprint
    cols = np.concatenate([rng.choice(shooters, 12, replace=False) for _ in receivers])
    factors = rng.random(len(rows)) / 12.0
    return MeasuredFactors(receivers, rows, cols, factors, n)


def test_measured_rows_replace_their_receivers_in_every_factor_operator(monkeypatch):
    """Rows measured by rays replace those receivers' analytic factors in the dense matrix, in the
    shooters' columns and in the links, as pair links; the node links reach only the other
    receivers. With no node linked the links must equal the dense matrix to float32 rounding,
    each column's scaling included (the analytic factors' only), and a shooter's column must be the
    matrix's where neither scales it."""
    kernel, _, emission = cornell_kernel(monkeypatch, 0.2)
    area = kernel.elements.area
    analytic = gather(factor_matrix(kernel), area, transpose=True)
    kernel.measured = _measured_rows(kernel)
    replaced = kernel.measured.replaced
    matrix = factor_matrix(kernel)
    # columns no power bound scaled: neither the analytic ones (the matrix's) nor the combined (a shot's)
    unscaled = (analytic < area * (1 - 1e-6)) & (gather(matrix, area, transpose=True) < area * (1 - 1e-6))
    assert unscaled.sum() >= 20
    for shooter in np.flatnonzero(unscaled)[:20]:
        receivers, factor = kernel.shot(int(shooter))
        column = np.zeros(len(area))
        column[receivers] = factor
        np.testing.assert_allclose(column, matrix[:, shooter], rtol=1e-6, atol=1e-12)
    dense = np.zeros(len(area))
    np.add.at(dense, kernel.measured.rows, kernel.measured.factors)
    for j in kernel.measured.receivers[:20]:
        assert matrix[j].astype(np.float64) @ np.ones(len(area)) <= dense[j] * (1 + 1e-6)
    monkeypatch.setattr(hierarchy, "NODE_RADII", np.inf)
    monkeypatch.setattr(hierarchy, "SOURCE_NODE_RADII", np.inf)
    links = hierarchy_factors(kernel, source=emission.max(axis=1) > 0)
    assert len(links.factor) == 0 and replaced.any()
    x = np.random.default_rng(2).random((len(area), 3))
    np.testing.assert_allclose(links.product(x), gather(matrix, x), rtol=2e-6)


def test_link_factors_with_measured_rows_keep_the_power_bound(monkeypatch):
    """`test_the_link_factors_keep_the_power_bound` with measured rows replacing some receivers'
    (clusters linked): the node links' delivered power must count only the receivers they reach
    (their area and their offsets from the node's centroid), to rounding. Measured rows are not
    scaled, so a column may deliver more than it sends: `power_gain` brings every column within
    (1 + 1 / rho) / 2 and says by how much at most, the contraction rho x gain < 1 the bound needs."""
    from radiosity_addon.solvers.assembly import power_gain

    kernel, _, emission = cornell_kernel(monkeypatch, 0.2)
    kernel.measured = _measured_rows(kernel)
    links = hierarchy_factors(kernel, source=emission.max(axis=1) > 0)
    assert len(links.factor) > 0 and links.kept is not None
    n = len(kernel.elements)
    area = kernel.elements.area

    def materialised() -> np.ndarray:
        return np.concatenate([links.product(np.eye(n)[:, s : s + 128]) for s in range(0, n, 128)], axis=1)

    full = materialised()
    assert full.min() >= 0.0
    np.testing.assert_allclose(area @ full, links.delivered(), rtol=1e-9, atol=1e-15)
    rho = 0.9
    scale, gain = power_gain(links.delivered(), area, rho)
    assert (area @ full > area * (1 + 1e-6)).any() and gain > 1.0  # the random rows do take columns past 1
    links.scale = links.scale * scale
    full = materialised()
    assert rho * gain < 1.0 and np.all(area @ full <= gain * area * (1 + 1e-9))


def _dense_rmse_against_cycles(spacing: float) -> float:
    """Our dense solve's relative RMSE against Cycles on the Cornell box, from the accuracy study."""
    with open(RESULTS / "accuracy.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["scene"] == "cornell" and r["method"] == "ours"
                and r["variant"] == "threshold 0.0001" and abs(float(r["spacing"]) - spacing) < 1e-9]
    assert rows, "bench/results/accuracy.csv has no dense Cornell row at this spacing"
    return float(rows[0]["rel_rmse"])


def test_hierarchical_bake_matches_the_dense_bake(monkeypatch):
    """The whole bake with node links against the same bake on the dense matrix (occlusion on,
    Cornell box at spacing 0.1, both to a residual of 1e-4): their texel RMSE over the mean must
    stay under a quarter of the dense solve's own measured RMSE against Cycles (accuracy study), so
    that the hierarchy adds at most 3% to it (added in quadrature: sqrt(1 + 1/16))."""
    settings = BakeSettings(spacing=0.1, threshold=1e-4)
    dense = bake(scenes.cornell_box(), settings)
    monkeypatch.setattr(solver, "DENSE_UP_TO", 0)
    linked = bake(scenes.cornell_box(), settings)
    assert dense.report.solve_method == "accelerated" and linked.report.solve_method == "hierarchical"
    assert linked.report.converged and linked.report.links > 0
    assert "hierarchy links" in linked.report.solve_summary()
    a, b = dense.element_radiosity, linked.element_radiosity
    reflector = a.max(axis=1) < 0.5 * a.max()  # the light's own texels hold their emission
    rmse = np.sqrt(np.mean((b - a)[reflector] ** 2)) / a[reflector].mean()
    assert rmse <= _dense_rmse_against_cycles(0.1) / 4.0, rmse


def test_memory_picks_the_hierarchy_when_the_matrix_does_not_fit():
    """624 VPLs: the memory check needs about 60 MB (checks.BYTES_PER_ELEMENT) of 90 MB; the dense matrix
    (4 x 624^2 = 1.6 MB) may take half of 90 MB less what the VPLs hold, which is nothing, so "auto"
    solves on the node links, and still converges."""
    result = bake(scenes.cornell_box(), BakeSettings(spacing=0.25, threshold=1e-4, max_memory_bytes=90_000_000))
    assert result.report.solve_method == "hierarchical" and result.report.converged and result.report.gathers > 0


def test_hierarchical_answer_does_not_depend_on_vpl_order(monkeypatch):
    """The tree breaks ties by position rank, not by index: the same VPLs in reversed order give
    the same radiosity (to summation-order rounding)."""
    kernel, reflectance, emission = cornell_kernel(monkeypatch, 0.2, visibility="off")
    v = kernel.elements
    flip = np.arange(len(v))[::-1]
    reversed_elements = v.select(flip)
    rule = StopRule(power_threshold=1e-8)
    one = solve(ShotKernel(v, None), reflectance, emission, rule, method="hierarchical")
    two = solve(ShotKernel(reversed_elements, None), reflectance[flip], emission[flip], rule, method="hierarchical")
    np.testing.assert_allclose(two.radiosity, one.radiosity[flip], rtol=1e-9, atol=1e-12)


def test_cancel_stops_the_link_assembly_and_the_gathers(monkeypatch):
    """A cancel raised while the links are assembled, or during a gather on them (seconds long at
    80k VPLs), surfaces as BakeCancelled."""
    kernel, _, emission = cornell_kernel(monkeypatch, 0.2)
    with pytest.raises(BakeCancelled):
        hierarchy_factors(kernel, should_cancel=lambda: True, source=emission.max(axis=1) > 0)
    links = hierarchy_factors(kernel, source=emission.max(axis=1) > 0)
    links.should_cancel = lambda: True
    with pytest.raises(BakeCancelled):
        links.product(emission)
