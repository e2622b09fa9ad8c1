"""The gathering solve: (I - M) B = E, M = diag(rho) F, by restarted GMRES on the whole factor
operator at once (product(x) = F x: the dense matrix or the node links, assembly.py), each cycle
safeguarded, then one Jacobi sweep; the colour channels run in lockstep, so each step's gather is
one product F X for all of them.

The reported residual is the bound on what is missing, ||r||_{A,1} / (1 - rho_max) / emitted,
r = E + M B - B the residual and ||x||_{A,1} = sum_j A_j |x_j| the power norm; F has no negative
entry and every column delivers at most what it sends (sum_j A_j F_ji <= A_i), so ||M x||_{A,1} <= rho_max ||x||_{A,1}
and the missing power (I - M)^-1 r is bounded by it. Starting from B = E, r = M E, so the bound
starts at the shooting bound before the first shot.

A GMRES cycle (which minimises the area-weighted 2-norm) is kept for a channel only if it lowers
that channel's power norm of the residual and leaves no radiosity negative; the Jacobi sweep
B <- E + M B that follows maps r to M r, so every outer step shrinks the bound by at least
rho_max: the iteration converges at least as fast as Jacobi, and the reported residual never grows.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..settings import BakeCancelled
from .stop import HALF_DISPLAY_STEP, StopReason, StopRule, display_peak

GMRES_RESTART = 24  # Krylov vectors per GMRES cycle
# Jacobi sweeps before GMRES: each adds one bounce of light, so a preview shows them one by one, and
# GMRES starts from light already spread through the scene.
FIRST_BOUNCES = 2


@dataclass
class Gathered:
    """Where a gathering solve stopped."""

    radiosity: np.ndarray  # (N, C) B
    residual: np.ndarray  # (N, C) r = E + M B - B
    sweeps: int  # gathers over all elements (products F x) taken
    stop: StopReason
    bound: float  # the reported residual, the bound on the relative power still missing


@dataclass
class Gathering:
    """One gathering solve of (I - M) B = E: the operator, the system, the rule and the callbacks;
    `run` solves. Also the measures its steps share: the area weights W = sqrt(A) of GMRES's norm,
    the power norm and the bounds on the residual."""

    product: Callable[[np.ndarray], np.ndarray]  # x (N, C) -> F x
    reflectance: np.ndarray  # (N, C) rho
    emission: np.ndarray  # (N, C) E, the source light
    area: np.ndarray  # (N,)
    is_reflector: np.ndarray  # (N,) the elements whose light the display rule measures
    emitted: float  # power of E
    rho_max: float
    rule: StopRule
    progress: Callable[[int, float], None] | None = None
    should_cancel: Callable[[], bool] | None = None
    on_iterate: Callable[[np.ndarray, np.ndarray], None] | None = None
    weight: np.ndarray = field(init=False)  # (N, 1) sqrt(A), 1 where A is 0

    def __post_init__(self) -> None:
        n = len(self.area)
        weight = np.sqrt(self.area)
        self.weight = np.where(weight > 0, weight, 1.0)[:, None]
        self.inv_weight = 1.0 / self.weight
        self.amplification = 1.0 / (1.0 - self.rho_max)
        # Per-element bound for the display rule: ||(I - M)^-1 r||_inf <= ||r||_inf / (1 - q), q = max row sum of M.
        self.q = float((self.reflectance.max(axis=1) * self.product(np.ones((n, 1)))[:, 0]).max()) if n else 0.0

    def residual_of(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F x, E + M x - x): the gather and the residual of radiosity x."""
        gathered = self.product(x)
        return gathered, self.emission + self.reflectance * gathered - x

    def norm1(self, r: np.ndarray) -> np.ndarray:
        return (self.area[:, None] * np.abs(r)).sum(axis=0)

    def bound_of(self, r: np.ndarray) -> float:
        return float(self.norm1(r).sum()) * self.amplification / self.emitted if self.emitted > 0 else 0.0

    def display_converged(self, xv: np.ndarray, r: np.ndarray) -> bool:
        if self.q >= 1.0:
            return False
        peak = display_peak(xv, self.is_reflector)
        return peak > 0 and float(np.abs(r).max()) / (1.0 - self.q) < HALF_DISPLAY_STEP * peak

    # Early exit inside a GMRES cycle: ||r||_{A,1} = sum_j w_j (w_j |r_j|) <= ||w||_2 ||W r||_2 (Cauchy-
    # Schwarz), so a channel may stop once its own least-squares residual ||W r||_2 is below this
    # target: the power-norm bound then holds too (it is checked with a true gather after).
    # For the display rule the cycle stops once ||W r||_2 / ||w||_2 (the residual's area-weighted rms)
    # is below the step: a guess at ||r||_inf, good enough to end a cycle; whether to stop solving is
    # decided on the true residual (display_converged).
    def early_target(self, xv: np.ndarray) -> float:
        rule, emitted, channels = self.rule, self.emitted, self.emission.shape[1]
        if rule.power_threshold is not None:
            return rule.power_threshold * emitted / (self.amplification * channels * float(np.linalg.norm(self.weight))) if emitted > 0 else 0.0
        if self.q >= 1.0:
            return 0.0
        return HALF_DISPLAY_STEP * display_peak(xv, self.is_reflector) * (1.0 - self.q) * float(np.linalg.norm(self.weight))

    def run(self, history: list[tuple[int, float]]) -> Gathered:
        """Gather from B = E until the rule stops it, appending (shots, residual) to `history` (a
        sweep counting as N shots). on_iterate(B, F B) is called after each outer step."""
        n = len(self.area)
        x = self.emission.copy()
        _, residual = self.residual_of(x)
        sweeps = 1  # the residual above
        bound = self.bound_of(residual)
        history.append((0, bound))
        bounces = 0
        while True:
            stop = self.stop_test(x, residual, bound, sweeps)
            if stop is not None:
                return Gathered(x, residual, sweeps, stop, bound)
            if self.should_cancel is not None and self.should_cancel():
                raise BakeCancelled("bake cancelled")
            if self.progress is not None:
                self.progress(sweeps * n, bound)
            if bounces >= FIRST_BOUNCES:
                sweeps += self.safeguarded_cycle(x, residual)
            # Jacobi sweep: B <- B + r = E + M B, so r <- M r; the first ones are the first bounces.
            x = x + residual
            gathered, residual = self.residual_of(x)
            sweeps += 1
            bounces += 1
            bound = self.bound_of(residual)
            history.append((sweeps * n, bound))
            if self.on_iterate is not None:
                self.on_iterate(x, gathered)

    def stop_test(self, x: np.ndarray, residual: np.ndarray, bound: float, sweeps: int) -> StopReason | None:
        """Why to stop at radiosity x with this residual and bound after `sweeps` gathers; None: go on."""
        rule = self.rule
        if rule.power_threshold is not None:
            if bound < rule.power_threshold:
                return StopReason.THRESHOLD
        elif self.display_converged(x, residual):
            return StopReason.DISPLAY_STEP
        if bound <= 0.0:
            return StopReason.NO_RESIDUAL
        if not np.isfinite(bound):
            return StopReason.NOT_FINITE
        if rule.max_shots is not None and sweeps * len(self.area) >= rule.max_shots:
            return StopReason.SHOT_CAP
        if rule.out_of_time():
            return StopReason.TIME_LIMIT
        return None

    def safeguarded_cycle(self, x: np.ndarray, residual: np.ndarray) -> int:
        """One GMRES cycle from x, kept (in x and residual, in place) for the channels whose power norm
        of the residual it does not raise and whose radiosity it leaves non-negative. Returns the
        gathers taken, the true residual's included."""
        before = self.norm1(residual)
        dx, gathers = self.gmres_cycle(residual, self.early_target(x + residual))  # x + r: one sweep ahead, lit at the start
        trial = x + dx
        _, r_trial = self.residual_of(trial)
        keep = (trial >= 0).all(axis=0) & (self.norm1(r_trial) <= before)
        x[:, keep], residual[:, keep] = trial[:, keep], r_trial[:, keep]
        return gathers + 1

    def gmres_cycle(self, r0: np.ndarray, target: float) -> tuple[np.ndarray, int]:
        """Per channel, the correction minimising ||W (r0 - (I - M) dx)||_2 over the Krylov space of
        r0, W = sqrt(A); a channel stops early once that minimum is below `target`. Returns
        the corrections and the gathers taken. Checks for cancel at every gather."""
        krylov = _Krylov.of(r0 * self.weight)
        gathers = 0
        for k in range(GMRES_RESTART):
            if krylov.done.all() or (k > 0 and self.rule.out_of_time()):
                break
            if self.should_cancel is not None and self.should_cancel():
                raise BakeCancelled("bake cancelled")
            y = krylov.basis[k] * self.inv_weight
            krylov.extend(k, (y - self.reflectance * self.product(y)) * self.weight)  # W (I - M) W^-1 applied to the basis vector
            gathers += 1
            if target > 0.0:
                krylov.stop_below(k, target)
        return krylov.correction() * self.inv_weight, gathers


@dataclass
class _Krylov:
    """One GMRES cycle's Arnoldi process for every channel at once: the orthonormal basis, the
    Hessenberg matrices, the vectors each channel uses, and which channels are done."""

    basis: np.ndarray  # (GMRES_RESTART + 1, N, C)
    hess: np.ndarray  # (C, GMRES_RESTART + 1, GMRES_RESTART)
    beta: np.ndarray  # (C,) the norm of each channel's start vector
    size: np.ndarray  # (C,) Krylov vectors each channel uses
    done: np.ndarray  # (C,)

    @classmethod
    def of(cls, b: np.ndarray) -> _Krylov:
        """The start of a cycle from the weighted residual b (N, C)."""
        n, channels = b.shape
        beta = np.linalg.norm(b, axis=0)
        m = GMRES_RESTART
        basis = np.zeros((m + 1, n, channels))
        done = beta == 0.0
        basis[0] = b / np.where(done, 1.0, beta)
        return cls(basis, np.zeros((channels, m + 1, m)), beta, np.zeros(channels, dtype=int), done)

    def extend(self, k: int, w: np.ndarray) -> None:
        """Orthogonalise w, the operator applied to basis vector k, against the basis into vector k + 1
        (modified Gram-Schmidt, twice for stability); a channel whose new vector vanishes is done."""
        basis, hess = self.basis, self.hess
        for _ in range(2):
            for i in range(k + 1):
                h = np.einsum("nc,nc->c", w, basis[i])
                hess[:, i, k] += h
                w -= h * basis[i]
        height = np.linalg.norm(w, axis=0)
        hess[:, k + 1, k] = height
        self.size[~self.done] = k + 1
        broke = height <= 1e-14 * np.where(self.beta > 0, self.beta, 1.0)
        basis[k + 1] = np.where(self.done | broke, 0.0, w / np.where(height > 0, height, 1.0))
        self.done = self.done | broke

    def stop_below(self, k: int, target: float) -> None:
        """Mark done the channels whose least-squares residual over k + 1 vectors is below target."""
        for c in np.flatnonzero(~self.done):
            if _least_squares(self.hess[c], self.beta[c], k + 1)[1] < target:
                self.done[c] = True

    def correction(self) -> np.ndarray:
        """(N, C) each channel's least-squares combination of its basis vectors (weighted space)."""
        _, n, channels = self.basis.shape
        dx = np.zeros((n, channels))
        for c in range(channels):
            if self.size[c]:
                y, _ = _least_squares(self.hess[c], self.beta[c], int(self.size[c]))
                dx[:, c] = self.basis[: self.size[c], :, c].T @ y
        return dx


def _least_squares(hess: np.ndarray, beta: float, k: int) -> tuple[np.ndarray, float]:
    rhs = np.zeros(k + 1)
    rhs[0] = beta
    y = np.linalg.lstsq(hess[: k + 1, :k], rhs, rcond=None)[0]
    return y, float(np.linalg.norm(rhs - hess[: k + 1, :k] @ y))
