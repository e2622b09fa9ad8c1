"""The radiosity solve over elements: B = E + diag(rho) F B, F the form factors between elements.

Three ways to one answer, and this module picks one (`solve`). Up to DENSE_UP_TO elements, while it
fits in memory, the dense factor matrix is assembled once (every pair evaluated and traced once for
both directions, assembly.py) and the system solved by GMRES on it (gathering.py). Beyond, F is the
node links of hierarchy.py (the far field between nodes of a tree over the elements) and GMRES runs
on them. Where only emitters shoot or shots are capped, progressive shooting (Southwell iteration,
shooting.py). All state is float64. The residual reported is an honest bound on what is still
missing: unshot power U can add at most U rho_max / (1 - rho_max) to the scene's radiosity power
(for the matrix solve, the same bound on its residual, gathering.py). Why a solve stopped, and the
result, are stop.py's.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..settings import BakeCancelled
from .assembly import factor_matrix, gather, hierarchy_factors, power_gain
from .gathering import Gathering
from .interim import InterimShots
from .kernel import ShotKernel
from .shooting import Shooting, shot_product
from .stop import SolveResult, StopReason, StopRule, stop_words

# Largest element count for which "auto" assembles the dense matrix rather than the node links. On
# the Cornell box (bench/engine_bench.py) the dense bake took 0.53x the hierarchical one's time at
# 9.4k elements and 1.08x at 18.3k: they cross near 17k.
DENSE_UP_TO = 16000


def solve(
    kernel: ShotKernel,
    reflectance: np.ndarray,
    emission: np.ndarray,
    rule: StopRule,
    interreflection: bool = True,
    progress: Callable[[int, float], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    method: str = "auto",
    direct: np.ndarray | None = None,
    assembly_progress: Callable[[float], None] | None = None,
    on_iterate: Callable[[np.ndarray, np.ndarray], None] | None = None,
) -> SolveResult:
    """Solve B = E + diag(rho) F B until the stop rule holds. reflectance, emission: (N, C).

    direct: (N, C) radiosity already reflected from lamps and the sky (rho x their irradiance). It
    starts as radiosity and, when interreflection is on, as unshot radiosity; the elements holding it are
    reflectors, not emitters, for the display rule.

    method: "southwell" shoots, computing each shooter's factors when it first shoots (memory O(N));
    "accelerated" assembles the dense factor matrix (`assembly.factor_matrix`, each pair once)
    and solves on it by GMRES (`gathering.Gathering`); "hierarchical" solves the same way on the node
    links (`assembly.hierarchy_factors`, measured N^1.25-1.5 in time); "auto" chooses (`_iterative_method`).
    assembly_progress(share done) is called while the matrix or the links are assembled.
    on_iterate(B, F B) is called with each improved radiosity of a gathering solve (after each of
    its first bounces, then after each GMRES cycle). If the rule's deadline passes while the
    factors are assembled, the result is the source light alone (no bounce), said so in its reason.
    """
    area = kernel.elements.area
    is_reflector = (reflectance.max(axis=1) > 0) & (emission.max(axis=1) <= 0)
    source = emission.astype(np.float64) + (0.0 if direct is None else direct)
    radiosity = source.copy()
    unshot = (source if interreflection else emission.astype(np.float64)).copy()
    power = area * unshot.sum(axis=1)
    emitted = float((area * source.sum(axis=1)).sum())
    rho_max = float(reflectance.max()) if reflectance.size else 0.0
    amplification = rho_max / (1.0 - rho_max) if rho_max < 1.0 else np.inf
    kernel.prepare(rho_max)
    started = time.perf_counter()
    shooting = Shooting(kernel, reflectance, radiosity, unshot, power, is_reflector, emitted, amplification, rule,
                        interreflection, progress, should_cancel)
    history = [(0, shooting.residual())]
    method = _checked_method(method, kernel, rule, interreflection and 0.0 < rho_max < 1.0)
    if method == "southwell":
        return shooting.run(history, started)
    # Someone watches, or a time limit may end the assembly: shoot beside it (interim.py).
    watched = on_iterate is not None or rule.deadline is not None
    interim = InterimShots(shooting, on_iterate, emission.max(axis=1) > 0) if watched else None
    try:
        product, described, link_count, gain = _factor_operator(kernel, method, emission, reflectance, rule,
                                                                _ticking(assembly_progress, interim), should_cancel)
    except BakeCancelled:
        if not rule.out_of_time() or (should_cancel is not None and should_cancel()):
            raise
        if interim is not None and interim.shots:
            return _shot_so_far(shooting, history, interim.shots)
        return _source_alone(shooting, source, history, method)
    shown = interim.caught_up(on_iterate) if interim is not None and on_iterate is not None else on_iterate
    # Measured rows may let an element deliver `gain` times what it sends: the bound's contraction is rho_max x gain.
    done = Gathering(product, reflectance, source, area, is_reflector, emitted, rho_max * gain, rule,
                     progress, should_cancel, shown).run(history)
    return SolveResult(
        radiosity=done.radiosity,
        unshot=done.residual,
        shots=0,
        rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
        residual=done.bound,
        unshot_fraction=float((area[:, None] * np.abs(done.residual)).sum()) / emitted if emitted > 0 else 0.0,
        stop=done.stop,
        stop_reason=stop_words(done.stop, rule, done.bound, len(area), described, done.sweeps),
        converged=done.stop.converged,
        history=history,
        sweeps=done.sweeps,
        method=method,
        links=link_count,
        product=product,
    )


def _checked_method(method: str, kernel: ShotKernel, rule: StopRule, iterative: bool) -> str:
    """The method to run for the one asked (`solve`); `iterative`: light bounces, 0 < rho < 1.
    Raises ValueError for an unknown method or one the scene rules out."""
    if method not in ("auto", "southwell", "accelerated", "hierarchical"):
        raise ValueError(f"unknown solve method {method!r}")
    if method == "accelerated" and not (iterative and kernel.matrix_fits()):
        raise ValueError("the accelerated solve needs interreflection, 0 < rho < 1 and a factor matrix that fits in memory")
    if method == "hierarchical" and not iterative:
        raise ValueError("the hierarchical solve needs interreflection and 0 < rho < 1")
    if method == "auto":
        method = _iterative_method(kernel, rule, iterative)
    return method


def _ticking(progress: Callable[[float], None] | None, interim: InterimShots | None) -> Callable[[float], None]:
    """The assembly's progress callback: the caller's, then a chance for the interim shots."""

    def assembling(done: float) -> None:
        if progress is not None:
            progress(done)
        if interim is not None:
            interim.tick()

    return assembling


def _factor_operator(kernel: ShotKernel, method: str, emission: np.ndarray, reflectance: np.ndarray, rule: StopRule,
                     assembly_progress: Callable[[float], None] | None,
                     should_cancel: Callable[[], bool] | None) -> tuple[Callable[[np.ndarray], np.ndarray], str, int, float]:
    """The factor operator a gathering solve runs on: (x -> F x, its words for the stop reason, its
    link count, its `power_gain`). The assembly stops (BakeCancelled) on a cancel or when the rule's
    deadline passes."""
    stop = (lambda: should_cancel() or rule.out_of_time()) if should_cancel is not None else rule.out_of_time
    area, rho_max, gain = kernel.elements.area, float(reflectance.max()), 1.0
    if method == "accelerated":
        matrix = factor_matrix(kernel, assembly_progress, stop)
        if kernel.measured is not None:
            scale, gain = power_gain(gather(matrix, area, transpose=True), area, rho_max)
            matrix *= scale.astype(np.float32)[None, :]
        return (lambda x: gather(matrix, x)), "GMRES on the dense factor matrix", 0, gain
    links = hierarchy_factors(kernel, assembly_progress, stop, source=emission.max(axis=1) > 0)
    if kernel.measured is not None:
        scale, gain = power_gain(links.delivered(), area, rho_max)
        links.scale = links.scale * scale
    return links.product, f"GMRES on {links.links:,} node and pair links", links.links, gain


def _source_alone(shooting: Shooting, source: np.ndarray, history: list[tuple[int, float]], method: str) -> SolveResult:
    """The result when the time limit passed while the factors were assembled: the source light, no bounce."""
    kernel = shooting.kernel
    stop = StopReason.TIME_LIMIT_BEFORE_FIRST_BOUNCE
    return SolveResult(radiosity=source.copy(), unshot=source.copy(), shots=0,
                       rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
                       residual=shooting.residual(), unshot_fraction=shooting.unshot_fraction(),
                       stop=stop, stop_reason=stop_words(stop, shooting.rule), converged=stop.converged,
                       history=history, method=method)


def _shot_so_far(shooting: Shooting, history: list[tuple[int, float]], shots: int) -> SolveResult:
    """The result when the time limit passed while the factors were assembled, after interim shots:
    the light they shot, a shooting solve's result."""
    kernel, stop, residual = shooting.kernel, StopReason.TIME_LIMIT, shooting.residual()
    history.append((shots, residual))
    return SolveResult(radiosity=shooting.radiosity, unshot=shooting.unshot, shots=shots,
                       rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
                       residual=residual, unshot_fraction=shooting.unshot_fraction(), stop=stop,
                       stop_reason=stop_words(stop, shooting.rule, residual), converged=stop.converged,
                       history=history, product=shot_product(kernel))


def _iterative_method(kernel: ShotKernel, rule: StopRule, iterative: bool) -> str:
    """The method "auto" runs. Shooting evaluates N factors per first-time shooter and shoots about
    3.3 N / (1 - rho) times to 1e-3, so once light bounces (most elements shoot) a gathering solve on
    all factors at once wins: the dense matrix (N^2 / 2 pair evaluations) up to DENSE_UP_TO elements
    and while it fits in memory, the node links (time measured to grow as N^1.25-1.5) beyond. Shooting stays when only
    emitters shoot (no interreflection) and when a shot cap is set (it counts shots)."""
    if not iterative or rule.max_shots is not None:
        return "southwell"
    if len(kernel.elements) <= DENSE_UP_TO and kernel.matrix_fits():
        return "accelerated"
    return "hierarchical"
