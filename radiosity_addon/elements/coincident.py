"""Coincident layers: elements of overlapping patches in one plane (a duplicated face, an emitter laid
on its ceiling) share their shooting area, so the overlap shoots as the one surface it is."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .sampling import ElementSet


def share_coincident(elements: ElementSet, tolerance: float) -> ElementSet:
    """Coincident layers count once: where patches of the same orientation overlap in one plane
    (a duplicated face, an emitter quad laid on the ceiling it is cut into), the overlap is one
    physical surface, but each layer's elements would receive its whole irradiance and shoot it back.

    Planes closer than `tolerance` (the visibility ray offset: closer layers cannot hide each other
    from rays) are one plane. An element whose centre lies inside footprints of other patches in its plane
    and facing its way shares its shooting area with them: with emitters among the layers, the
    emitters share it and the others are hidden behind them (area 0), as if the emitter lay just in
    front; otherwise all layers share it equally. Every layer still receives its full irradiance, so
    each shows the radiosity of the single surface. Returns the elements with shared areas (a copy).
    """
    n = len(elements)
    if n < 2:
        return elements
    plane, layer = _planes(elements, tolerance)
    # Only planes holding several patches can overlap.
    pairs = np.unique(np.stack([plane, layer], axis=1), axis=0)
    layers_per_plane = np.bincount(pairs[:, 0], minlength=int(plane.max()) + 1)
    candidate = np.flatnonzero(layers_per_plane[plane] > 1)
    if not len(candidate):
        return elements
    flat = _InPlane.of(elements, candidate, plane, tolerance)
    j, i = _neighbours(flat)
    other = layer[candidate[i]] != layer[candidate[j]]
    j, i = j[other], i[other]
    inside = _centre_inside(flat, j, i)
    j, i = j[inside], i[inside]
    emits = elements.emission.max(axis=1) > 0
    covering = np.unique(np.stack([j, layer[candidate[i]], emits[candidate[i]]], axis=1), axis=0)
    layers = 1 + np.bincount(covering[:, 0], minlength=len(candidate))
    emitters = emits[candidate].astype(np.int64) + np.bincount(covering[:, 0], weights=covering[:, 2], minlength=len(candidate)).astype(np.int64)
    share = np.where(emitters > 0, np.where(emits[candidate], 1.0 / np.maximum(emitters, 1), 0.0), 1.0 / layers)
    area = elements.area.copy()
    area[candidate] *= share
    return replace(elements, area=area)


def _planes(elements: ElementSet, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) each element's plane (elements of one normal whose offsets along it lie within
    `tolerance` of the next) and (N,) its layer (its patch, numbered across surfaces)."""
    normal_key = np.round(elements.normal * 1e6).astype(np.int64)
    _, normal_group = np.unique(normal_key, axis=0, return_inverse=True)
    normal_group = normal_group.reshape(-1)
    offset = np.einsum("nd,nd->n", elements.position, elements.normal)
    # Planes: sort by (normal group, offset) and cut where the offset jumps by more than the tolerance.
    order = np.lexsort((offset, normal_group))
    jump = (np.diff(normal_group[order]) != 0) | (np.diff(offset[order]) > tolerance)
    plane = np.empty(len(elements), dtype=np.int64)
    plane[order] = np.concatenate([[0], np.cumsum(jump)])
    layer = elements.surface.astype(np.int64) * (int(elements.patch.max()) + 1) + elements.patch
    return plane, layer


@dataclass
class _InPlane:
    """Candidate elements in 2D coordinates of their planes: `centre` (M, 2) and `footprint`
    (M, K, 2); `plane` (M,) each one's plane; `cell_size` the side of the grid cells they are
    binned in (no smaller than the widest footprint, so a centre lies in its own cell or a
    neighbouring one of any footprint holding it)."""

    centre: np.ndarray
    footprint: np.ndarray
    plane: np.ndarray
    cell_size: float

    @classmethod
    def of(cls, elements: ElementSet, candidate: np.ndarray, plane: np.ndarray, tolerance: float) -> _InPlane:
        # 2D coordinates in each element's plane (the basis depends only on the normal group's normal).
        nrm = elements.normal[candidate]
        helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        e1 = np.cross(nrm, helper)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(nrm, e1)
        uv = np.stack([np.einsum("nd,nd->n", elements.position[candidate], e1), np.einsum("nd,nd->n", elements.position[candidate], e2)], axis=1)
        fp = elements.footprint[candidate]
        fp_uv = np.stack([np.einsum("nkd,nd->nk", fp, e1), np.einsum("nkd,nd->nk", fp, e2)], axis=2)  # (M, K, 2)
        extent = float((fp_uv.max(axis=1) - fp_uv.min(axis=1)).max())
        return cls(uv, fp_uv, plane[candidate], max(extent, tolerance, 1e-300))


def _neighbours(flat: _InPlane) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (j, i) of candidates in one plane whose grid cells touch: j's centre may lie in i's
    footprint."""
    uv, cand_plane = flat.centre, flat.plane
    cell = np.floor(uv / flat.cell_size).astype(np.int64)
    cell -= cell.min(axis=0) - 1
    span = int(cell.max()) + 2
    key = (cand_plane * span + cell[:, 0]) * span + cell[:, 1]
    by_key = np.argsort(key, kind="stable")
    sorted_key = key[by_key]
    receiver_parts, owner_parts = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            wanted = (cand_plane * span + cell[:, 0] + dx) * span + cell[:, 1] + dy
            start = np.searchsorted(sorted_key, wanted, side="left")
            stop = np.searchsorted(sorted_key, wanted, side="right")
            count = stop - start
            receiver_parts.append(np.repeat(np.arange(len(uv)), count))
            first = np.repeat(start - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
            owner_parts.append(by_key[first + np.arange(int(count.sum()))])
    j = np.concatenate(receiver_parts)  # element whose centre is tested
    i = np.concatenate(owner_parts)  # element whose footprint may hold it
    return j, i


def _centre_inside(flat: _InPlane, j: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Whether the centre of candidate j lies inside or on the footprint of candidate i, per pair."""
    # Centre of j inside or on footprint i (footprints are convex, padding edges have length 0): a
    # layer's footprints tile it, so a centre on one of their edges is covered by that layer, while
    # an adjacent patch's centre lies strictly inside its own footprint, off its neighbours'.
    poly = flat.footprint[i]
    edge = np.roll(poly, -1, axis=1) - poly
    rel = flat.centre[j][:, None, :] - poly
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]
    length = np.linalg.norm(edge, axis=2)
    margin = 1e-9 * flat.cell_size * length
    live = length > 0
    inside = (np.where(live, cross >= -margin, True).all(axis=1)) | (np.where(live, cross <= margin, True).all(axis=1))
    inside &= live.sum(axis=1) >= 3
    return inside
