"""Progressive shooting (Southwell iteration) over VPLs.

Each step the VPL with the most unshot power (unshot radiosity x area) shoots it to every VPL in
front of it: dB_j = rho_j * B_unshot_i * F(j <- i), then its unshot radiosity is zeroed. All state
is float64. The residual reported is an honest bound on what is still missing: unshot power U can
add at most U rho_max / (1 - rho_max) to the scene's radiosity power.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .form_factors import NEAR_FIELD_RADII, point_disc, point_polygon
from .geometry import polygon_area_3d
from .sampling import VPLSet
from .settings import BakeCancelled
from .visibility import Visibility

# sRGB's slope at black is 12.92, so half an 8-bit display step is at most this much linear radiance
# relative to the value that displays as white.
HALF_DISPLAY_STEP = 0.5 / 255.0 / 12.92


@dataclass
class StopRule:
    """When to stop shooting.

    power_threshold: stop when unshot power x rho_max / (1 - rho_max) / emitted power falls below it.
    display_rule:    stop when no VPL's radiosity can still change by half an 8-bit display step of
                     the brightest reflector (used when power_threshold is None).
    """

    power_threshold: float | None = None
    max_shots: int | None = None
    time_limit: float | None = None


@dataclass
class SolveResult:
    radiosity: np.ndarray  # (N, C)
    unshot: np.ndarray  # (N, C)
    shots: int
    rays_cast: int
    residual: float  # bound on the relative power still missing
    unshot_fraction: float  # unshot power / emitted power
    stop_reason: str
    converged: bool
    history: list[tuple[int, float]] = field(default_factory=list)  # (shots, residual)


# Memory for remembering each shooter's receivers and form factors, visibility included, so a VPL
# that shoots again (on average several times to converge) casts no ray and evaluates no kernel.
GATHER_CACHE_BYTES = 1 << 30


@dataclass
class ShotKernel:
    """Everything a shot needs about the VPLs, precomputed once, and the gather cache."""

    vpls: VPLSet
    visibility: Visibility | None
    cache_bytes: int = GATHER_CACHE_BYTES
    footprint_area: np.ndarray = field(init=False)
    _cache: dict = field(init=False, default_factory=dict)
    _cached_bytes: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.footprint_area = polygon_area_3d(self.vpls.footprint)

    def shot(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers and float32 form factors of a shot, from the cache when this VPL shot before.
        Visibility and geometry are static, so the answer never changes between shots."""
        hit = self._cache.get(shooter)
        if hit is not None:
            return hit
        receivers, factor = self.gather_factors(shooter)
        entry = (receivers.astype(np.int32), factor.astype(np.float32))
        size = entry[0].nbytes + entry[1].nbytes
        if self._cached_bytes + size <= self.cache_bytes:
            self._cache[shooter] = entry
            self._cached_bytes += size
        return entry

    def near_factor(self, receivers: np.ndarray, shooter: int) -> np.ndarray:
        """Exact polygon factor from the shooter's footprint, averaged over four points of each
        receiver's footprint: a point sample at the centre of a receiver next to the shooter would
        overstate its share (the factor grows like 1/d^2 there) and break reciprocity."""
        v = self.vpls
        corners = v.footprint[receivers, :4]
        centre = corners.mean(axis=1, keepdims=True)
        points = 0.5 * (centre + corners)  # quadrant centres of a square footprint
        count = len(receivers)
        normals = np.repeat(v.normal[receivers], 4, axis=0)
        exact = point_polygon(points.reshape(-1, 3), normals, v.footprint[shooter])
        return exact.reshape(count, 4).mean(axis=1)

    def gather_factors(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers of one shot and their form factors F(j <- shooter), visibility included.

        Returns (indices, factors). The factors are scaled down if together they would deliver
        more power than the shooter sends (sum_j A_j F_j <= A_i), which the far-field kernel can
        otherwise do next to receivers much larger than the shooter.
        """
        v = self.vpls
        origin = v.position[shooter]
        normal = v.normal[shooter]
        area = v.area[shooter]
        offset = v.position - origin
        along = offset @ normal
        front = np.flatnonzero(along > 0.0)
        offset = offset[front]
        distance2 = np.einsum("nd,nd->n", offset, offset)
        distance = np.sqrt(distance2)
        cos_shooter = along[front] / distance
        cos_receiver = -np.einsum("nd,nd->n", offset, v.normal[front]) / distance
        factor = point_disc(area, cos_shooter, cos_receiver, distance2)
        near = distance2 < (NEAR_FIELD_RADII**2) * area / np.pi
        if near.any():
            exact = self.near_factor(front[near], shooter)
            fp = self.footprint_area[shooter]
            factor[near] = exact * (area / fp if fp > 0 else 1.0)
        lit = factor > 0.0
        receivers = front[lit]
        factor = factor[lit]
        if self.visibility is not None and len(receivers):
            seen = self.visibility.visible(origin, normal, v.position[receivers], v.normal[receivers])
            receivers = receivers[seen]
            factor = factor[seen]
        delivered = float(v.area[receivers] @ factor)
        if delivered > area:
            factor = factor * (area / delivered)
        return receivers, factor


def solve(
    kernel: ShotKernel,
    reflectance: np.ndarray,
    emission: np.ndarray,
    rule: StopRule,
    interreflection: bool = True,
    progress: Callable[[int, float], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> SolveResult:
    """Shoot until the stop rule holds. reflectance, emission: (N, C) for C channels."""
    area = kernel.vpls.area
    radiosity = emission.astype(np.float64).copy()
    unshot = emission.astype(np.float64).copy()
    power = area * unshot.sum(axis=1)
    emitted = float(power.sum())
    rho_max = float(reflectance.max()) if reflectance.size else 0.0
    amplification = rho_max / (1.0 - rho_max) if rho_max < 1.0 else np.inf
    is_reflector = (reflectance.max(axis=1) > 0) & (emission.max(axis=1) <= 0)

    def residual_now() -> float:
        return float(power.sum()) * amplification / emitted if emitted > 0 else 0.0

    def display_converged() -> bool:
        peak = float(radiosity[is_reflector].max()) if is_reflector.any() else 0.0
        return peak > 0 and float(unshot.max()) * amplification < HALF_DISPLAY_STEP * peak

    started = time.perf_counter()
    last_report = started
    shots = 0
    history = [(0, residual_now())]
    stop_reason, converged = "", False
    while True:
        residual = residual_now()
        if residual <= 0.0 or not np.isfinite(power).all() or power.max() <= 0.0:
            stop_reason, converged = "converged: no unshot power left", True
            break
        if rule.power_threshold is not None:
            if residual < rule.power_threshold:
                stop_reason, converged = f"converged: residual {residual:.2e} below threshold {rule.power_threshold:.2e}", True
                break
        elif shots % 16 == 0 and display_converged():
            stop_reason, converged = "converged: remaining light changes no texel by half an 8-bit display step", True
            break
        if rule.max_shots is not None and shots >= rule.max_shots:
            stop_reason = f"stopped by the shot cap ({rule.max_shots}) at residual {residual:.2e}"
            break
        now = time.perf_counter()
        if rule.time_limit is not None and now - started >= rule.time_limit:
            stop_reason = f"stopped by the time limit ({rule.time_limit:g} s) at residual {residual:.2e}"
            break
        if should_cancel is not None and should_cancel():
            raise BakeCancelled("bake cancelled")
        if progress is not None and now - last_report > 0.1:
            progress(shots, residual)
            last_report = now

        shooter = int(np.argmax(power))
        sent = unshot[shooter].copy()
        unshot[shooter] = 0.0
        power[shooter] = 0.0
        receivers, factor = kernel.shot(shooter)
        gained = reflectance[receivers] * (factor[:, None] * sent[None, :])
        radiosity[receivers] += gained
        if interreflection:
            unshot[receivers] += gained
            power[receivers] += area[receivers] * gained.sum(axis=1)
        shots += 1
        if shots % 64 == 0:
            history.append((shots, residual_now()))
    history.append((shots, residual_now()))
    rays = kernel.visibility.rays_cast if kernel.visibility is not None else 0
    return SolveResult(
        radiosity=radiosity,
        unshot=unshot,
        shots=shots,
        rays_cast=rays,
        residual=residual_now(),
        unshot_fraction=float(power.sum()) / emitted if emitted > 0 else 0.0,
        stop_reason=stop_reason,
        converged=converged,
        history=history,
    )
