"""A hierarchy over the elements: the far field in links between tree nodes instead of N^2 / 2 pairs.

Hierarchical radiosity with clustering (Hanrahan, Salzman & Aupperle 1991; Smits, Arvo & Greenberg
1994; its clusters are the nodes here) on one binary tree over the elements, walked as node pairs (receiver node, shooter node),
as a dual-tree fast multipole method walks its interaction lists. A pair is linked as a whole when
it lies beyond the mid field of every member pair, is small against its distance, each side lies
wholly in front of the other and rays between the two sides' probes agree on whether they see each
other (`node_links`); otherwise the larger side is split. What is left at single element pairs (the
near and mid field, shadow boundaries, horizons) is evaluated exactly as the dense matrix does
(ShotKernel.pair_factors).

A link's transfer is exact to first order on both sides for any radiosity over the shooter (an
emitter beside a dark ceiling, a bright spot), and its factor is averaged over sigma points of both
sides, which removes the second-order error of a point-to-point stand-in (`LinkFactors`).

The tree and its nodes' bounds are tree.py's.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..settings import BakeCancelled
from .tree import _CHORD, _CONE, _CX, _LEAF, _NX, _RADII, _RADIUS, _REACH, _SLAB_HI, _SLAB_LO, ElementTree

# Two nodes are linked as a whole at this many times the sum of their radii or more. The error
# falls as (radii / distance)^3 or faster (LinkFactors); measured against the dense matrix on
# the Cornell box at spacing 0.1: RMSE / mean 0.16% at 6 (0.05% at 8), below a seventh of the dense
# solve's 1.16% against Cycles (bench/engine_bench.py, tests/engine/test_hierarchy.py).
NODE_RADII = 6.0
# Emitter nodes shoot as a whole only at this many radii: the direct light's shadows are the
# sharpest the scene has, and a node's probe rays decide its visibility too coarsely for them
# (at 6, with emitters as any node, the light reaching a texel had 3.3% RMS error against the
# dense matrix, with outliers at shadow edges; from reflectors, 0.2%).
SOURCE_NODE_RADII = 32.0
# A node counts as wholly behind a plane when no member rises above it by more than this share
# of its distance (coplanar elements, which see nothing of each other, to rounding).
PLANE_TOLERANCE = 1e-9
# Rays between the probes (ElementTree.probes: four members at the rim) of a receiver and a shooter
# node that must agree before the pair is taken as wholly seen or wholly hidden: every receiver
# probe to every shooter probe. Measured on the Cornell box at 9.4k elements against the dense bake
# (RMSE / mean): 0.45% with rays to the members nearest the four quarters' centres (eight pairs),
# 0.26% with the rim members (eight pairs), 0.17% with all sixteen, at the same bake time.
PROBE_PAIRS = np.array([[0, 0], [1, 1], [2, 2], [3, 3]] + [[a, b] for a in range(4) for b in range(4) if a != b])
# Receiver nodes must be planar (normals within this many radians): a receiver's factor is
# evaluated with the node's normal.
PLANAR_CONE = 1e-3
# Links widened to float64 at a time by a gather (small: the temporaries stay in cache; measured
# 1.6x faster than 2M at a time, with two threads).
LINKS_PER_GATHER = 1 << 16


@dataclass
class LinkFactors:
    """The factor operator F as links.

    A node link (receiver node R, shooter node S) gives each receiver i in R
        f mean_S + g . D_S - (g . (x_i - c_R)) A_S mean_S,
    mean_S the area-mean radiosity of S, D_S = sum_j A_j B_j (y_j - c_S) its dipole, f its vector
    area times the point kernel averaged over sigma points of both sides, g the kernel's gradient
    over the shooter's position (the receiver's is -g) per unit area. This is exact to first order
    in the offsets on both sides for any radiosity over S (an emitter beside dark ceiling, a bright
    spot), not only for uniform radiosity. A pair link is one element pair's factor. Each element's
    outgoing factors are scaled by `scale` so that no element delivers more power than it sends
    (sum_i A_i F_ij <= A_j), as the dense matrix's columns are. Elements not `kept` take nothing
    through the node links: their factors are their pair links alone (rows measured by rays).
    """

    tree: ElementTree
    area: np.ndarray
    position: np.ndarray
    receiver: np.ndarray  # (L,) int32 receiver nodes of the node links
    node: np.ndarray  # (L,) int32 shooter nodes
    factor: np.ndarray  # (L,) float32
    gradient: np.ndarray  # (L, 3) float32
    pair_receiver: np.ndarray  # (P,) int32 elements of the pair links
    pair_shooter: np.ndarray  # (P,) int32
    pair_factor: np.ndarray  # (P,) float32
    scale: np.ndarray = None  # (N,)
    kept: np.ndarray | None = None  # (N,) the receivers the node links reach; None: all
    workers: int = 0  # threads for a product; 0: one per CPU
    should_cancel: Callable[[], bool] | None = None  # polled during a product

    def __post_init__(self) -> None:
        # Links sorted by receiver, so a gather sums each receiver's run at once (np.add.reduceat).
        by = np.argsort(self.receiver, kind="stable")
        self.receiver, self.node, self.factor, self.gradient = self.receiver[by], self.node[by], self.factor[by], self.gradient[by]
        by = np.argsort(self.pair_receiver, kind="stable")
        self.pair_receiver, self.pair_shooter, self.pair_factor = self.pair_receiver[by], self.pair_shooter[by], self.pair_factor[by]
        if self.scale is None:
            self.scale = np.ones(len(self.area))
            delivered = self.delivered()
            over = delivered > self.area
            self.scale[over] = self.area[over] / delivered[over]

    @property
    def links(self) -> int:
        return len(self.factor) + len(self.pair_factor)

    def node_moments(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each node's area-mean of x (K, C) and its dipole sum_j A_j x_j (y_j - centroid) (K, C, 3)."""
        t = self.tree
        channels = x.shape[1]
        weighted = x * self.area[:, None]
        # sum A x and sum A x y in one pass up the tree; the dipole about the centroid follows.
        summed = t.sum_up(np.concatenate([weighted, (weighted[:, :, None] * self.position[:, None, :]).reshape(len(x), -1)], axis=1))
        sums = summed[:, :channels]
        dipole = summed[:, channels:].reshape(len(t), channels, 3) - sums[:, :, None] * t.centroid[:, None, :]
        mean = np.where(t.area[:, None] > 0, sums / np.where(t.area > 0, t.area, 1.0)[:, None], 0.0)
        return mean, dipole

    def _push_down(self, constant: np.ndarray, slope: np.ndarray) -> np.ndarray:
        """(N, C): each element's sum over the nodes R holding it of constant_R + slope_R . (x - c_R),
        constant (K, C), slope (K, C, 3)."""
        t = self.tree
        n, channels = len(self.area), constant.shape[1]
        at_element = t.sum_down(np.concatenate([constant - np.einsum("kcd,kd->kc", slope, t.centroid), slope.reshape(len(t), -1)], axis=1))
        return at_element[:, :channels] + np.einsum("ncd,nd->nc", at_element[:, channels:].reshape(n, channels, 3), self.position)

    def product(self, x: np.ndarray) -> np.ndarray:
        """F x for x (N,) or (N, C), accumulated in float64. The links are cut into runs of
        LINKS_PER_GATHER at receiver boundaries, summed in `workers` threads (numpy releases the
        GIL; runs write disjoint rows)."""
        from concurrent.futures import ThreadPoolExecutor

        x = np.asarray(x, dtype=np.float64)
        flat = x.ndim == 1
        x = np.ascontiguousarray((x[:, None] if flat else x) * self.scale[:, None])
        channels = x.shape[1]
        mean, dipole = self.node_moments(x)
        count = len(self.tree)
        constant = np.zeros((count, channels))
        slope = np.zeros((count, channels * 3))
        gathered = np.zeros((len(self.area), channels))

        def node_pairs(part: slice) -> None:
            k = self.node[part]
            g = self.gradient[part].astype(np.float64)
            m = mean[k]
            values = self.factor[part].astype(np.float64)[:, None] * m + np.einsum("ld,lcd->lc", g, dipole[k])
            tilt = -(g * self.tree.area[k, None])[:, None, :] * m[:, :, None]  # (l, C, 3)
            _add_runs(constant, self.receiver[part], values)
            _add_runs(slope, self.receiver[part], tilt.reshape(len(k), -1))

        def pairs(part: slice) -> None:
            _add_runs(gathered, self.pair_receiver[part], self.pair_factor[part].astype(np.float64)[:, None] * x[self.pair_shooter[part]])

        tasks = [(node_pairs, part) for part in _runs(self.receiver)] + [(pairs, part) for part in _runs(self.pair_receiver)]
        workers = self.workers or min(os.cpu_count() or 1, 8)
        # A wave of one run per thread at a time, with a cancel check between waves (a product at
        # 80k elements takes seconds; a wave, milliseconds).
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for s in range(0, len(tasks), workers):
                if self.should_cancel is not None and self.should_cancel():
                    raise BakeCancelled("bake cancelled")
                for future in [pool.submit(task, part) for task, part in tasks[s : s + workers]]:
                    future.result()
        through_nodes = self._push_down(constant, slope.reshape(count, channels, 3))
        out = (through_nodes if self.kept is None else through_nodes * self.kept[:, None]) + gathered
        return out[:, 0] if flat else out

    def delivered(self) -> np.ndarray:
        """(N,) sum_i A_i F_ij: the power each element delivers per unit radiosity (F^T A), scaled.
        Through a node link, member j of S delivers A_j A_R (f / A_S + g . (y_j - c_S)) (the
        receiver offsets cancel: c_R is R's area-weighted centroid). With receivers not `kept`, R's
        weight is its kept members' area W_R, and their offsets V_R = sum A_i (x_i - c_R) add
        -A_j g . V_R."""
        t = self.tree
        n = len(self.area)
        safe = np.where(t.area > 0, t.area, 1.0)
        if self.kept is None:
            weight, offset = t.area[self.receiver], 0.0
        else:
            kept_area = self.area * self.kept
            summed = t.sum_up(np.column_stack([kept_area, kept_area[:, None] * self.position]))
            weight = summed[self.receiver, 0]
            moments = summed[self.receiver, 1:] - weight[:, None] * t.centroid[self.receiver]
            offset = np.bincount(self.node, weights=np.einsum("ld,ld->l", self.gradient.astype(np.float64), moments), minlength=len(t))
        per_area = np.where(t.area > 0, np.bincount(self.node, weights=weight * self.factor, minlength=len(t)) / safe, 0.0) - offset
        pull = np.stack([np.bincount(self.node, weights=weight * self.gradient[:, d], minlength=len(t)) for d in range(3)], axis=1)
        out = self._push_down(per_area[:, None], pull[:, None, :])[:, 0]
        out += np.bincount(self.pair_shooter, weights=self.area[self.pair_receiver] * self.pair_factor, minlength=n) / np.where(self.area > 0, self.area, 1.0)
        return out * self.area * self.scale


def _runs(rows: np.ndarray) -> list[slice]:
    """Slices of about LINKS_PER_GATHER sorted rows, cut where the row changes."""
    cuts = [0]
    while cuts[-1] < len(rows):
        end = cuts[-1] + LINKS_PER_GATHER
        if end >= len(rows):
            cuts.append(len(rows))
            break
        end += int(np.searchsorted(rows[end:], rows[end - 1], side="right"))
        cuts.append(end)
    return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:])]


def _add_runs(out: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """out[rows] += values for sorted rows (repeats summed): one reduceat over the runs."""
    if not len(rows):
        return
    first = np.flatnonzero(np.concatenate([[True], rows[1:] != rows[:-1]]))
    out[rows[first]] += np.add.reduceat(values, first, axis=0)


def node_links(tree: ElementTree, receiver_nodes: np.ndarray, mid_field_radii: float, ray_ends: np.ndarray | None,
                  visible: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
                  table: np.ndarray | None = None, should_cancel: Callable[[], bool] | None = None) -> tuple[np.ndarray, ...]:
    """Walk node pairs (receiver node, shooter node), starting from each of `receiver_nodes`
    against the root, until every receiver in them is linked to every shooter (or the pair is known
    to exchange nothing). Returns the accepted node links (receiver node, shooter node, factor,
    gradient: see LinkFactors) and the element pairs left to single evaluation (receiver, shooter).
    visible(start, end) tests lifted ray ends (Visibility.visible_lifted); None: nothing occludes.
    table: `node_table(tree)`, if the caller walks many times. should_cancel is polled at every
    level of the walk (BakeCancelled).

    A pair is accepted when it lies beyond every member pair's mid field, is small against its
    distance (NODE_RADII, or SOURCE_NODE_RADII for emitters, sums of radii), each side lies
    wholly in front of the other, the receivers are coplanar and rays between the two sides' probes
    agree. A pair where neither side rises in front of the other is dropped, and beyond the mid
    field also one where either side does not. Otherwise the larger side is split (both, for a
    node against itself)."""
    t = tree
    table = node_table(t) if table is None else table
    is_leaf = t.children[:, 0] < 0
    recv = np.asarray(receiver_nodes, dtype=np.int64)
    shoot = np.zeros(len(recv), dtype=np.int64)
    links: list[list[np.ndarray]] = [[], [], [], []]  # receiver node, shooter node, factor, gradient
    pairs_r, pairs_s = [], []
    while len(recv):
        if should_cancel is not None and should_cancel():
            raise BakeCancelled("bake cancelled")
        both = is_leaf[recv] & is_leaf[shoot]
        if both.any():
            r, j = t.order[t.start[recv[both]]], t.order[t.start[shoot[both]]]
            other = r != j
            pairs_r.append(r[other])
            pairs_s.append(j[other])
            recv, shoot = recv[~both], shoot[~both]
        if not len(recv):
            break
        level = _NodePairs.of(table, recv, shoot)
        decided, candidate = _settled(level, mid_field_radii)
        if len(candidate):
            gr, gs = level.receiver, level.shooter
            decided[candidate] = _link(t, recv[candidate], shoot[candidate], level.u[:, candidate].T, level.d2[candidate],
                                       level.n_r[:, candidate].T, level.n_s[:, candidate].T, gr[_LEAF, candidate] > 0,
                                       gs[_LEAF, candidate] > 0, ray_ends, visible, links)
        recv, shoot = _split(t, level, ~decided)
    return _walked(links, pairs_r, pairs_s)


@dataclass
class _NodePairs:
    """One level of the walk: the node pairs (`recv`, `shoot`: (m,) node ids), each side's rows of
    the node table transposed (`receiver`, `shooter`: (14, m)), the offset `u` (3, m) from the
    receiver's centroid to the shooter's and its squared length `d2`."""

    recv: np.ndarray
    shoot: np.ndarray
    receiver: np.ndarray
    shooter: np.ndarray
    u: np.ndarray
    d2: np.ndarray

    @classmethod
    def of(cls, table: np.ndarray, recv: np.ndarray, shoot: np.ndarray) -> _NodePairs:
        gr, gs = table[recv].T.copy(), table[shoot].T.copy()
        u = gs[_CX:_CX + 3] - gr[_CX:_CX + 3]  # (3, m)
        d2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
        return cls(recv, shoot, gr, gs, u, d2)

    @property
    def n_r(self) -> np.ndarray:
        return self.receiver[_NX:_NX + 3]

    @property
    def n_s(self) -> np.ndarray:
        return self.shooter[_NX:_NX + 3]


def _settled(level: _NodePairs, mid_field_radii: float) -> tuple[np.ndarray, np.ndarray]:
    """(m,) the pairs known to exchange nothing, and the indices of those that pass every geometric
    test for a link as a whole (their probe rays decide: `_link`)."""
    gr, gs, u = level.receiver, level.shooter, level.u
    d = np.sqrt(level.d2)
    span = gr[_RADIUS] + gs[_RADIUS]
    n_r, n_s = level.n_r, level.n_s
    # Bounds on how far any shooter centre rises above any receiver's plane, and any receiver
    # above any shooter's plane: each side's slab along its normal, plus what the difference of
    # the two normals and each side's cone can add over the distances involved.
    dn = n_r - n_s
    skew = np.sqrt(dn[0] * dn[0] + dn[1] * dn[1] + dn[2] * dn[2])
    h_r = u[0] * n_r[0] + u[1] * n_r[1] + u[2] * n_r[2]
    h_s = -(u[0] * n_s[0] + u[1] * n_s[1] + u[2] * n_s[2])
    rise = h_r + gs[_SLAB_HI] + skew * gs[_RADIUS] - gr[_SLAB_LO] + gr[_CHORD] * (d + span)
    above = h_s + gr[_SLAB_HI] + skew * gr[_RADIUS] - gs[_SLAB_LO] + gs[_CHORD] * (d + span)
    tol = PLANE_TOLERANCE * d
    # Beyond every member pair's mid field (no pair needs footprint integration).
    distinct = level.recv != level.shoot
    outside = distinct & (d - span >= mid_field_radii * np.maximum(gr[_REACH], gs[_REACH]))
    # Closer pairs where neither side is in front of the other exchange nothing either way (a
    # floor's texels among themselves), so both walks drop them and no near pair is half lost;
    # far pairs (the point-disc kernel) need both in front.
    low_r, low_s = rise <= tol, above <= tol
    decided = distinct & np.where(outside, low_r | low_s, low_r & low_s)
    safe_d = np.where(d > 0, d, 1.0)
    beta = np.arcsin(np.clip(span / safe_d, 0.0, 1.0))
    candidate = np.flatnonzero(
        outside & ~decided & (d >= gs[_RADII] * span) & (gr[_CONE] <= PLANAR_CONE)
        & (h_r / safe_d > np.sin(np.minimum(beta + gr[_CONE], np.pi / 2)))
        & (h_s / safe_d > np.sin(np.minimum(beta + gs[_CONE], np.pi / 2))))
    return decided, candidate


def _split(t: ElementTree, level: _NodePairs, left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The next level's pairs (receiver nodes, shooter nodes) from the pairs `left` undecided."""
    gr, gs = level.receiver, level.shooter
    # Split the larger side (the one that is not a leaf), both for a node against itself.
    r, k = level.recv[left], level.shoot[left]
    leaf_r, leaf_s = gr[_LEAF, left] > 0, gs[_LEAF, left] > 0
    self_pair = r == k
    split_r = ~self_pair & ~leaf_r & (leaf_s | (gr[_RADIUS, left] >= gs[_RADIUS, left]))
    split_s = ~self_pair & ~split_r
    c = t.children[r[self_pair]]
    recv = np.concatenate([t.children[r[split_r]].ravel(), np.repeat(r[split_s], 2), np.repeat(c, 2, axis=1).ravel()])
    shoot = np.concatenate([np.repeat(k[split_r], 2), t.children[k[split_s]].ravel(), np.tile(c, (1, 2)).ravel()])
    return recv, shoot


def _walked(links: list[list[np.ndarray]], pairs_r: list[np.ndarray], pairs_s: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """node_links' result from the pieces gathered level by level."""
    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

    gradients = np.concatenate(links[3]) if links[3] else np.zeros((0, 3))
    return (cat(links[0], np.int64), cat(links[1], np.int64), cat(links[2], np.float64), gradients,
            cat(pairs_r, np.int64), cat(pairs_s, np.int64))


def _point_kernel(w: np.ndarray, n_r: np.ndarray, n_s: np.ndarray) -> np.ndarray:
    """cos_r cos_s / (pi d^2) for offsets w (m, P, 3) from receiver to shooter, normals (m, 3)."""
    w2 = np.einsum("mpd,mpd->mp", w, w)
    return np.einsum("mpd,md->mp", w, n_r) * -np.einsum("mpd,md->mp", w, n_s) / (np.pi * w2 * w2)


def _link(t: ElementTree, recv: np.ndarray, shoot: np.ndarray, u: np.ndarray, d2: np.ndarray, n_r: np.ndarray,
          n_s: np.ndarray, leaf_r: np.ndarray, leaf_s: np.ndarray, ray_ends: np.ndarray | None, visible,
          links: list) -> np.ndarray:
    """Node pairs that pass every geometric test: which are settled by their probe rays (linked,
    appended to `links`, or dropped as wholly hidden) rather than split."""
    # Four rays where one side is a single element (its four probes coincide), all PROBE_PAIRS otherwise.
    single = leaf_r | leaf_s
    seen_all = np.ones(len(recv), dtype=bool)
    seen_none = np.zeros(len(recv), dtype=bool)
    if visible is not None:
        for group, pairs in ((np.flatnonzero(single), PROBE_PAIRS[:4]), (np.flatnonzero(~single), PROBE_PAIRS)):
            if len(group):
                ends_r = ray_ends[t.probes[recv[group]][:, pairs[:, 0]].ravel()]
                ends_s = ray_ends[t.probes[shoot[group]][:, pairs[:, 1]].ravel()]
                seen = visible(ends_r, ends_s).reshape(len(group), -1)
                seen_all[group], seen_none[group] = seen.all(axis=1), ~seen.any(axis=1)
    settled = seen_all | seen_none
    lit = np.flatnonzero(seen_all)
    if len(lit):
        r, k = recv[lit], shoot[lit]
        nr, ns, uu, dd = n_r[lit], n_s[lit], u[lit], d2[lit]
        # Mean of the point kernel cos_r cos_s / (pi d^2) over both sides, to second order: over the
        # shooter's sigma points seen from the receiver's centroid, plus over the receiver's seen from
        # the shooter's, less the centroid pair counted twice (the two sides' offsets are
        # independent, so the mixed second-order term averages to zero). The members' own point-disc
        # terms A_j / (pi d^2 + A_j) sum to the point kernel's A / (pi d^2) (to their tiny
        # A_j / (pi d^2)), not to a node disc's A / (pi d^2 + A).
        kernel = (_point_kernel(t.sigma[k] - t.centroid[r][:, None, :], nr, ns).mean(axis=1)
                  + _point_kernel(t.centroid[k][:, None, :] - t.sigma[r], nr, ns).mean(axis=1)
                  - _point_kernel(uu[:, None, :], nr, ns)[:, 0])
        area = t.area[k]
        vector = np.sqrt(np.einsum("md,md->m", t.vector_area[k], t.vector_area[k])) * (area > 0)
        # Gradient of the point kernel over the shooter's position at the centroids (minus that
        # over the receiver's), per unit of A B offset.
        hr, hs = np.einsum("md,md->m", uu, nr), -np.einsum("md,md->m", uu, ns)
        grad = (nr * hs[:, None] - ns * hr[:, None]) / (np.pi * dd * dd)[:, None] - (4.0 * hr * hs / (np.pi * dd**3))[:, None] * uu
        factor = vector * kernel
        grad *= (vector / np.where(area > 0, area, 1.0))[:, None]
        # Every member pair's factor f / A_S + g . (offsets) must stay >= 0, so that the solver's
        # power-norm bound holds (sum_i A_i |F_ij| <= A_j): near a horizon the gradient is cut back
        # (with room for the float32 rounding of both).
        reach = np.sqrt(np.einsum("md,md->m", grad, grad)) * (t.radius[r] + t.radius[k])
        per_area = factor / np.where(area > 0, area, 1.0)
        grad *= np.minimum(1.0, (1.0 - 1e-5) * per_area / np.where(reach > 0, reach, 1.0))[:, None]
        for part, value in zip(links, (r, k, factor, grad)):
            part.append(value)
    return settled


def node_table(t: ElementTree) -> np.ndarray:
    """(K, 14) what the walk reads of each node (gathered by rows, then transposed so that each
    quantity is contiguous): centroid, normal, radius, slab, the chord 2 sin(cone / 2), cone, reach,
    whether it is a leaf and the distance in radii at which it may shoot as a whole."""
    return np.ascontiguousarray(np.column_stack([t.centroid, t.normal, t.radius, t.slab, 2.0 * np.sin(0.5 * t.cone), t.cone, t.reach,
                            t.children[:, 0] < 0, np.where(t.source, SOURCE_NODE_RADII, NODE_RADII)]))
