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

from .form_factors import MID_FIELD_RADII, MID_ORDER, NEAR_FIELD_RADII, NEAR_ORDER, footprint_quadrature, point_disc, point_polygon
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
    sweeps: int = 0  # gathers over all VPLs (matrix-vector products) in the accelerated phase
    method: str = "southwell"  # "southwell" or "accelerated"


# Memory for remembering each shooter's receivers and form factors, visibility included, so a VPL
# that shoots again (on average several times to converge) casts no ray and evaluates no kernel.
GATHER_CACHE_BYTES = 1 << 30
# Largest error of B in a closed scene that the far-field kernel's bias may cause (see ShotKernel.prepare).
KERNEL_TOLERANCE = 0.01


@dataclass
class ShotKernel:
    """Everything a shot needs about the VPLs, precomputed once, and the gather cache."""

    vpls: VPLSet
    visibility: Visibility | None
    cache_bytes: int = GATHER_CACHE_BYTES
    # Pairs within this many radii get exact polygon factors (MID_FIELD_RADII unless widened by
    # `prepare` for a highly reflective scene); None: not chosen yet.
    mid_field_radii: float | None = None
    footprint_area: np.ndarray = field(init=False)
    _cache: dict = field(init=False, default_factory=dict)
    _cached_bytes: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.footprint_area = polygon_area_3d(self.vpls.footprint)
        self._near_points, self._near_weights = footprint_quadrature(self.vpls.footprint, NEAR_ORDER)
        self._mid_points, self._mid_weights = footprint_quadrature(self.vpls.footprint, MID_ORDER)
        # Live corners of each footprint (the rest repeat corner 0): Lambert's sum skips the padding.
        fp = self.vpls.footprint
        padding = np.all(fp == fp[:, :1], axis=2)
        padding[:, :3] = False
        live = ~padding
        self._corner_count = np.where(live.all(axis=1), fp.shape[1], np.argmax(~live, axis=1))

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

    def prepare(self, rho_max: float) -> None:
        """Choose the exact-factor radius for a scene whose largest reflectance is rho_max, unless it
        was set or factors were already computed. The point-disc kernel's bias at R radii is
        A / (pi d^2) = 1 / R^2 of each factor, which a furnace amplifies to an error of about
        rho / (1 - rho) / R^2 in B: R is chosen so that is at most KERNEL_TOLERANCE."""
        if self.mid_field_radii is not None or self._cache:
            return
        radii = MID_FIELD_RADII
        if 0.0 < rho_max < 1.0:
            radii = max(radii, float(np.sqrt(rho_max / ((1.0 - rho_max) * KERNEL_TOLERANCE))))
        self.mid_field_radii = radii

    @property
    def cached_shooters(self) -> int:
        return len(self._cache)

    def fits_in_cache(self) -> bool:
        """Whether every VPL's shot could be cached (needed by the accelerated solve): about
        8 bytes per receiver, half the VPLs in front of each shooter on average, bounded by all."""
        n = len(self.vpls)
        return 8.0 * n * n <= self.cache_bytes

    def _receiver_average(self, receivers: np.ndarray, shooter: int, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Exact polygon factor from the shooter's footprint, averaged over quadrature points of each
        receiver's footprint; points behind the shooter's plane see none of it."""
        v = self.vpls
        pts = points[receivers]  # (M, P, 3)
        m, count = pts.shape[:2]
        normals = np.repeat(v.normal[receivers], count, axis=0)
        polygon = v.footprint[shooter, : self._corner_count[shooter]]
        exact = point_polygon(pts.reshape(-1, 3), normals, polygon).reshape(m, count)
        ahead = (pts - v.position[shooter]) @ v.normal[shooter] > 0
        return np.einsum("mp,mp->m", exact * ahead, weights[receivers])

    def _shooter_average(self, receivers: np.ndarray, shooter: int) -> np.ndarray:
        """The same area-to-area factor by reciprocity, integrated over the smaller element:
        A_j G_ji = integral over the shooter of F(y -> footprint_j); used where the receiver is the
        larger of the two, so a tiny shooter next to a big receiver is not point-sampled by it."""
        v = self.vpls
        pts = self._near_points[shooter]  # (P, 3)
        weights = self._near_weights[shooter]
        m, count = len(receivers), len(pts)
        points = np.broadcast_to(pts, (m, count, 3)).reshape(-1, 3)
        normals = np.broadcast_to(v.normal[shooter], (m * count, 3))
        polygons = np.repeat(v.footprint[receivers, : int(self._corner_count[receivers].max())], count, axis=0)
        exact = point_polygon(points, normals, polygons).reshape(m, count)
        # The receiver only receives on its front side.
        ahead = np.einsum("mpd,md->mp", pts[None, :, :] - v.position[receivers][:, None, :], v.normal[receivers]) > 0
        return (exact * ahead) @ weights

    def near_factor(self, receivers: np.ndarray, shooter: int) -> np.ndarray:
        """F(j <- i) / (A_i / footprint_i) for near pairs: the footprint-to-footprint factor, the
        exact polygon factor over the larger footprint integrated by Gauss points over the smaller."""
        fp = self.footprint_area
        result = np.zeros(len(receivers))
        bigger = fp[receivers] > fp[shooter]
        if (~bigger).any():
            result[~bigger] = self._receiver_average(receivers[~bigger], shooter, self._near_points, self._near_weights)
        if bigger.any():
            j = receivers[bigger]
            result[bigger] = self._shooter_average(j, shooter) * (fp[shooter] / fp[j])
        return result

    def gather_factors(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers of one shot and their form factors F(j <- shooter), visibility included.

        Pairs closer than NEAR_FIELD_RADII radii of the larger footprint get the exact
        footprint-to-footprint factor (`near_factor`), pairs within MID_FIELD_RADII the exact polygon
        factor of the shooter's footprint averaged over a few points of the receiver's, the rest the
        point-disc kernel. Returns (indices, factors). The factors are scaled down if together they
        would deliver more power than the shooter sends (sum_j A_j F_j <= A_i).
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
        # Squared radius of the larger footprint, by its geometric area: a VPL's area is its share of
        # the shooting (smaller on coincident layers, sampling.share_coincident), not its size.
        reach2 = np.maximum(self.footprint_area[front], self.footprint_area[shooter]) / np.pi
        near = distance2 < (NEAR_FIELD_RADII**2) * reach2
        if self.mid_field_radii is None:
            self.mid_field_radii = MID_FIELD_RADII
        mid = ~near & (distance2 < (self.mid_field_radii**2) * reach2)
        fp = self.footprint_area[shooter]
        scale = area / fp if fp > 0 else 1.0
        if near.any():
            factor[near] = self.near_factor(front[near], shooter) * scale
        if mid.any():
            factor[mid] = self._receiver_average(front[mid], shooter, self._mid_points, self._mid_weights) * scale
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
    method: str = "auto",
    direct: np.ndarray | None = None,
) -> SolveResult:
    """Shoot until the stop rule holds. reflectance, emission: (N, C) for C channels.

    direct: (N, C) radiosity already reflected from lamps and the sky (rho x their irradiance). It
    starts as radiosity and, when interreflection is on, as unshot radiosity; the VPLs holding it are
    reflectors, not emitters, for the display rule.

    method: "southwell" shoots to the end; "accelerated" switches, after one shot per active VPL, to
    the accelerated gather on the cached factors (`_accelerate`); "auto" does so when the whole
    factor matrix fits in memory and plain shooting would need more than ACCELERATE_ABOVE shots per
    VPL, which it does at high reflectance (about 3.3 / (1 - rho_max) shots per VPL).
    """
    if method not in ("auto", "southwell", "accelerated"):
        raise ValueError(f"unknown solve method {method!r}")
    area = kernel.vpls.area
    is_reflector = (reflectance.max(axis=1) > 0) & (emission.max(axis=1) <= 0)
    source = emission.astype(np.float64) + (0.0 if direct is None else direct)
    radiosity = source.copy()
    unshot = (source if interreflection else emission.astype(np.float64)).copy()
    power = area * unshot.sum(axis=1)
    emitted = float((area * source.sum(axis=1)).sum())
    rho_max = float(reflectance.max()) if reflectance.size else 0.0
    amplification = rho_max / (1.0 - rho_max) if rho_max < 1.0 else np.inf
    kernel.prepare(rho_max)
    active = int(((reflectance.max(axis=1) > 0) | (emission.max(axis=1) > 0)).sum())
    switch_at = None
    if interreflection and rho_max < 1.0 and method != "southwell":
        if method == "accelerated":
            switch_at = active
        elif kernel.fits_in_cache() and 3.3 / (1.0 - rho_max) > ACCELERATE_ABOVE:
            switch_at = int(ACCELERATE_AFTER * active)

    def residual_now() -> float:
        return float(power.sum()) * amplification / emitted if emitted > 0 else 0.0

    def display_converged() -> bool:
        peak = float(radiosity[is_reflector].max()) if is_reflector.any() else 0.0
        return peak > 0 and float(unshot.max()) * amplification < HALF_DISPLAY_STEP * peak

    started = time.perf_counter()
    state = {"shots": 0, "last_report": started}
    history = [(0, residual_now())]

    def shoot(switch: int | None) -> tuple[str, bool, bool]:
        """Southwell shooting until the rule stops it or `switch` shots; returns (reason, converged, switched)."""
        shots = state["shots"]
        try:
            while True:
                residual = residual_now()
                if residual <= 0.0 or not np.isfinite(power).all() or not len(power) or power.max() <= 0.0:
                    return "converged: no unshot power left", True, False
                if rule.power_threshold is not None:
                    if residual < rule.power_threshold:
                        return f"converged: residual {residual:.2e} below threshold {rule.power_threshold:.2e}", True, False
                elif shots % 16 == 0 and display_converged():
                    return "converged: remaining light changes no texel by half an 8-bit display step", True, False
                if rule.max_shots is not None and shots >= rule.max_shots:
                    return f"stopped by the shot cap ({rule.max_shots}) at residual {residual:.2e}", False, False
                now = time.perf_counter()
                if rule.time_limit is not None and now - started >= rule.time_limit:
                    return f"stopped by the time limit ({rule.time_limit:g} s) at residual {residual:.2e}", False, False
                if should_cancel is not None and should_cancel():
                    raise BakeCancelled("bake cancelled")
                if progress is not None and now - state["last_report"] > 0.1:
                    progress(shots, residual)
                    state["last_report"] = now
                if switch is not None and shots >= switch:
                    return "", False, True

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
        finally:
            state["shots"] = shots

    stop_reason, converged, switched = shoot(switch_at)
    if switched:
        history.append((state["shots"], residual_now()))
        outcome = _accelerate(kernel, reflectance, source, radiosity, rule, emitted, rho_max, is_reflector,
                              state["shots"], started, history, progress, should_cancel)
        if outcome is not None:
            x, residual_vector, sweeps, stop_reason, converged, bound = outcome
            rays = kernel.visibility.rays_cast if kernel.visibility is not None else 0
            return SolveResult(
                radiosity=x,
                unshot=residual_vector,
                shots=state["shots"],
                rays_cast=rays,
                residual=bound,
                unshot_fraction=float((area[:, None] * np.abs(residual_vector)).sum()) / emitted if emitted > 0 else 0.0,
                stop_reason=stop_reason,
                converged=converged,
                history=history,
                sweeps=sweeps,
                method="accelerated",
            )
        stop_reason, converged, _ = shoot(None)  # the factors do not fit: plain shooting to the end
    history.append((state["shots"], residual_now()))
    rays = kernel.visibility.rays_cast if kernel.visibility is not None else 0
    return SolveResult(
        radiosity=radiosity,
        unshot=unshot,
        shots=state["shots"],
        rays_cast=rays,
        residual=residual_now(),
        unshot_fraction=float(power.sum()) / emitted if emitted > 0 else 0.0,
        stop_reason=stop_reason,
        converged=converged,
        history=history,
    )


# Plain shooting first; the accelerated gather takes over after this many shots per active VPL (it
# needs every VPL's factors, which one shot each computes and caches) when plain shooting is expected
# to need more than ACCELERATE_ABOVE shots per VPL (about 3.3 / (1 - rho_max) for a residual of 1e-3).
# Measured (docs/hard_cases.md): furnace cube, 384 VPLs, to 1e-3: rho 0.5 Southwell 0.36 s, accelerated
# 0.36 s; rho 0.8 0.53 / 0.49 s; rho 0.9 0.75 / 0.37 s; rho 0.99 6.8 / 0.49 s. Cornell box at spacing
# 0.1 (rho_max 0.78): 7.9-9.7 s either way, so moderate reflectance keeps plain shooting.
ACCELERATE_AFTER = 1.0
ACCELERATE_ABOVE = 20.0  # expected Southwell shots per VPL; 20 means rho_max > 0.835
GMRES_RESTART = 24  # Krylov vectors per GMRES cycle
# Memory for the assembled factor matrix (row, column, value: 16 bytes a factor).
ACCELERATED_MATRIX_BYTES = 1 << 30


def _accelerate(kernel, reflectance, emission, radiosity, rule, emitted, rho_max, is_reflector,
                shots, started, history, progress, should_cancel):
    """Solve (I - M) B = E, M = diag(rho) F, on the cached shot factors by restarted GMRES, each
    cycle safeguarded, then one Jacobi sweep.

    The reported residual is the bound on what is missing, ||r||_{A,1} / (1 - rho_max) / emitted,
    r = E + M B - B the residual and ||x||_{A,1} = sum_j A_j |x_j| the power norm; every shot's
    factors deliver at most what it sent (sum_j A_j F_ji <= A_i), so ||M x||_{A,1} <= rho_max ||x||_{A,1}
    and the missing power (I - M)^-1 r is bounded by it. At the switch r = M U (U the unshot
    radiosity), so the bound starts at or below the shooting bound U rho_max / (1 - rho_max).

    A GMRES cycle (which minimises the area-weighted 2-norm) is kept only if it lowers the power
    norm of the residual and leaves no radiosity negative; the Jacobi sweep B <- E + M B that follows
    maps r to M r, so every outer step shrinks the bound by at least rho_max: the iteration converges
    at least as fast as Jacobi, and the reported residual never grows. Returns None if the factor
    matrix does not fit in memory.
    """
    v = kernel.vpls
    n = len(v)
    area = v.area
    channels = radiosity.shape[1]
    needed = np.flatnonzero((reflectance.max(axis=1) > 0) | (emission.max(axis=1) > 0))
    # Every column the matrix needs: VPLs that can carry radiosity.
    rows_parts, cols_parts, vals_parts = [], [], []
    total = 0
    last_report = time.perf_counter()
    for count, shooter in enumerate(needed):
        receivers, factor = kernel.shot(int(shooter))
        total += len(receivers)
        if total * 16 > ACCELERATED_MATRIX_BYTES:
            return None
        rows_parts.append(receivers)
        cols_parts.append(np.full(len(receivers), shooter, dtype=np.int32))
        vals_parts.append(factor)
        if count % 64 == 0:
            if should_cancel is not None and should_cancel():
                raise BakeCancelled("bake cancelled")
            now = time.perf_counter()
            if progress is not None and now - last_report > 0.1:
                progress(shots, history[-1][1])
                last_report = now
    rows = np.concatenate(rows_parts) if rows_parts else np.zeros(0, dtype=np.int32)
    cols = np.concatenate(cols_parts) if cols_parts else np.zeros(0, dtype=np.int32)
    vals = np.concatenate(vals_parts).astype(np.float64) if vals_parts else np.zeros(0)
    del rows_parts, cols_parts, vals_parts

    def gather(x: np.ndarray) -> np.ndarray:
        """F x for one channel (float64 accumulation)."""
        return np.bincount(rows, weights=vals * x[cols], minlength=n)

    row_sums = gather(np.ones(n))
    weight = np.sqrt(area)
    weight = np.where(weight > 0, weight, 1.0)
    inv_weight = 1.0 / weight
    x = radiosity.copy()
    residual = np.empty_like(x)
    for c in range(channels):
        residual[:, c] = emission[:, c] + reflectance[:, c] * gather(x[:, c]) - x[:, c]
    amplification = 1.0 / (1.0 - rho_max)
    # Per-VPL bound for the display rule: ||(I - M)^-1 r||_inf <= ||r||_inf / (1 - q), q = max row sum of M.
    q = float((reflectance.max(axis=1) * row_sums).max()) if n else 0.0

    def norm1(r: np.ndarray) -> np.ndarray:
        return (area[:, None] * np.abs(r)).sum(axis=0)

    def bound_of(r: np.ndarray) -> float:
        return float(norm1(r).sum()) * amplification / emitted if emitted > 0 else 0.0

    def display_converged(xv: np.ndarray, r: np.ndarray) -> bool:
        if q >= 1.0:
            return False
        peak = float(xv[is_reflector].max()) if is_reflector.any() else 0.0
        return peak > 0 and float(np.abs(r).max()) / (1.0 - q) < HALF_DISPLAY_STEP * peak

    # Early exit inside a GMRES cycle: ||r||_{A,1} = sum_j w_j (w_j |r_j|) <= ||w||_2 ||W r||_2 (Cauchy-
    # Schwarz), so a cycle may stop once its own least-squares residual ||W r||_2 is below this target
    # per channel: the power-norm bound then holds too (it is checked with a true gather after).
    if rule.power_threshold is not None and emitted > 0:
        early_target = rule.power_threshold * emitted / (amplification * channels * float(np.linalg.norm(weight)))
    else:
        early_target = 0.0

    def gmres_cycle(c: int, r0: np.ndarray) -> np.ndarray:
        """Correction minimising ||W (r0 - (I - M) dx)||_2 over the Krylov space of r0, W = sqrt(A);
        stops early once that minimum is below `early_target`. Checks for cancel at every gather."""
        rho = reflectance[:, c]

        def op(z: np.ndarray) -> np.ndarray:  # W (I - M) W^-1 z
            y = z * inv_weight
            return (y - rho * gather(y)) * weight

        b = r0 * weight
        beta = float(np.linalg.norm(b))
        if beta == 0.0:
            return np.zeros(n)
        m = GMRES_RESTART
        basis = np.zeros((m + 1, n))
        hess = np.zeros((m + 1, m))
        basis[0] = b / beta
        k = 0
        for k in range(m):
            if should_cancel is not None and should_cancel():
                raise BakeCancelled("bake cancelled")
            w = op(basis[k])
            for i in range(k + 1):  # modified Gram-Schmidt, twice for stability
                h = float(w @ basis[i])
                hess[i, k] += h
                w -= h * basis[i]
            for i in range(k + 1):
                h = float(w @ basis[i])
                hess[i, k] += h
                w -= h * basis[i]
            hess[k + 1, k] = float(np.linalg.norm(w))
            if hess[k + 1, k] <= 1e-14 * beta:
                k += 1
                break
            basis[k + 1] = w / hess[k + 1, k]
            if early_target > 0.0:
                rhs = np.zeros(k + 2)
                rhs[0] = beta
                y = np.linalg.lstsq(hess[: k + 2, : k + 1], rhs, rcond=None)[0]
                if np.linalg.norm(rhs - hess[: k + 2, : k + 1] @ y) < early_target:
                    k += 1
                    break
        else:
            k = m
        nonlocal krylov_size
        krylov_size = k
        rhs = np.zeros(k + 1)
        rhs[0] = beta
        y = np.linalg.lstsq(hess[: k + 1, :k], rhs, rcond=None)[0]
        return (basis[:k].T @ y) * inv_weight

    sweeps = 1  # the residual above
    krylov_size = 0  # gathers the last GMRES cycle took
    bound = bound_of(residual)
    history.append((shots, bound))
    stop_reason, converged = "", False
    while True:
        if rule.power_threshold is not None:
            if bound < rule.power_threshold:
                stop_reason, converged = f"converged: residual {bound:.2e} below threshold {rule.power_threshold:.2e}", True
                break
        elif display_converged(x, residual):
            stop_reason, converged = "converged: remaining light changes no texel by half an 8-bit display step", True
            break
        if bound <= 0.0:
            stop_reason, converged = "converged: no residual left", True
            break
        if not np.isfinite(bound):
            stop_reason = "stopped: the residual is not finite"
            break
        if rule.max_shots is not None and shots + sweeps * n >= rule.max_shots:
            stop_reason = f"stopped by the shot cap ({rule.max_shots}, a sweep counting as {n} shots) at residual {bound:.2e}"
            break
        now = time.perf_counter()
        if rule.time_limit is not None and now - started >= rule.time_limit:
            stop_reason = f"stopped by the time limit ({rule.time_limit:g} s) at residual {bound:.2e}"
            break
        if should_cancel is not None and should_cancel():
            raise BakeCancelled("bake cancelled")
        if progress is not None:
            progress(shots + sweeps * n, bound)
        before = norm1(residual)
        for c in range(channels):
            dx = gmres_cycle(c, residual[:, c])
            trial = x[:, c] + dx
            r_trial = emission[:, c] + reflectance[:, c] * gather(trial) - trial
            sweeps += krylov_size + 1
            if (trial >= 0).all() and (area * np.abs(r_trial)).sum() <= before[c]:
                x[:, c], residual[:, c] = trial, r_trial
            # Jacobi sweep: B <- B + r = E + M B, so r <- M r.
            x[:, c] = x[:, c] + residual[:, c]
            residual[:, c] = emission[:, c] + reflectance[:, c] * gather(x[:, c]) - x[:, c]
            sweeps += 1
        bound = bound_of(residual)
        history.append((shots + sweeps * n, bound))
    stop_reason = f"{stop_reason} (accelerated: GMRES on the cached factors after {shots} shots, {sweeps} sweeps)"
    return x, residual, sweeps, stop_reason, converged, bound
