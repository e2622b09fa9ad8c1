"""The factor operator F assembled at once from the kernel's pairs, for the gathering solves: the dense
factor matrix (every pair evaluated once for both directions) and the hierarchy's node and pair links
(hierarchy.py), each built in blocks in threads; and the matrix's products, accumulated in float64.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..transport.form_factors import MID_FIELD_RADII
from ..transport.hierarchy import LinkFactors, node_links, node_table
from ..transport.tree import build_tree, receiver_subtrees
from .blocks import run_blocks
from .kernel import ShotKernel

# Matrix entries widened to float64 at a time by a gather (32 MB of temporaries).
GATHER_BLOCK = 1 << 22
# element pairs per block of the matrix assembly: big enough that numpy and Embree calls are long
# (their per-call set-up is then small), small enough that a block takes well under the half second
# a cancel may wait, and that its temporaries stay near 100 MB.
PAIRS_PER_BLOCK = 1 << 17
# Most receivers per block of the tree walk (one subtree; about 0.1 s of work at 10k elements,
# so a cancel waits little): receiver nodes hold at most this many elements.
RECEIVERS_PER_BLOCK = 256


def factor_matrix(kernel: ShotKernel, progress: Callable[[float], None] | None = None,
                  should_cancel: Callable[[], bool] | None = None) -> np.ndarray:
    """Dense (N, N) float32 matrix F[j, i] = F(j <- i), each column scaled as in `gather_factors`
    (factors are computed in float64 and stored in float32, as the gather cache does; products
    with it accumulate in float64, `gather`).

    Unordered pairs i < j are evaluated once (`ShotKernel.facing_factors`) in blocks of rows holding
    about PAIRS_PER_BLOCK pairs, in the kernel's `workers` threads (`run_blocks`); blocks write
    disjoint cells.
    """
    n = len(kernel.elements)
    matrix = np.zeros((n, n), dtype=np.float32)
    later = n - 1 - np.arange(n)  # pairs (i, j > i) per row
    bounds = np.searchsorted(np.cumsum(later), np.arange(PAIRS_PER_BLOCK, int(later.sum()), PAIRS_PER_BLOCK))
    edges = np.unique(np.concatenate([[0], bounds + 1, [n]]))
    v = kernel.elements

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
        fwd, bwd = kernel.facing_factors(i, j, offset.reshape(-1, 3)[index], along_i.ravel()[index],
                                         along_j.ravel()[index], True)
        matrix[j, i] = fwd
        matrix[i, j] = bwd

    run_blocks([lambda a=int(a), b=int(b): assemble(a, b) for a, b in zip(edges[:-1], edges[1:])],
               kernel.workers, progress, should_cancel)
    if kernel.measured is not None:  # rows measured by rays replace those receivers' own (added unscaled below)
        matrix[kernel.measured.receivers] = 0.0
    area = kernel.elements.area
    delivered = gather(matrix, area, transpose=True)
    over = np.flatnonzero(delivered > area)
    matrix[:, over] *= (area[over] / delivered[over]).astype(np.float32)
    if kernel.measured is not None:
        np.add.at(matrix, (kernel.measured.rows, kernel.measured.cols), kernel.measured.factors.astype(np.float32))
    return matrix


def power_gain(delivered: np.ndarray, area: np.ndarray, rho_max: float) -> tuple[np.ndarray, float]:
    """How much more than it sends an element may deliver, sum_i A_i F_ij / A_j (`delivered` / area),
    when rows measured by rays (which keep their receivers' row sums, so are not scaled to 1) take
    a column past 1: (the column scale that brings every column within the limit (1 + 1 / rho_max) / 2,
    the largest ratio left, at least 1). rho_max x that gain stays below 1, the contraction the
    solve's bound needs."""
    open_ = area > 0
    ratio = np.where(open_, delivered / np.where(open_, area, 1.0), 0.0)
    limit = 0.5 * (1.0 + 1.0 / rho_max) if rho_max > 0 else np.inf
    scale = np.where(ratio > limit, limit / np.where(ratio > 0, ratio, 1.0), 1.0)
    return scale, max(1.0, float(min(ratio.max(initial=0.0), limit)))


def hierarchy_factors(kernel: ShotKernel, progress: Callable[[float], None] | None = None,
                      should_cancel: Callable[[], bool] | None = None, source: np.ndarray | None = None) -> LinkFactors:
    """The factor operator through the element tree (hierarchy.py): the walk of node pairs from
    each subtree of at most RECEIVERS_PER_BLOCK elements (one neighbourhood) against the root, in
    the kernel's `workers` threads (`run_blocks`). Pairs the walk leaves to single evaluation go through
    `ShotKernel.pair_factors`: near and mid-field pairs reach single evaluation from both of their elements'
    walks (no node is linked within a member's mid field, and both walks drop the same
    pairs), so the walk of the lower index evaluates them once for both directions; farther
    pairs are evaluated one way. `source` marks the emitters (in nodes of their own)."""
    v = kernel.elements
    if kernel.mid_field_radii is None:
        kernel.mid_field_radii = MID_FIELD_RADII
    fp = kernel.footprint_area
    reach = np.sqrt(fp / np.pi)
    tree = build_tree(v.position, v.normal, v.area, reach, source, kernel.footprints.rank)
    visible = kernel.visibility.visible_lifted if kernel.visibility is not None else None
    table = node_table(tree)
    parts: dict[int, tuple[np.ndarray, ...]] = {}  # by block, so the link order is fixed

    def assemble(block: int, receivers: np.ndarray) -> None:
        link_r, link_n, link_f, link_g, pair_r, pair_s = node_links(
            tree, receivers, kernel.mid_field_radii, kernel.footprints.ray_ends, visible, table, should_cancel)
        offset = v.position[pair_s] - v.position[pair_r]
        close = kernel.within(pair_r, pair_s, np.einsum("nd,nd->n", offset, offset), kernel.mid_field_radii)
        own = np.flatnonzero(close & (pair_r < pair_s))
        far = np.flatnonzero(~close)
        to_s, to_r = kernel.pair_factors(pair_r[own], pair_s[own])  # F(s <- r), F(r <- s)
        far_f, _ = kernel.pair_factors(pair_s[far], pair_r[far], backward=False)  # F(r <- s)
        receiver = np.concatenate([pair_r[own], pair_s[own], pair_r[far]])
        shooter = np.concatenate([pair_s[own], pair_r[own], pair_s[far]])
        factor = np.concatenate([to_r, to_s, far_f])
        lit = factor > 0.0
        parts[block] = (link_r.astype(np.int32), link_n.astype(np.int32), link_f.astype(np.float32), link_g.astype(np.float32),
                        receiver[lit].astype(np.int32), shooter[lit].astype(np.int32), factor[lit].astype(np.float32))

    blocks = [np.array([node]) for node in receiver_subtrees(tree, RECEIVERS_PER_BLOCK)]
    run_blocks([lambda b=b, r=r: assemble(b, r) for b, r in enumerate(blocks)], kernel.workers, progress, should_cancel)
    links = [np.concatenate([parts[b][k] for b in range(len(blocks))]) for k in range(7)]
    if kernel.measured is None:
        return LinkFactors(tree, v.area, v.position, *links, workers=kernel.workers, should_cancel=should_cancel)
    # Rows measured by rays replace those receivers' own: the analytic links reach the others only,
    # and are scaled as ever; the measured rows join as pair links, unscaled (their factors divided
    # by the scale their shooter's radiosity is multiplied by).
    measured, kept = kernel.measured, ~kernel.measured.replaced
    own = kept[links[4]]
    links[4:] = [links[4][own], links[5][own], links[6][own]]
    scale = LinkFactors(tree, v.area, v.position, *links, kept=kept).scale
    links[4:] = [np.concatenate([links[4], measured.rows.astype(np.int32)]),
                 np.concatenate([links[5], measured.cols.astype(np.int32)]),
                 np.concatenate([links[6], (measured.factors / scale[measured.cols]).astype(np.float32)])]
    return LinkFactors(tree, v.area, v.position, *links, scale=scale, kept=kept, workers=kernel.workers,
                       should_cancel=should_cancel)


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
