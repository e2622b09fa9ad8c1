"""The element tree the hierarchy walks: one binary tree over the elements, each node a contiguous
range of one permutation of them, with the bounds a link needs (centre, normal cone, slab, chord,
reach). The tree splits emitters from the rest first, then a node by normal while its members'
normals spread over more than CONE_DEGREES (a room's corner separates into its walls), otherwise at
the median along its longest side."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Nodes whose members' normals spread wider than this are split by normal, not by position.
CONE_DEGREES = 30.0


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


