"""The radiosity solve over elements: B = E + diag(rho) F B, F the form factors between elements.

Three ways to one answer. Up to DENSE_UP_TO elements, while it fits in memory, the dense factor matrix
is assembled once (every pair evaluated and traced once for both directions) and the system solved
by GMRES on it. Beyond, F is the node links of hierarchy.py (the far field between
nodes of a tree over the elements) and GMRES runs on them. Where only emitters shoot or shots are capped, progressive
shooting (Southwell iteration): each step the element with the most unshot power (unshot
radiosity x area) shoots it to every element in front of it, dB_j = rho_j * B_unshot_i * F(j <- i), then
its unshot radiosity is zeroed. All state is float64. The residual reported is an honest bound on
what is still missing: unshot power U can add at most U rho_max / (1 - rho_max) to the scene's
radiosity power (for the matrix solve, the same bound on its residual, `_accelerate`).
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..elements.sampling import ElementSet
from ..geometry import polygon_area_3d
from ..settings import BakeCancelled
from ..transport.form_factors import (
    MID_FIELD_RADII,
    MID_ORDER,
    NEAR_FIELD_RADII,
    NEAR_ORDER,
    footprint_quadrature,
    point_disc,
    point_polygon_relative,
)
from ..transport.hierarchy import LinkFactors, build_tree, node_links, node_table, receiver_subtrees
from ..transport.visibility import Visibility

# sRGB's slope at black is 12.92, so half an 8-bit display step is at most this much linear radiance
# relative to the value that displays as white.
HALF_DISPLAY_STEP = 0.5 / 255.0 / 12.92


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

    def timed_out(self, residual: float) -> str:
        return f"stopped by the time limit ({self.time_limit:g} s) at residual {residual:.2e}"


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
    sweeps: int = 0  # gathers over all elements (matrix-vector products) in a gathering solve
    links: int = 0  # node and pair links of the hierarchical solve
    method: str = "southwell"  # "southwell", "accelerated" (dense matrix) or "hierarchical" (node links)
    # The factor operator the solve used, x (N, C) -> F x: what each element gathers from values x over
    # the others (the irradiance F B from radiosity B). None when nothing shot.
    product: Callable[[np.ndarray], np.ndarray] | None = None


# Memory for remembering each shooter's receivers and form factors, visibility included, so an element
# that shoots again (on average several times to converge) casts no ray and evaluates no kernel.
GATHER_CACHE_BYTES = 1 << 30
# Largest element count for which "auto" assembles the dense matrix rather than the node links. On
# the Cornell box (bench/engine_bench.py) the dense bake took 0.53x the hierarchical one's time at
# 9.4k elements and 1.08x at 18.3k: they cross near 17k.
DENSE_UP_TO = 16000
# Memory for the dense factor matrix (float32, 4 N^2 bytes): 2 GiB holds 23,170 elements.
FACTOR_MATRIX_BYTES = 2 << 30
# Matrix entries widened to float64 at a time by a gather (32 MB of temporaries).
GATHER_BLOCK = 1 << 22
# Largest error of B in a closed scene that the far-field kernel's bias may cause (see ShotKernel.prepare).
KERNEL_TOLERANCE = 0.01
# element pairs per block of the matrix assembly: big enough that numpy and Embree calls are long
# (their per-call set-up is then small), small enough that a block takes well under the half second
# a cancel may wait, and that its temporaries stay near 100 MB.
PAIRS_PER_BLOCK = 1 << 17
# Footprint points probed per call of Visibility.enclosed (5 rays each; about 0.1 s, so a cancel
# waits no longer than that).
PROBES_PER_CALL = 1 << 15
# Most receivers per block of the tree walk (one subtree; about 0.1 s of work at 10k elements,
# so a cancel waits little): receiver nodes hold at most this many elements.
RECEIVERS_PER_BLOCK = 256
# Kernel evaluations per numpy call of the near and mid-field quadratures (bounds their temporaries).
EVALUATIONS_PER_CALL = 1 << 15


@dataclass
class ShotKernel:
    """Form factors between elements, precomputed footprint data, the gather cache and the dense matrix.

    Every factor comes from `pair_factors`, which evaluates a pair once for both directions: near
    and mid-field factors are footprint-to-footprint integrals, so one gives the other direction by
    reciprocity (A_i F_ij = A_j F_ji), the far kernel is cheap either way, and visibility is
    symmetric, so one ray serves both. The solver uses it lazily per shooter (`shot`) or assembles
    the whole matrix at once (`factor_matrix`), which halves the rays and the exact kernels.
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
    footprint_area: np.ndarray = field(init=False)
    _cache: dict = field(init=False, default_factory=dict)
    _cached_bytes: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.footprint_area = polygon_area_3d(self.elements.footprint)
        fp = self.footprint_area
        # An element's area is its share of the shooting (smaller on coincident layers,
        # sampling.share_coincident), its footprint its size: factors from a footprint scale by this.
        self._shooting_scale = np.where(fp > 0, self.elements.area / np.where(fp > 0, fp, 1.0), 1.0)
        self._near_points, self._near_weights = footprint_quadrature(self.elements.footprint, NEAR_ORDER)
        self._mid_points, self._mid_weights = footprint_quadrature(self.elements.footprint, MID_ORDER)
        self.open_share = np.ones(len(fp))
        if self.visibility is not None:
            self._leave_out_enclosed_parts()
        # Live corners of each footprint (the rest repeat corner 0): Lambert's sum skips the padding.
        footprint = self.elements.footprint
        padding = np.all(footprint == footprint[:, :1], axis=2)
        padding[:, :3] = False
        live = ~padding
        self._corner_count = np.where(live.all(axis=1), footprint.shape[1], np.argmax(~live, axis=1))
        # A pair is evaluated the same way whichever of its elements comes first in the arrays, so the
        # answer depends neither on their order nor on the scene's scale or position: the visibility
        # ray starts at the element of lower rank (by position), and footprints of equal area (to
        # rounding) are integrated over that one.
        p = self.elements.position
        self._ray_ends = self.visibility.lift(p, self.elements.normal) if self.visibility is not None else None
        self._rank = np.empty(len(fp), dtype=np.int64)
        self._rank[np.lexsort((p[:, 2], p[:, 1], p[:, 0]))] = np.arange(len(fp))

    def _leave_out_enclosed_parts(self) -> None:
        """Footprints partly inside a closed object (a floor texel half under a block) keep only
        their open part: quadrature points inside (`Visibility.enclosed`) get no weight, the open
        share (by the near quadrature) scales the element's area and footprint area, and the element moves to
        the open part's centroid, off the contact line. B is then the open part's radiosity; a texel
        holds the mean over its area, open_share x B (the buried part is black), as Cycles bakes it.
        Footprints wholly inside keep their position and get no area: they shoot nothing."""
        v = self.elements
        near_in = self._inside(self._near_points)
        if self.probed is not None:
            near_in &= self.probed[:, None]
        if not near_in.any():
            return
        mid_in = self._inside(self._mid_points)
        if self.probed is not None:
            mid_in &= self.probed[:, None]
        open_near = np.where(near_in, 0.0, self._near_weights)
        share = np.where(near_in.any(axis=1), open_near.sum(axis=1), 1.0)
        touched = np.flatnonzero(near_in.any(axis=1))
        partial = touched[share[touched] > 0.0]
        position = v.position.copy()
        position[partial] = np.einsum("np,npd->nd", open_near[partial], self._near_points[partial]) / share[partial, None]
        self._near_weights = _renormalised(open_near, touched)
        self._mid_weights = _renormalised(np.where(mid_in, 0.0, self._mid_weights), touched)
        fields = {name: getattr(v, name) for name in ElementSet.__dataclass_fields__}
        fields.update(position=position, area=v.area * share)
        self.elements = ElementSet(**fields)
        self.footprint_area = self.footprint_area * share
        self.open_share = share

    def area_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, P, 3) points and (N, P) weights averaging a function over each element's open footprint
        (the mid-field Gauss points); an element whose footprint only stands in for its area (a merged
        element) gets its own position, weight 1."""
        points, weights = self._mid_points.copy(), self._mid_weights.copy()
        if self.probed is not None:
            stand_in = ~self.probed
            points[stand_in] = self.elements.position[stand_in, None, :]
            weights[stand_in] = 0.0
            weights[stand_in, 0] = 1.0
        return points, weights

    def _inside(self, points: np.ndarray) -> np.ndarray:
        """(N, P) which quadrature points of each footprint lie inside a closed object, probed in
        chunks of PROBES_PER_CALL points with a cancel check between them."""
        count = points.shape[1]
        rows = np.arange(len(self.elements)) if self.probed is None else np.flatnonzero(self.probed)
        flat = points[rows].reshape(-1, 3)
        normals = np.repeat(self.elements.normal[rows], count, axis=0)
        patches = None if self.patch_ids is None else np.repeat(self.patch_ids[rows], count)
        inside = np.empty(len(flat), dtype=bool)
        for s in range(0, len(flat), PROBES_PER_CALL):
            if self.should_cancel is not None and self.should_cancel():
                raise BakeCancelled("bake cancelled")
            part = slice(s, s + PROBES_PER_CALL)
            inside[part] = self.visibility.enclosed(flat[part], normals[part], None if patches is None else patches[part])
        result = np.zeros((len(self.elements), count), dtype=bool)
        result[rows] = inside.reshape(len(rows), count)
        return result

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

    def _within(self, i: np.ndarray, j: np.ndarray, distance2: np.ndarray, radii: float) -> np.ndarray:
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
        corners = int(self._corner_count[big].max()) if len(big) else 3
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
        points, weights = self._mid_points, self._mid_weights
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
            forward[keep], reverse[keep] = self._facing_factors(i[keep], j[keep], offset[keep], along_i[keep], along_j[keep], backward)
        return forward, reverse

    def _facing_factors(self, i: np.ndarray, j: np.ndarray, offset: np.ndarray, along_i: np.ndarray, along_j: np.ndarray,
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
        near = self._within(i, j, distance2, NEAR_FIELD_RADII)
        mid = ~near & self._within(i, j, distance2, self.mid_field_radii)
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
            small_is_b = np.where(tie, self._rank[b] < self._rank[a], fp[b] < fp[a])
            small = np.where(small_is_b, b, a)
            big = np.where(small_is_b, a, b)
            to_big = self._footprint_factor(small, big, self._near_points, self._near_weights)  # F(small -> big)
            to_small = to_big * np.where(fp[big] > 0, fp[small] / np.where(fp[big] > 0, fp[big], 1.0), 0.0)
            fwd[p] = np.where(small_is_b, to_big, to_small) * self._shooting_scale[a]  # F(b -> a) scaled
            if backward:
                bwd[p] = np.where(small_is_b, to_small, to_big) * self._shooting_scale[b]
        fwd *= forward_ok
        bwd *= backward_ok
        if self.visibility is not None:
            lit = np.flatnonzero((fwd > 0.0) | (bwd > 0.0))
            if len(lit):
                a, b = i[lit], j[lit]
                first = self._rank[a] < self._rank[b]
                a, b = np.where(first, a, b), np.where(first, b, a)
                hidden = lit[~self.visibility.visible_lifted(self._ray_ends[a], self._ray_ends[b])]
                fwd[hidden] = 0.0
                bwd[hidden] = 0.0
        return fwd, bwd

    def gather_factors(self, shooter: int) -> tuple[np.ndarray, np.ndarray]:
        """Receivers of one shot and their form factors F(j <- shooter) (`pair_factors`), scaled
        down if together they would deliver more power than the shooter sends (sum_j A_j F_j <= A_i)."""
        v = self.elements
        front = np.flatnonzero((v.position - v.position[shooter]) @ v.normal[shooter] > 0.0)
        factor, _ = self.pair_factors(np.full(len(front), shooter), front, backward=False)
        lit = factor > 0.0
        receivers = front[lit]
        factor = factor[lit]
        delivered = float(v.area[receivers] @ factor)
        if delivered > v.area[shooter]:
            factor = factor * (v.area[shooter] / delivered)
        return receivers, factor

    def factor_matrix(self, progress: Callable[[float], None] | None = None,
                      should_cancel: Callable[[], bool] | None = None) -> np.ndarray:
        """Dense (N, N) float32 matrix F[j, i] = F(j <- i), each column scaled as in `gather_factors`
        (factors are computed in float64 and stored in float32, as the gather cache does; products
        with it accumulate in float64, `gather`).

        Unordered pairs i < j are evaluated once (`_facing_factors`) in blocks of rows holding about
        PAIRS_PER_BLOCK pairs, in `workers` threads (`run_blocks`); blocks write disjoint cells.
        """
        n = len(self.elements)
        matrix = np.zeros((n, n), dtype=np.float32)
        later = n - 1 - np.arange(n)  # pairs (i, j > i) per row
        bounds = np.searchsorted(np.cumsum(later), np.arange(PAIRS_PER_BLOCK, int(later.sum()), PAIRS_PER_BLOCK))
        edges = np.unique(np.concatenate([[0], bounds + 1, [n]]))
        v = self.elements

        def assemble(a: int, b: int) -> None:
            """Pairs (i, j), a <= i < b, j > i: the facing test on the dense block of rows [a, b)
            against columns [a + 1, n) by broadcasting, the rest on the facing pairs only."""
            if a + 1 >= n:
                return
            offset = v.position[None, a + 1 :] - v.position[a:b, None]  # (B, M, 3)
            along_i = np.einsum("bmd,bd->bm", offset, v.normal[a:b])
            along_j = -np.einsum("bmd,md->bm", offset, v.normal[a + 1 :])
            upper = np.arange(a + 1, n)[None, :] > np.arange(a, b)[:, None]
            index = np.flatnonzero(upper & ((along_i > 0.0) | (along_j > 0.0)))
            width = n - a - 1
            i = a + index // width
            j = a + 1 + index % width
            fwd, bwd = self._facing_factors(i, j, offset.reshape(-1, 3)[index], along_i.ravel()[index],
                                            along_j.ravel()[index], True)
            matrix[j, i] = fwd
            matrix[i, j] = bwd

        run_blocks([lambda a=int(a), b=int(b): assemble(a, b) for a, b in zip(edges[:-1], edges[1:])],
                   self.workers, progress, should_cancel)
        area = self.elements.area
        delivered = gather(matrix, area, transpose=True)
        over = np.flatnonzero(delivered > area)
        matrix[:, over] *= (area[over] / delivered[over]).astype(np.float32)
        return matrix


    def hierarchy_factors(self, progress: Callable[[float], None] | None = None,
                        should_cancel: Callable[[], bool] | None = None, source: np.ndarray | None = None) -> LinkFactors:
        """The factor operator through the element tree (hierarchy.py): the walk of node pairs from
        each subtree of at most RECEIVERS_PER_BLOCK elements (one neighbourhood) against the root, in
        `workers` threads (`run_blocks`). Pairs the walk leaves to single evaluation go through
        `pair_factors`: near and mid-field pairs reach single evaluation from both of their elements'
        walks (no node is linked within a member's mid field, and both walks drop the same
        pairs), so the walk of the lower index evaluates them once for both directions; farther
        pairs are evaluated one way. `source` marks the emitters (in nodes of their own)."""
        v = self.elements
        if self.mid_field_radii is None:
            self.mid_field_radii = MID_FIELD_RADII
        fp = self.footprint_area
        reach = np.sqrt(fp / np.pi)
        tree = build_tree(v.position, v.normal, v.area, reach, source, self._rank)
        visible = self.visibility.visible_lifted if self.visibility is not None else None
        table = node_table(tree)
        parts: dict[int, tuple[np.ndarray, ...]] = {}  # by block, so the link order is fixed

        def assemble(block: int, receivers: np.ndarray) -> None:
            link_r, link_n, link_f, link_g, pair_r, pair_s = node_links(
                tree, receivers, self.mid_field_radii, self._ray_ends, visible, table, should_cancel)
            offset = v.position[pair_s] - v.position[pair_r]
            close = self._within(pair_r, pair_s, np.einsum("nd,nd->n", offset, offset), self.mid_field_radii)
            own = np.flatnonzero(close & (pair_r < pair_s))
            far = np.flatnonzero(~close)
            to_s, to_r = self.pair_factors(pair_r[own], pair_s[own])  # F(s <- r), F(r <- s)
            far_f, _ = self.pair_factors(pair_s[far], pair_r[far], backward=False)  # F(r <- s)
            receiver = np.concatenate([pair_r[own], pair_s[own], pair_r[far]])
            shooter = np.concatenate([pair_s[own], pair_r[own], pair_s[far]])
            factor = np.concatenate([to_r, to_s, far_f])
            lit = factor > 0.0
            parts[block] = (link_r.astype(np.int32), link_n.astype(np.int32), link_f.astype(np.float32), link_g.astype(np.float32),
                            receiver[lit].astype(np.int32), shooter[lit].astype(np.int32), factor[lit].astype(np.float32))

        blocks = [np.array([node]) for node in receiver_subtrees(tree, RECEIVERS_PER_BLOCK)]
        run_blocks([lambda b=b, r=r: assemble(b, r) for b, r in enumerate(blocks)], self.workers, progress, should_cancel)
        return LinkFactors(tree, v.area, v.position, *(np.concatenate([parts[b][k] for b in range(len(blocks))]) for k in range(7)),
                              workers=self.workers, should_cancel=should_cancel)


def run_blocks(tasks: list[Callable[[], None]], workers: int, progress: Callable[[float], None] | None,
               should_cancel: Callable[[], bool] | None) -> None:
    """Run tasks in `workers` threads (0: one per CPU, at most 8; numpy and Embree release the GIL).
    The calling thread waits, reports the share done and polls should_cancel every 0.1 s; a cancel
    lets the workers finish their current task, skips the rest and raises BakeCancelled."""
    import threading
    from concurrent.futures import ThreadPoolExecutor, wait

    stop = threading.Event()

    def guarded(task: Callable[[], None]) -> None:
        if not stop.is_set():
            task()

    with ThreadPoolExecutor(max_workers=workers or min(os.cpu_count() or 1, 8)) as pool:
        pending = {pool.submit(guarded, task) for task in tasks}
        total = max(len(pending), 1)
        try:
            while pending:
                finished, pending = wait(pending, timeout=0.1)
                for future in finished:
                    future.result()  # a worker's error surfaces here
                if should_cancel is not None and should_cancel():
                    raise BakeCancelled("bake cancelled")
                if progress is not None:
                    progress(1.0 - len(pending) / total)
        finally:
            stop.set()


def _renormalised(weights: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Quadrature weights whose given rows are scaled to sum to 1 again (all-zero rows stay zero)."""
    out = weights.copy()
    total = out[rows].sum(axis=1, keepdims=True)
    out[rows] = np.where(total > 0, out[rows] / np.where(total > 0, total, 1.0), 0.0)
    return out


def gather(matrix: np.ndarray, x: np.ndarray, transpose: bool = False) -> np.ndarray:
    """matrix @ x (or matrix.T @ x) for a float32 matrix, accumulated in float64: rows are widened
    a block at a time, so the temporaries stay at GATHER_BLOCK entries."""
    x = np.asarray(x, dtype=np.float64)
    rows = max(1, GATHER_BLOCK // max(matrix.shape[1], 1))
    if transpose:
        out = np.zeros((matrix.shape[1],) + x.shape[1:])
        for s in range(0, matrix.shape[0], rows):
            out += matrix[s : s + rows].astype(np.float64).T @ x[s : s + rows]
        return out
    out = np.empty((matrix.shape[0],) + x.shape[1:])
    for s in range(0, matrix.shape[0], rows):
        out[s : s + rows] = matrix[s : s + rows].astype(np.float64) @ x
    return out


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
    "accelerated" assembles the dense factor matrix (`ShotKernel.factor_matrix`, each pair once)
    and solves on it by GMRES (`_accelerate`); "hierarchical" solves the same way on the node
    links (`ShotKernel.hierarchy_factors`, measured N^1.25-1.5 in time); "auto" chooses (`_iterative_method`).
    assembly_progress(share done) is called while the matrix or the links are assembled.
    on_iterate(B, F B) is called with each improved radiosity of a gathering solve (after each of
    its first bounces, then after each GMRES cycle). If the rule's deadline passes while the
    factors are assembled, the result is the source light alone (no bounce), said so in its reason.
    """
    if method not in ("auto", "southwell", "accelerated", "hierarchical"):
        raise ValueError(f"unknown solve method {method!r}")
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

    def residual_now() -> float:
        return float(power.sum()) * amplification / emitted if emitted > 0 else 0.0

    history = [(0, residual_now())]
    iterative = interreflection and 0.0 < rho_max < 1.0
    if method == "accelerated" and not (iterative and kernel.matrix_fits()):
        raise ValueError("the accelerated solve needs interreflection, 0 < rho < 1 and a factor matrix that fits in memory")
    if method == "hierarchical" and not iterative:
        raise ValueError("the hierarchical solve needs interreflection and 0 < rho < 1")
    if method == "auto":
        method = _iterative_method(kernel, rule, iterative)
    if method in ("accelerated", "hierarchical"):
        link_count = 0
        stop = (lambda: should_cancel() or rule.out_of_time()) if should_cancel is not None else rule.out_of_time
        try:
            if method == "accelerated":
                matrix = kernel.factor_matrix(assembly_progress, stop)
                product, described = (lambda x: gather(matrix, x)), "GMRES on the dense factor matrix"
            else:
                links = kernel.hierarchy_factors(assembly_progress, stop, source=emission.max(axis=1) > 0)
                product, described, link_count = links.product, f"GMRES on {links.links:,} node and pair links", links.links
        except BakeCancelled:
            if not rule.out_of_time() or (should_cancel is not None and should_cancel()):
                raise
            return SolveResult(radiosity=source.copy(), unshot=source.copy(), shots=0,
                               rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
                               residual=residual_now(), unshot_fraction=float(power.sum()) / emitted if emitted > 0 else 0.0,
                               stop_reason=f"stopped by the time limit ({rule.time_limit:g} s) while the form factors were computed, "
                                           "before the first bounce", converged=False, history=history, method=method)
        x, residual_vector, sweeps, stop_reason, converged, bound = _accelerate(
            product, described, reflectance, source, rule, emitted, rho_max, area, is_reflector, started, history,
            progress, should_cancel, on_iterate)
        return SolveResult(
            radiosity=x,
            unshot=residual_vector,
            shots=0,
            rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
            residual=bound,
            unshot_fraction=float((area[:, None] * np.abs(residual_vector)).sum()) / emitted if emitted > 0 else 0.0,
            stop_reason=stop_reason,
            converged=converged,
            history=history,
            sweeps=sweeps,
            method=method,
            links=link_count,
            product=product,
        )

    def display_converged() -> bool:
        peak = float(radiosity[is_reflector].max()) if is_reflector.any() else 0.0
        return peak > 0 and float(unshot.max()) * amplification < HALF_DISPLAY_STEP * peak

    def shoot() -> tuple[str, bool, int]:
        """Southwell shooting until the rule stops it; returns (reason, converged, shots)."""
        shots = 0
        last_report = started
        while True:
            residual = residual_now()
            if residual <= 0.0 or not np.isfinite(power).all() or not len(power) or power.max() <= 0.0:
                return "converged: no unshot power left", True, shots
            if rule.power_threshold is not None:
                if residual < rule.power_threshold:
                    return f"converged: residual {residual:.2e} below threshold {rule.power_threshold:.2e}", True, shots
            elif shots % 16 == 0 and display_converged():
                return "converged: remaining light changes no texel by half an 8-bit display step", True, shots
            if rule.max_shots is not None and shots >= rule.max_shots:
                return f"stopped by the shot cap ({rule.max_shots}) at residual {residual:.2e}", False, shots
            now = time.perf_counter()
            if rule.out_of_time():
                return rule.timed_out(residual), False, shots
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

    stop_reason, converged, shots = shoot()
    history.append((shots, residual_now()))

    def shot_product(x: np.ndarray) -> np.ndarray:
        """F x from every element's shot factors (cached for those that shot)."""
        out = np.zeros((len(x),) + x.shape[1:])
        for shooter in np.flatnonzero(np.abs(x).reshape(len(x), -1).max(axis=1) > 0):
            receivers, factor = kernel.shot(int(shooter))
            out[receivers] += factor.astype(np.float64)[:, None] * x[shooter][None, :]
        return out

    return SolveResult(
        radiosity=radiosity,
        unshot=unshot,
        shots=shots,
        rays_cast=kernel.visibility.rays_cast if kernel.visibility is not None else 0,
        residual=residual_now(),
        unshot_fraction=float(power.sum()) / emitted if emitted > 0 else 0.0,
        stop_reason=stop_reason,
        converged=converged,
        history=history,
        product=shot_product,
    )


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


GMRES_RESTART = 24  # Krylov vectors per GMRES cycle
# Jacobi sweeps before GMRES: each adds one bounce of light, so a preview shows them one by one, and
# GMRES starts from light already spread through the scene.
FIRST_BOUNCES = 2


def _accelerate(product, described, reflectance, emission, rule, emitted, rho_max, area, is_reflector,
                started, history, progress, should_cancel, on_iterate=None):
    """Solve (I - M) B = E, M = diag(rho) F, by restarted GMRES (product(x) = F x: the dense matrix
    or the node links, `described` in the stop reason), each cycle safeguarded, then one Jacobi
    sweep; the colour channels run in lockstep, so each step's gather is one product F X for all
    of them.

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
    n, channels = emission.shape
    weight = np.sqrt(area)
    weight = np.where(weight > 0, weight, 1.0)[:, None]
    inv_weight = 1.0 / weight
    x = emission.copy()
    gathered = product(x)
    residual = emission + reflectance * gathered - x
    amplification = 1.0 / (1.0 - rho_max)
    # Per-element bound for the display rule: ||(I - M)^-1 r||_inf <= ||r||_inf / (1 - q), q = max row sum of M.
    q = float((reflectance.max(axis=1) * product(np.ones((n, 1)))[:, 0]).max()) if n else 0.0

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
    # Schwarz), so a channel may stop once its own least-squares residual ||W r||_2 is below this
    # target: the power-norm bound then holds too (it is checked with a true gather after).
    # For the display rule the cycle stops once ||W r||_2 / ||w||_2 (the residual's area-weighted rms)
    # is below the step: a guess at ||r||_inf, good enough to end a cycle; whether to stop solving is
    # decided on the true residual (display_converged).
    def early_target(xv: np.ndarray) -> float:
        if rule.power_threshold is not None:
            return rule.power_threshold * emitted / (amplification * channels * float(np.linalg.norm(weight))) if emitted > 0 else 0.0
        if q >= 1.0 or not is_reflector.any():
            return 0.0
        return HALF_DISPLAY_STEP * float(xv[is_reflector].max()) * (1.0 - q) * float(np.linalg.norm(weight))

    def least_squares(hess: np.ndarray, beta: float, k: int) -> tuple[np.ndarray, float]:
        rhs = np.zeros(k + 1)
        rhs[0] = beta
        y = np.linalg.lstsq(hess[: k + 1, :k], rhs, rcond=None)[0]
        return y, float(np.linalg.norm(rhs - hess[: k + 1, :k] @ y))

    def gmres_cycle(r0: np.ndarray, target: float) -> tuple[np.ndarray, int]:
        """Per channel, the correction minimising ||W (r0 - (I - M) dx)||_2 over the Krylov space of
        r0, W = sqrt(A); a channel stops early once that minimum is below `target`. Returns
        the corrections and the gathers taken. Checks for cancel at every gather."""
        b = r0 * weight
        beta = np.linalg.norm(b, axis=0)
        m = GMRES_RESTART
        basis = np.zeros((m + 1, n, channels))
        hess = np.zeros((channels, m + 1, m))
        size = np.zeros(channels, dtype=int)  # Krylov vectors each channel uses
        done = beta == 0.0
        basis[0] = b / np.where(done, 1.0, beta)
        gathers = 0
        for k in range(m):
            if done.all() or (k > 0 and rule.out_of_time()):
                break
            if should_cancel is not None and should_cancel():
                raise BakeCancelled("bake cancelled")
            y = basis[k] * inv_weight
            w = (y - reflectance * product(y)) * weight  # W (I - M) W^-1 applied to the basis vector
            gathers += 1
            for _ in range(2):  # modified Gram-Schmidt, twice for stability
                for i in range(k + 1):
                    h = np.einsum("nc,nc->c", w, basis[i])
                    hess[:, i, k] += h
                    w -= h * basis[i]
            height = np.linalg.norm(w, axis=0)
            hess[:, k + 1, k] = height
            size[~done] = k + 1
            broke = height <= 1e-14 * np.where(beta > 0, beta, 1.0)
            basis[k + 1] = np.where(done | broke, 0.0, w / np.where(height > 0, height, 1.0))
            done = done | broke
            if target > 0.0:
                for c in np.flatnonzero(~done):
                    if least_squares(hess[c], beta[c], k + 1)[1] < target:
                        done[c] = True
        dx = np.zeros((n, channels))
        for c in range(channels):
            if size[c]:
                y, _ = least_squares(hess[c], beta[c], int(size[c]))
                dx[:, c] = basis[: size[c], :, c].T @ y
        return dx * inv_weight, gathers

    sweeps = 1  # the residual above
    bound = bound_of(residual)
    history.append((0, bound))
    stop_reason, converged = "", False
    bounces = 0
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
        if rule.max_shots is not None and sweeps * n >= rule.max_shots:
            stop_reason = f"stopped by the shot cap ({rule.max_shots}, a sweep counting as {n} shots) at residual {bound:.2e}"
            break
        if rule.out_of_time():
            stop_reason = rule.timed_out(bound)
            break
        if should_cancel is not None and should_cancel():
            raise BakeCancelled("bake cancelled")
        if progress is not None:
            progress(sweeps * n, bound)
        if bounces >= FIRST_BOUNCES:
            before = norm1(residual)
            dx, gathers = gmres_cycle(residual, early_target(x + residual))  # x + r: one sweep ahead, lit at the start
            trial = x + dx
            r_trial = emission + reflectance * product(trial) - trial
            sweeps += gathers + 1
            keep = (trial >= 0).all(axis=0) & (norm1(r_trial) <= before)
            x[:, keep], residual[:, keep] = trial[:, keep], r_trial[:, keep]
        # Jacobi sweep: B <- B + r = E + M B, so r <- M r; the first ones are the first bounces.
        x = x + residual
        gathered = product(x)
        residual = emission + reflectance * gathered - x
        sweeps += 1
        bounces += 1
        bound = bound_of(residual)
        history.append((sweeps * n, bound))
        if on_iterate is not None:
            on_iterate(x, gathered)
    stop_reason = f"{stop_reason} ({described}, {sweeps} gathers)"
    return x, residual, sweeps, stop_reason, converged, bound
