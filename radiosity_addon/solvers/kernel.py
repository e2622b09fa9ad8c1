"""The form factors between elements: `ShotKernel` evaluates a pair's two factors at once, by
distance (the footprint integrals near, Gauss points over both footprints in the mid field, the
point-disc kernel far), with visibility, and gives each shooter's receivers and factors, cached.

What it integrates over comes from footprints.py; the whole factor operator (the dense matrix, the
hierarchy's links) is assembled from its pairs by assembly.py.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..elements.sampling import ElementSet
from ..transport.form_factors import MID_FIELD_RADII, NEAR_FIELD_RADII, point_disc, point_polygon_relative
from ..transport.visibility import Visibility
from .footprints import Footprints

# Memory for remembering each shooter's receivers and form factors, visibility included, so an element
# that shoots again (on average several times to converge) casts no ray and evaluates no kernel.
GATHER_CACHE_BYTES = 1 << 30
# Memory for the dense factor matrix (float32, 4 N^2 bytes): 2 GiB holds 23,170 elements.
FACTOR_MATRIX_BYTES = 2 << 30
# Largest error of B in a closed scene that the far-field kernel's bias may cause (see ShotKernel.prepare).
KERNEL_TOLERANCE = 0.01
# Kernel evaluations per numpy call of the near and mid-field quadratures (bounds their temporaries).
EVALUATIONS_PER_CALL = 1 << 15


@dataclass
class MeasuredFactors:
    """Rows of the factor operator measured by rays: for each receiver in `receivers` (sorted), the
    entries (rows[k], cols[k]) = F(rows[k] <- cols[k]) = factors[k]. They replace those receivers'
    analytic factors (`ShotKernel.measured`); each row sums to the share of its rays that
    landed on an element, at most 1."""

    receivers: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    factors: np.ndarray
    count: int  # elements
    replaced: np.ndarray = field(init=False)  # (N,) whether each element's factors are these
    _by_column: np.ndarray = field(init=False)  # the entries in the order of their columns
    _column_starts: np.ndarray = field(init=False)  # (N + 1,) where each column's run starts in that order

    def __post_init__(self) -> None:
        self.replaced = np.zeros(self.count, dtype=bool)
        self.replaced[self.receivers] = True
        self._by_column = np.argsort(self.cols, kind="stable")
        self._column_starts = np.searchsorted(self.cols[self._by_column], np.arange(self.count + 1))

    def column(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers and factors F(j <- shooter) of one shooter's column."""
        at = self._by_column[self._column_starts[shooter]:self._column_starts[shooter + 1]]
        return self.rows[at], self.factors[at]


@dataclass
class ShotKernel:
    """Form factors between elements, over their footprints (`Footprints`), and the gather cache.

    Every factor comes from `pair_factors`, which evaluates a pair once for both directions: near
    and mid-field factors are footprint-to-footprint integrals, so one gives the other direction by
    reciprocity (A_i F_ij = A_j F_ji), the far kernel is cheap either way, and visibility is
    symmetric, so one ray serves both. The solver uses it lazily per shooter (`shot`) or assembles
    the whole matrix at once (`assembly.factor_matrix`), which halves the rays and the exact kernels.
    """

    elements: ElementSet
    visibility: Visibility | None
    cache_bytes: int = GATHER_CACHE_BYTES
    matrix_bytes: int = FACTOR_MATRIX_BYTES
    workers: int = 0  # threads for the matrix assembly; 0: one per CPU
    patch_ids: np.ndarray | None = None  # (N,) each element's patch in the numbering of Visibility's triangle_patch
    should_cancel: Callable[[], bool] | None = None  # polled while footprints are probed
    # (N,) which elements' footprints are the surface itself (texels), so may be probed for parts inside
    # closed objects; None: all. Merged elements' square footprints only stand in for their area.
    probed: np.ndarray | None = None
    # Pairs within this many radii get footprint-integrated factors, not the point-disc kernel
    # (MID_FIELD_RADII unless widened by `prepare` for a highly reflective scene); None: not chosen yet.
    mid_field_radii: float | None = None
    # Rows measured by rays that replace some receivers' factors (the stand-ins', lightmaps/stand_ins.py);
    # set before any factor is used.
    measured: MeasuredFactors | None = None
    footprints: Footprints = field(init=False)
    _cache: dict = field(init=False, default_factory=dict)
    _cached_bytes: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.footprints = Footprints(self.elements, self.visibility, self.patch_ids, self.should_cancel, self.probed)
        self.elements = self.footprints.elements  # moved and shrunk to their footprints' open parts

    @property
    def footprint_area(self) -> np.ndarray:
        """(N,) each element's open footprint area."""
        return self.footprints.area

    @property
    def open_share(self) -> np.ndarray:
        """(N,) the share of each element's footprint outside closed objects."""
        return self.footprints.open_share

    def area_points(self) -> tuple[np.ndarray, np.ndarray]:
        """`Footprints.area_points`: points and weights averaging over each element's open footprint."""
        return self.footprints.area_points()

    def shot(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers and float32 form factors of a shot, from the cache when this element shot before.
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
        """Choose the mid-field radius for a scene whose largest reflectance is rho_max, unless it
        was set or factors were already computed. The point-disc kernel's bias at R radii is
        A / (pi d^2) = 1 / R^2 of each factor, which a furnace amplifies to an error of about
        rho / (1 - rho) / R^2 in B: R is chosen so that is at most KERNEL_TOLERANCE."""
        if self.mid_field_radii is not None or self._cache:
            return
        radii = MID_FIELD_RADII
        if 0.0 < rho_max < 1.0:
            radii = max(radii, float(np.sqrt(rho_max / ((1.0 - rho_max) * KERNEL_TOLERANCE))))
        self.mid_field_radii = radii

    def matrix_fits(self) -> bool:
        """Whether the dense factor matrix (float32) fits in `matrix_bytes`."""
        return 4.0 * len(self.elements) ** 2 <= self.matrix_bytes

    def within(self, i: np.ndarray, j: np.ndarray, distance2: np.ndarray, radii: float) -> np.ndarray:
        """Which pairs lie closer than `radii` radii of their larger footprint (the unit of the near
        and mid-field bands)."""
        fp = self.footprint_area
        return distance2 < radii**2 * np.maximum(fp[i], fp[j]) / np.pi

    def _footprint_factor(self, small: np.ndarray, big: np.ndarray, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """F(small -> big) between footprints: Lambert's exact factor from quadrature points of each
        `small` footprint to the `big` footprint polygon (clipped to the point's tangent plane),
        averaged; points behind the big footprint's plane see none of it."""
        v = self.elements
        out = np.empty(len(small))
        count = points.shape[1]
        corners = int(self.footprints.corner_count[big].max()) if len(big) else 3
        step = max(1, EVALUATIONS_PER_CALL // count)
        for s in range(0, len(small), step):
            a, b = small[s : s + step], big[s : s + step]
            pts = points[a]  # (m, P, 3)
            m = len(a)
            rel = v.footprint[b, None, :corners, :] - pts[:, :, None, :]  # (m, P, K, 3)
            normals = np.broadcast_to(v.normal[a][:, None, :], (m, count, 3)).reshape(-1, 3)
            exact = point_polygon_relative(rel.reshape(m * count, corners, 3), normals).reshape(m, count)
            ahead = np.einsum("mpd,md->mp", pts - v.position[b][:, None, :], v.normal[b]) > 0
            out[s : s + step] = np.einsum("mp,mp->m", exact * ahead, weights[a])
        return out

    def _gauss_coupling(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Mean over both footprints of the point-to-point kernel cos_a cos_b / (pi d^2), by
        MID_ORDER^2 Gauss points on each: A_a F(a -> b) = A_b F(b -> a) = fp_a fp_b x this."""
        out = np.empty(len(a))
        points, weights = self.footprints.mid_points, self.footprints.mid_weights
        count = points.shape[1]
        step = max(1, EVALUATIONS_PER_CALL // (count * count))
        v = self.elements
        for s in range(0, len(a), step):
            x, y = a[s : s + step], b[s : s + step]
            diff = points[y][:, None, :, :] - points[x][:, :, None, :]  # (m, P, P, 3)
            d2 = np.einsum("mpqd,mpqd->mpq", diff, diff)
            cos_a = np.clip(np.einsum("mpqd,md->mpq", diff, v.normal[x]), 0.0, None)
            cos_b = np.clip(-np.einsum("mpqd,md->mpq", diff, v.normal[y]), 0.0, None)
            kernel = cos_a * cos_b / (np.pi * d2 * d2)
            out[s : s + step] = np.einsum("mpq,mp,mq->m", kernel, weights[x], weights[y])
        return out

    def pair_factors(self, i: np.ndarray, j: np.ndarray, backward: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Form factors F(j <- i) and F(i <- j) of element pairs (i[p], j[p]), visibility included.

        A direction counts only if the receiver's centre lies in front of the shooter's plane.
        Pairs closer than NEAR_FIELD_RADII radii of the larger footprint get the exact
        footprint-to-footprint factor by NEAR_ORDER^2 Gauss points over the smaller footprint, pairs
        within `mid_field_radii` the point-to-point kernel over both footprints (`_gauss_coupling`),
        the rest the point-disc kernel.
        backward=False skips the second direction (zeros), and its rays.
        """
        v = self.elements
        forward = np.zeros(len(i))
        reverse = np.zeros(len(i))
        offset = v.position[j] - v.position[i]
        along_i = np.einsum("nd,nd->n", offset, v.normal[i])
        along_j = -np.einsum("nd,nd->n", offset, v.normal[j])
        keep = np.flatnonzero((along_i > 0.0) | ((along_j > 0.0) & backward))
        if len(keep):
            forward[keep], reverse[keep] = self.facing_factors(i[keep], j[keep], offset[keep], along_i[keep], along_j[keep], backward)
        return forward, reverse

    def facing_factors(self, i: np.ndarray, j: np.ndarray, offset: np.ndarray, along_i: np.ndarray, along_j: np.ndarray,
                       backward: bool) -> tuple[np.ndarray, np.ndarray]:
        """`pair_factors` of pairs where at least one centre is in front of the other's plane, given
        offset = position[j] - position[i] and each centre's height over the other's plane."""
        v = self.elements
        forward_ok = along_i > 0.0
        backward_ok = (along_j > 0.0) & backward
        distance2 = np.einsum("nd,nd->n", offset, offset)
        distance = np.sqrt(distance2)
        cos_i = along_i / distance
        cos_j = along_j / distance
        fwd = point_disc(v.area[i], cos_i, cos_j, distance2)
        bwd = point_disc(v.area[j], cos_j, cos_i, distance2) if backward else np.zeros(len(i))
        fp = self.footprint_area
        if self.mid_field_radii is None:
            self.mid_field_radii = MID_FIELD_RADII
        near = self.within(i, j, distance2, NEAR_FIELD_RADII)
        mid = ~near & self.within(i, j, distance2, self.mid_field_radii)
        p = np.flatnonzero(mid)
        if len(p):
            coupling = self._gauss_coupling(i[p], j[p])
            fwd[p] = v.area[i[p]] * coupling
            if backward:
                bwd[p] = v.area[j[p]] * coupling
        p = np.flatnonzero(near)
        if len(p):
            a, b = i[p], j[p]
            tie = np.abs(fp[b] - fp[a]) <= 1e-9 * np.maximum(fp[a], fp[b])
            small_is_b = np.where(tie, self.footprints.rank[b] < self.footprints.rank[a], fp[b] < fp[a])
            small = np.where(small_is_b, b, a)
            big = np.where(small_is_b, a, b)
            to_big = self._footprint_factor(small, big, self.footprints.near_points, self.footprints.near_weights)  # F(small -> big)
            to_small = to_big * np.where(fp[big] > 0, fp[small] / np.where(fp[big] > 0, fp[big], 1.0), 0.0)
            fwd[p] = np.where(small_is_b, to_big, to_small) * self.footprints.shooting_scale[a]  # F(b -> a) scaled
            if backward:
                bwd[p] = np.where(small_is_b, to_small, to_big) * self.footprints.shooting_scale[b]
        fwd *= forward_ok
        bwd *= backward_ok
        if self.visibility is not None:
            lit = np.flatnonzero((fwd > 0.0) | (bwd > 0.0))
            if len(lit):
                a, b = i[lit], j[lit]
                first = self.footprints.rank[a] < self.footprints.rank[b]
                a, b = np.where(first, a, b), np.where(first, b, a)
                hidden = lit[~self.visibility.visible_lifted(self.footprints.ray_ends[a], self.footprints.ray_ends[b])]
                fwd[hidden] = 0.0
                bwd[hidden] = 0.0
        return fwd, bwd

    def gather_factors(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers of one shot and their form factors F(j <- shooter) (`pair_factors`, or the
        `measured` ones for the receivers they hold), scaled down if together they would deliver
        more power than the shooter sends (sum_j A_j F_j <= A_i)."""
        v = self.elements
        front = np.flatnonzero((v.position - v.position[shooter]) @ v.normal[shooter] > 0.0)
        factor, _ = self.pair_factors(np.full(len(front), shooter), front, backward=False)
        lit = factor > 0.0
        receivers = front[lit]
        factor = factor[lit]
        if self.measured is not None:
            kept = ~self.measured.replaced[receivers]
            rows, measured = self.measured.column(shooter)
            receivers = np.concatenate([receivers[kept], rows])
            factor = np.concatenate([factor[kept], measured])
            by = np.argsort(receivers, kind="stable")
            receivers, factor = receivers[by], factor[by]
        delivered = float(v.area[receivers] @ factor)
        if delivered > v.area[shooter]:
            factor = factor * (v.area[shooter] / delivered)
        return receivers, factor
