"""Progressive shooting (Southwell iteration): each step the element with the most unshot power
(unshot radiosity x area) shoots it to every element in front of it, dB_j = rho_j * B_unshot_i * F(j <- i),
then its unshot radiosity is zeroed. A shooter's factors are computed when it first shoots and cached
(`ShotKernel.shot`), so memory stays O(N). The residual is the bound on what is still missing:
unshot power U can add at most U rho_max / (1 - rho_max) to the scene's radiosity power.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..settings import BakeCancelled
from .kernel import ShotKernel
from .stop import HALF_DISPLAY_STEP, SolveResult, StopReason, StopRule, display_peak, stop_words


@dataclass
class Shooting:
    """The state of a shooting solve (radiosity, unshot radiosity and power, changed in place by
    `run`) and what it shoots with."""

    kernel: ShotKernel
    reflectance: np.ndarray  # (N, C) rho
    radiosity: np.ndarray  # (N, C) B so far
    unshot: np.ndarray  # (N, C) radiosity received and not yet shot
    power: np.ndarray  # (N,) unshot power, area x unshot summed over the channels
    is_reflector: np.ndarray  # (N,) the elements whose light the display rule measures
    emitted: float  # power of the source light
    amplification: float  # rho_max / (1 - rho_max): what unshot power may still add
    rule: StopRule
    interreflection: bool = True  # whether receivers shoot on what they gain
    progress: Callable[[int, float], None] | None = None
    should_cancel: Callable[[], bool] | None = None
    received: np.ndarray | None = None  # (N, C) if kept: the irradiance shot so far, F (B - unshot)

    def residual(self) -> float:
        """The bound on the relative power still missing: unshot power x rho_max / (1 - rho_max) / emitted."""
        return float(self.power.sum()) * self.amplification / self.emitted if self.emitted > 0 else 0.0

    def unshot_fraction(self) -> float:
        """Unshot power / emitted power."""
        return float(self.power.sum()) / self.emitted if self.emitted > 0 else 0.0

    def display_converged(self) -> bool:
        peak = display_peak(self.radiosity, self.is_reflector)
        return peak > 0 and float(self.unshot.max()) * self.amplification < HALF_DISPLAY_STEP * peak

    def run(self, history: list[tuple[int, float]], started: float) -> SolveResult:
        """Shoot until the rule stops it, appending (shots, residual) to `history` every 64 shots and
        at the end; progress is reported at most every 0.1 s from `started` (a perf_counter time)."""
        shots = 0
        last_report = started
        while True:
            residual = self.residual()
            stop = self.stop_test(residual, shots)
            if stop is not None:
                break
            now = time.perf_counter()
            if self.rule.out_of_time():
                stop = StopReason.TIME_LIMIT
                break
            if self.should_cancel is not None and self.should_cancel():
                raise BakeCancelled("bake cancelled")
            if self.progress is not None and now - last_report > 0.1:
                self.progress(shots, residual)
                last_report = now
            self.shoot_once()
            shots += 1
            if shots % 64 == 0:
                history.append((shots, self.residual()))
        history.append((shots, self.residual()))
        kernel = self.kernel
        return SolveResult(
            radiosity=self.radiosity,
            unshot=self.unshot,
            shots=shots,
            rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
            residual=self.residual(),
            unshot_fraction=self.unshot_fraction(),
            stop=stop,
            stop_reason=stop_words(stop, self.rule, residual),
            converged=stop.converged,
            history=history,
            product=shot_product(kernel),
        )

    def stop_test(self, residual: float, shots: int) -> StopReason | None:
        """Why to stop at this residual after `shots` shots, the time limit aside; None: go on."""
        power, rule = self.power, self.rule
        if residual <= 0.0 or not np.isfinite(power).all() or not len(power) or power.max() <= 0.0:
            return StopReason.NO_UNSHOT_POWER
        if rule.power_threshold is not None:
            if residual < rule.power_threshold:
                return StopReason.THRESHOLD
        elif shots % 16 == 0 and self.display_converged():
            return StopReason.DISPLAY_STEP
        if rule.max_shots is not None and shots >= rule.max_shots:
            return StopReason.SHOT_CAP
        return None

    def shoot_once(self) -> int:
        """The element with the most unshot power shoots it; returns that element."""
        shooter = int(np.argmax(self.power))
        sent = self.unshot[shooter].copy()
        self.unshot[shooter] = 0.0
        self.power[shooter] = 0.0
        receivers, factor = self.kernel.shot(shooter)
        irradiance = factor[:, None] * sent[None, :]
        gained = self.reflectance[receivers] * irradiance
        self.radiosity[receivers] += gained
        if self.received is not None:
            self.received[receivers] += irradiance
        if self.interreflection:
            self.unshot[receivers] += gained
            area = self.kernel.elements.area
            self.power[receivers] += area[receivers] * gained.sum(axis=1)
        return shooter


def shot_product(kernel: ShotKernel) -> Callable[[np.ndarray], np.ndarray]:
    """The factor operator of a shooting solve, x -> F x, from every element's shot factors (cached
    for those that shot)."""

    def product(x: np.ndarray) -> np.ndarray:
        """F x from every element's shot factors (cached for those that shot)."""
        out = np.zeros((len(x),) + x.shape[1:])
        for shooter in np.flatnonzero(np.abs(x).reshape(len(x), -1).max(axis=1) > 0):
            receivers, factor = kernel.shot(int(shooter))
            out[receivers] += factor.astype(np.float64)[:, None] * x[shooter][None, :]
        return out

    return product
