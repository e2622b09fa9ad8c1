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

The tree splits emitters from the rest first, then a node by normal while its members' normals
spread over more than CONE_DEGREES (a room's corner separates into its walls), otherwise at the
median along its longest side. Every node is a contiguous range of one permutation of the elements.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..settings import BakeCancelled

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
# Nodes whose members' normals spread wider than this are split by normal, not by position.
CONE_DEGREES = 30.0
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
class ElementTree:
    """Binary tree over elements. Node k holds the elements order[start[k]:end[k]]; node 0 is the root.

    children (K, 2), -1 at leaves (one element each); leaf (N,) each element's leaf node.
    area (K,) sum of member areas; centroid (K, 3) area-weighted; vector_area (K, 3) sum of
    area x normal; normal (K, 3) its direction; cone (K,) largest angle (radians) between a member's
    normal and `normal`; radius (K,) largest distance from the centroid to a member;
    slab (K, 2) lowest and highest member along `normal`, relative to the centroid; reach (K,)
    largest member footprint radius sqrt(footprint area / pi); source (K,) whether any member emits;
    probes (K, 4) the members farthest out both ways along the two main axes of the members' spread
    (ray targets at the rim); sigma (K, 6, 3) points c +- sqrt(3 lambda) e along the principal axes
    of the members' second moments, where the far kernel is evaluated (weights 1/6 each: the rule
    integrates every polynomial of degree 3 over a centrally symmetric node and matches the
    second moments of any, so the error of a node's factor falls as (radius / distance)^3 or faster).
    """

    order: np.ndarray
    start: np.ndarray
    end: np.ndarray
    children: np.ndarray
    leaf: np.ndarray
    area: np.ndarray
    centroid: np.ndarray
    vector_area: np.ndarray
    normal: np.ndarray
    cone: np.ndarray
    radius: np.ndarray
    slab: np.ndarray
    reach: np.ndarray
    source: np.ndarray
    sigma: np.ndarray
    probes: np.ndarray

    levels: np.ndarray  # (depth + 1,) node ids of level l are levels[l]:levels[l + 1]

    def __len__(self) -> int:
        return len(self.start)

    def sum_up(self, at_leaves: np.ndarray) -> np.ndarray:
        """(K, ...) each node's sum of per-element values (N, ...), children into parents a level at a
        time: only additions of the members' own values, so a node's sum carries no rounding from
        outside it (a dark corner's sum is not a difference of two large prefix sums)."""
        out = np.zeros((len(self),) + at_leaves.shape[1:])
        out[self.leaf] = at_leaves
        for level in range(len(self.levels) - 2, -1, -1):
            ids = np.arange(self.levels[level], self.levels[level + 1])
            ids = ids[self.children[ids, 0] >= 0]
            out[ids] = out[self.children[ids, 0]] + out[self.children[ids, 1]]
        return out

    def sum_down(self, at_nodes: np.ndarray) -> np.ndarray:
        """(N, ...) each element's sum of per-node values (K, ...) over the nodes holding it."""
        total = at_nodes.copy()
        for level in range(len(self.levels) - 1):
            ids = np.arange(self.levels[level], self.levels[level + 1])
            ids = ids[self.children[ids, 0] >= 0]
            total[self.children[ids, 0]] += total[ids]
            total[self.children[ids, 1]] += total[ids]
        return total[self.leaf]


def _segment_stats(members: np.ndarray, offsets: np.ndarray, owner: np.ndarray, position: np.ndarray,
                   normal: np.ndarray, area: np.ndarray, reach: np.ndarray, source: np.ndarray, rank: np.ndarray) -> dict:
    """Node data of segments of `members` (element indices) starting at `offsets`; owner: segment of each member."""
    count = len(offsets)
    w = area[members]
    total = np.bincount(owner, weights=w, minlength=count)
    # Area-weighted centroid; plain mean for nodes without area (wholly enclosed texels).
    weight = np.where(total[owner] > 0, w, 1.0)
    norm = np.bincount(owner, weights=weight, minlength=count)
    p = position[members]
    centroid = np.stack([np.bincount(owner, weights=weight * p[:, d], minlength=count) for d in range(3)], axis=1) / norm[:, None]
    vector_area = np.stack([np.bincount(owner, weights=w * normal[members, d], minlength=count) for d in range(3)], axis=1)
    plain = np.stack([np.bincount(owner, weights=normal[members, d], minlength=count) for d in range(3)], axis=1)
    direction = np.where(np.linalg.norm(vector_area, axis=1, keepdims=True) > 0, vector_area, plain)
    length = np.linalg.norm(direction, axis=1, keepdims=True)
    unit = np.where(length > 0, direction / np.where(length > 0, length, 1.0), np.array([0.0, 0.0, 1.0]))
    n = normal[members]
    cos_dev = np.clip(np.einsum("md,md->m", n, unit[owner]), -1.0, 1.0)
    cone = np.maximum.reduceat(np.arccos(cos_dev), offsets)
    offset = p - centroid[owner]
    gap = np.sqrt(np.einsum("md,md->m", offset, offset))
    # Far pairs are evaluated at the elements' centres (the point-disc kernel), so the bounds that decide
    # whether a node's kernel is smooth and wholly facing are about the centres only.
    radius = np.maximum.reduceat(gap, offsets)
    height = np.einsum("md,md->m", offset, unit[owner])
    slab = np.stack([np.minimum.reduceat(height, offsets), np.maximum.reduceat(height, offsets)], axis=1)
    # Second moments of the members' positions (area-weighted, each footprint counted as a square of
    # its area in its plane), for the sigma points the far kernel is evaluated at.
    second = np.stack([np.bincount(owner, weights=weight * offset[:, a] * offset[:, b], minlength=count)
                       for a in range(3) for b in range(3)], axis=1).reshape(count, 3, 3)
    own = (area[members] / 12.0)[:, None, None] * (np.eye(3) - n[:, :, None] * n[:, None, :])
    second += np.stack([np.bincount(owner, weights=weight * own[:, a, b], minlength=count)
                        for a in range(3) for b in range(3)], axis=1).reshape(count, 3, 3)
    second /= norm[:, None, None]
    spread, axes = np.linalg.eigh(second)
    step = axes * np.sqrt(3.0 * np.clip(spread, 0.0, None))[:, None, :]  # (K, 3, 3): columns c + step
    sigma = centroid[:, None, :] + np.concatenate([step, -step], axis=2).transpose(0, 2, 1)  # (K, 6, 3)
    # The members farthest out along the two main axes of the node's spread, both ways: ray
    # targets at its rim, where a shadow edge crossing the node separates them.
    sources = np.bincount(owner, weights=source[members], minlength=count).astype(np.int64)
    probes = []
    for axis in (2, 1):
        along = np.einsum("md,md->m", offset, axes[owner, :, axis])
        for sign in (-1.0, 1.0):
            probes.append(members[np.lexsort((rank[members], sign * along, owner))[offsets]])
    return dict(area=total, centroid=centroid, vector_area=vector_area, normal=unit, cone=cone, radius=radius,
                slab=slab, reach=np.maximum.reduceat(reach[members], offsets), probes=np.stack(probes, axis=1), sigma=sigma,
                source=sources > 0, mixed=(sources > 0) & (sources < np.bincount(owner, minlength=count)), sources=sources)


def build_tree(position: np.ndarray, normal: np.ndarray, area: np.ndarray, reach: np.ndarray,
                   source: np.ndarray | None = None, rank: np.ndarray | None = None) -> ElementTree:
    """The tree of elements at `position` with unit `normal`, `area` and footprint radius
    `reach` (sqrt(footprint area / pi)); `source` marks emitters, which are split from the other
    elements before anything else. Built a level at a time: every node of a level is split by one
    lexsort. `rank` (N,) breaks ties between equal keys
    (ShotKernel's rank by position makes the tree independent of the elements' order); default: index."""
    n = len(position)
    if n == 0:
        raise ValueError("no elements to build the tree over")
    source = np.zeros(n, dtype=bool) if source is None else np.asarray(source, dtype=bool)
    rank = np.arange(n) if rank is None else np.asarray(rank)
    order = np.arange(n)
    starts, ends, parents, sides = [np.array([0])], [np.array([n])], [np.array([-1])], [np.array([0])]
    stats = []
    first_id = 0
    level_start, level_end = np.array([0]), np.array([n])
    cone_limit = np.radians(CONE_DEGREES)
    while len(level_start):
        sizes = level_end - level_start
        positions = np.repeat(level_start - np.cumsum(np.concatenate([[0], sizes[:-1]])), sizes) + np.arange(sizes.sum())
        owner = np.repeat(np.arange(len(sizes)), sizes)
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        members = order[positions]
        level = _segment_stats(members, offsets, owner, position, normal, area, reach, source, rank)
        stats.append(level)
        split = np.flatnonzero(sizes > 1)
        if not len(split):
            break
        mixed = level["mixed"]
        # The key each node is split on: a normal component while the normals spread wide, else
        # the position along the longest side of its box.
        p = position[members]
        nm = normal[members]
        low = np.minimum.reduceat(p, offsets)
        high = np.maximum.reduceat(p, offsets)
        n_low = np.minimum.reduceat(nm, offsets)
        n_high = np.maximum.reduceat(nm, offsets)
        by_normal = level["cone"] > cone_limit
        axis = np.where(by_normal, np.argmax(n_high - n_low, axis=1), np.argmax(high - low, axis=1))
        key = np.where(by_normal[owner], nm[np.arange(len(members)), axis[owner]], p[np.arange(len(members)), axis[owner]])
        key = np.where(mixed[owner], source[members].astype(float), key)
        ranked = np.lexsort((rank[members], key, owner))
        order[positions] = members[ranked]
        s, e = level_start[split], level_end[split]
        # Halves, except that a node of emitters and others splits between the two.
        middle = np.where(mixed[split], e - level["sources"][split], s + (e - s) // 2)
        ids = first_id + split
        parents.append(np.repeat(ids, 2))
        sides.append(np.tile([0, 1], len(split)))
        level_start = np.stack([s, middle], axis=1).ravel()
        level_end = np.stack([middle, e], axis=1).ravel()
        starts.append(level_start)
        ends.append(level_end)
        first_id += len(sizes)
    count = first_id + len(stats[-1]["area"])
    start = np.concatenate(starts)[:count]
    end = np.concatenate(ends)[:count]
    parent = np.concatenate(parents)[:count]
    side = np.concatenate(sides)[:count]
    children = np.full((count, 2), -1, dtype=np.int64)
    children[parent[1:], side[1:]] = np.arange(1, count)
    merged = {name: np.concatenate([level[name] for level in stats]) for name in stats[0] if name not in ("mixed", "sources")}
    leaf = np.empty(n, dtype=np.int64)
    is_leaf = children[:, 0] < 0
    leaf[order[start[is_leaf]]] = np.flatnonzero(is_leaf)
    levels = np.concatenate([[0], np.cumsum([len(level["area"]) for level in stats])])
    return ElementTree(order=order, start=start, end=end, children=children, leaf=leaf, levels=levels, **merged)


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
    (sum_i A_i F_ij <= A_j), as the dense matrix's columns are.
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
        out = self._push_down(constant, slope.reshape(count, channels, 3)) + gathered
        return out[:, 0] if flat else out

    def delivered(self) -> np.ndarray:
        """(N,) sum_i A_i F_ij: the power each element delivers per unit radiosity (F^T A), scaled.
        Through a node link, member j of S delivers A_j A_R (f / A_S + g . (y_j - c_S)) (the
        receiver offsets cancel: c_R is R's area-weighted centroid)."""
        t = self.tree
        n = len(self.area)
        weight = t.area[self.receiver]
        safe = np.where(t.area > 0, t.area, 1.0)
        per_area = np.where(t.area > 0, np.bincount(self.node, weights=weight * self.factor, minlength=len(t)) / safe, 0.0)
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


def receiver_subtrees(tree: ElementTree, largest: int) -> np.ndarray:
    """The largest nodes holding at most `largest` elements (the root, if it does): they partition the
    elements, and each one's walk (`node_links`) is independent of the others'."""
    size = tree.end - tree.start
    parent_size = np.full(len(tree), np.iinfo(np.int64).max)
    inner = np.flatnonzero(tree.children[:, 0] >= 0)
    parent_size[tree.children[inner].ravel()] = np.repeat(size[inner], 2)
    return np.flatnonzero((size <= largest) & (parent_size > largest))


# Columns of ElementTree.table, one gather per side of a node pair.
_CX, _NX, _RADIUS, _SLAB_LO, _SLAB_HI, _CHORD, _CONE, _REACH, _LEAF, _RADII = 0, 3, 6, 7, 8, 9, 10, 11, 12, 13


def node_table(t: ElementTree) -> np.ndarray:
    """(K, 14) what the walk reads of each node (gathered by rows, then transposed so that each
    quantity is contiguous): centroid, normal, radius, slab, the chord 2 sin(cone / 2), cone, reach,
    whether it is a leaf and the distance in radii at which it may shoot as a whole."""
    return np.ascontiguousarray(np.column_stack([t.centroid, t.normal, t.radius, t.slab, 2.0 * np.sin(0.5 * t.cone), t.cone, t.reach,
                            t.children[:, 0] < 0, np.where(t.source, SOURCE_NODE_RADII, NODE_RADII)]))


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
