"""When a solve stops and what it hands back: the stop rule, why it stopped, the report's words for
why, and the result.

Every method (shooting, the gathering solves) stops for one of the reasons of `StopReason`; the words
the report shows for each are made here alone (`stop_words`), so the bake tests the reason, not its
words.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

# sRGB's slope at black is 12.92, so half an 8-bit display step is at most this much linear radiance
# relative to the value that displays as white.
HALF_DISPLAY_STEP = 0.5 / 255.0 / 12.92


def display_peak(radiosity: np.ndarray, is_reflector: np.ndarray) -> float:
    """The brightest value the display rule measures a change against: the brightest reflector's
    radiosity, or, while no reflector has any light (every emitter facing away from the rest, say),
    the brightest element's, so a solve with nothing left to reflect still stops."""
    peak = float(radiosity[is_reflector].max()) if is_reflector.any() else 0.0
    return peak if peak > 0 else float(radiosity.max(initial=0.0))


@dataclass
class StopRule:
    """When to stop shooting.

    power_threshold: stop when unshot power x rho_max / (1 - rho_max) / emitted power falls below it.
    display_rule:    stop when no element's radiosity can still change by half an 8-bit display step of
                     the brightest reflector (used when power_threshold is None).
    deadline:        time.perf_counter() time to stop at with the light so far (the bake's time
                     limit, `time_limit` seconds from its start, which the stop reason quotes).
    """

    power_threshold: float | None = None
    max_shots: int | None = None
    deadline: float | None = None
    time_limit: float | None = None

    def out_of_time(self) -> bool:
        return self.deadline is not None and time.perf_counter() >= self.deadline


class StopReason(Enum):
    """Why a solve stopped."""

    DISPLAY_STEP = "display step"  # converged: no texel can still change by half an 8-bit display step
    THRESHOLD = "threshold"  # converged: the residual fell below the rule's power threshold
    NO_UNSHOT_POWER = "no unshot power"  # converged: shooting has nothing left to shoot
    NO_RESIDUAL = "no residual"  # converged: a gathering solve's residual is zero
    NOT_FINITE = "not finite"  # a gathering solve's residual is not finite
    SHOT_CAP = "shot cap"  # the rule's shot cap was reached
    TIME_LIMIT = "time limit"  # the rule's deadline passed during the bounces
    TIME_LIMIT_BEFORE_FIRST_BOUNCE = "time limit before the first bounce"  # passed while the factors were computed

    @property
    def converged(self) -> bool:
        return self in (StopReason.DISPLAY_STEP, StopReason.THRESHOLD, StopReason.NO_UNSHOT_POWER, StopReason.NO_RESIDUAL)


def stop_words(stop: StopReason, rule: StopRule, residual: float = 0.0, sweep_shots: int | None = None,
               described: str | None = None, gathers: int = 0) -> str:
    """The report's words for why a solve stopped, at `residual` under `rule`. A gathering solve
    gives the shots a sweep counts as for the shot cap (`sweep_shots`, its element count), the
    operator it ran on (`described`) and its gathers, which the words end with."""
    if stop is StopReason.DISPLAY_STEP:
        words = "converged: remaining light changes no texel by half an 8-bit display step"
    elif stop is StopReason.THRESHOLD:
        words = f"converged: residual {residual:.2e} below threshold {rule.power_threshold:.2e}"
    elif stop is StopReason.NO_UNSHOT_POWER:
        words = "converged: no unshot power left"
    elif stop is StopReason.NO_RESIDUAL:
        words = "converged: no residual left"
    elif stop is StopReason.NOT_FINITE:
        words = "stopped: the residual is not finite"
    elif stop is StopReason.SHOT_CAP:
        cap = f"{rule.max_shots}" if sweep_shots is None else f"{rule.max_shots}, a sweep counting as {sweep_shots} shots"
        words = f"stopped by the shot cap ({cap}) at residual {residual:.2e}"
    elif stop is StopReason.TIME_LIMIT:
        words = f"stopped by the time limit ({rule.time_limit:g} s) at residual {residual:.2e}"
    else:
        words = f"stopped by the time limit ({rule.time_limit:g} s) while the form factors were computed, before the first bounce"
    return words if described is None else f"{words} ({described}, {gathers} gathers)"


@dataclass
class SolveResult:
    radiosity: np.ndarray  # (N, C)
    unshot: np.ndarray  # (N, C)
    shots: int
    rays_cast: int
    residual: float  # bound on the relative power still missing
    unshot_fraction: float  # unshot power / emitted power
    stop: StopReason
    stop_reason: str  # the report's words for `stop` (`stop_words`)
    converged: bool
    history: list[tuple[int, float]] = field(default_factory=list)  # (shots, residual)
    sweeps: int = 0  # gathers over all elements (matrix-vector products) in a gathering solve
    links: int = 0  # node and pair links of the hierarchical solve
    method: str = "southwell"  # "southwell", "accelerated" (dense matrix) or "hierarchical" (node links)
    # The factor operator the solve used, x (N, C) -> F x: what each element gathers from values x over
    # the others (the irradiance F B from radiosity B). None when nothing shot.
    product: Callable[[np.ndarray], np.ndarray] | None = None
