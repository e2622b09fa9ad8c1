"""The light of each lightmap texel when the radiosity is solved on coarser elements.

Direct light (lamps, sky, emitting surfaces) is evaluated at every texel (direct.py), so shadows are
as sharp as the texels. Bounced light varies slowly and comes from the solve: each element's
irradiance from reflected light, F (B - E), is interpolated to the texels from the elements around
them that face the same way, lie on the same surface sheet and are in view (one ray each, so no
light leaks through a wall or past a contact line).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .direct import EmitterSet
from .receivers import Receivers
from .sampling import VPLSet
from .scene import Scene
from .visibility import Visibility

# Elements within this many spacings of a texel may give it their bounced light.
INTERPOLATION_RADIUS = 1.5
NEIGHBOURS = 8  # most elements a texel interpolates from
NORMAL_COS = 0.7  # an element whose normal is further than ~45 degrees from the texel's gives nothing
RECEIVERS_PER_CHUNK = 1 << 15  # texels whose candidates are gathered at once (bounds the temporaries)
MAX_EMITTER_PATCHES = 256  # emitting faces lit one by one; beyond (or textured), the emitting elements


@dataclass
class Stencil:
    """Interpolation weights from elements to receivers: entry k gives receiver rows[k] the share
    weights[k] of element cols[k]'s value; each receiver's weights sum to 1 (or it has none)."""

    rows: np.ndarray
    cols: np.ndarray
    weights: np.ndarray
    receivers: int
    orphans: int  # receivers that found no element to interpolate from

    def apply(self, values: np.ndarray) -> np.ndarray:
        out = np.zeros((self.receivers,) + values.shape[1:])
        np.add.at(out, self.rows, self.weights[:, None] * values[self.cols])
        return out


def _cell_keys(cells: np.ndarray) -> np.ndarray:
    return (cells[:, 0] * 2097152 + cells[:, 1]) * 2097152 + cells[:, 2]


def _candidates(positions: np.ndarray, sorted_keys: np.ndarray, order: np.ndarray, origin: np.ndarray,
                cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(receiver, element) pairs of elements in the 27 grid cells around each position."""
    base = np.floor((positions - origin) / cell).astype(np.int64)
    rows, cols = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                key = _cell_keys(base + np.array([dx, dy, dz]))
                start = np.searchsorted(sorted_keys, key, side="left")
                stop = np.searchsorted(sorted_keys, key, side="right")
                count = stop - start
                total = int(count.sum())
                if not total:
                    continue
                owner = np.repeat(np.arange(len(positions)), count)
                first = np.repeat(start - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
                rows.append(owner)
                cols.append(order[first + np.arange(total)])
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(rows), np.concatenate(cols)


def interpolation_stencil(receivers: Receivers, elements: VPLSet, spacing: float, visibility: Visibility | None) -> Stencil:
    """Weights that carry element values to the receivers: elements within INTERPOLATION_RADIUS
    spacings, facing within ~45 degrees of the receiver, off its tangent plane by at most half their
    distance (not a parallel sheet above or below), weighted by (1 - (d / R)^2)^2 times how well they
    face the same way, the NEIGHBOURS best, and of those the ones a ray reaches. A receiver left with
    none takes the nearest element facing its way within three radii, unseen or not."""
    radius = INTERPOLATION_RADIUS * spacing
    origin = elements.position.min(axis=0) - radius
    cells = np.floor((elements.position - origin) / radius).astype(np.int64)
    keys = _cell_keys(cells)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    lifted = visibility.lift(elements.position, elements.normal) if visibility is not None else None
    all_rows, all_cols, all_weights = [], [], []
    orphans = []
    for start in range(0, len(receivers), RECEIVERS_PER_CHUNK):
        stop = min(start + RECEIVERS_PER_CHUNK, len(receivers))
        position = receivers.position[start:stop]
        normal = receivers.normal[start:stop]
        rows, cols = _candidates(position, sorted_keys, order, origin, radius)
        offset = elements.position[cols] - position[rows]
        distance2 = np.einsum("kd,kd->k", offset, offset)
        facing = np.einsum("kd,kd->k", elements.normal[cols], normal[rows])
        height = np.abs(np.einsum("kd,kd->k", offset, normal[rows]))
        keep = (distance2 < radius * radius) & (facing > NORMAL_COS) & (height * height <= 0.25 * distance2 + 1e-6 * radius * radius)
        rows, cols, distance2, facing = rows[keep], cols[keep], distance2[keep], facing[keep]
        weight = (1.0 - distance2 / (radius * radius)) ** 2 * (facing - NORMAL_COS) / (1.0 - NORMAL_COS)
        # The NEIGHBOURS heaviest per receiver.
        by = np.lexsort((-weight, rows))
        rows, cols, weight = rows[by], cols[by], weight[by]
        rank = np.arange(len(rows)) - np.searchsorted(rows, rows)
        best = rank < NEIGHBOURS
        rows, cols, weight = rows[best], cols[best], weight[best]
        if visibility is not None and len(rows):
            ends = visibility.lift(position[rows], normal[rows])
            weight = weight * visibility.visible_lifted(ends, lifted[cols])
        total = np.bincount(rows, weights=weight, minlength=stop - start)
        lonely = np.flatnonzero(total <= 0)
        if len(lonely):
            near_rows, near_cols = _nearest_facing(position[lonely], normal[lonely], elements, 3.0 * radius)
            rows = np.concatenate([rows, lonely[near_rows]])
            cols = np.concatenate([cols, near_cols])
            weight = np.concatenate([weight, np.ones(len(near_rows))])
            total = np.bincount(rows, weights=weight, minlength=stop - start)
            orphans.append(int((total <= 0).sum()))
        live = weight > 0
        rows, cols, weight = rows[live], cols[live], weight[live]
        all_rows.append(start + rows)
        all_cols.append(cols)
        all_weights.append(weight / total[rows])
    return Stencil(np.concatenate(all_rows) if all_rows else np.zeros(0, dtype=np.int64),
                   np.concatenate(all_cols) if all_cols else np.zeros(0, dtype=np.int64),
                   np.concatenate(all_weights) if all_weights else np.zeros(0),
                   len(receivers), int(sum(orphans)))


def _nearest_facing(position: np.ndarray, normal: np.ndarray, elements: VPLSet, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the nearest element within `radius` whose normal faces its way: (row, element) pairs."""
    origin = elements.position.min(axis=0) - radius
    keys = _cell_keys(np.floor((elements.position - origin) / radius).astype(np.int64))
    order = np.argsort(keys, kind="stable")
    rows, cols = _candidates(position, keys[order], order, origin, radius)
    offset = elements.position[cols] - position[rows]
    distance2 = np.einsum("kd,kd->k", offset, offset)
    ok = (np.einsum("kd,kd->k", elements.normal[cols], normal[rows]) > 0) & (distance2 < radius * radius)
    rows, cols, distance2 = rows[ok], cols[ok], distance2[ok]
    by = np.lexsort((distance2, rows))
    rows, cols = rows[by], cols[by]
    first = np.concatenate([[True], rows[1:] != rows[:-1]]) if len(rows) else np.zeros(0, dtype=bool)
    return rows[first], cols[first]


def emitter_set(scene: Scene, elements: VPLSet) -> EmitterSet:
    """The scene's emitting surfaces as polygons for `direct.emitter_irradiance`: its emitting faces
    while there are at most MAX_EMITTER_PATCHES and none is textured, else the emitting elements'
    footprints, each with its own (textured) exitance."""
    polygons, counts, exitance, sides = [], [], [], []
    textured = False
    for surface in scene.surfaces:
        emits = np.flatnonzero(surface.emission.max(axis=1) > 0)
        textured |= bool((surface.emission_texture[emits] >= 0).any())
        corners = surface.patch_corners[emits]
        is_tri = corners[:, 3] < 0
        idx = np.where(is_tri[:, None], np.concatenate([corners[:, :3], corners[:, :1]], axis=1), corners)
        polygons.append(surface.positions[idx])
        counts.append(np.where(is_tri, 3, 4))
        exitance.append(surface.emission[emits])
        sides.append(np.full(len(emits), surface.emission_sides))
    polygons = np.concatenate(polygons) if polygons else np.zeros((0, 4, 3))
    if textured or len(polygons) > MAX_EMITTER_PATCHES:
        emits = np.flatnonzero(elements.emission.max(axis=1) > 0)
        fp = elements.footprint[emits]
        padding = np.all(fp == fp[:, :1], axis=2)
        padding[:, :3] = False
        count = np.where((~padding).all(axis=1), fp.shape[1], np.argmax(padding, axis=1))
        side_of = np.array([s.emission_sides for s in scene.surfaces])
        return _with_normals(fp, count, elements.emission[emits], side_of[elements.surface[emits]])
    return _with_normals(polygons, np.concatenate(counts), np.concatenate(exitance), np.concatenate(sides))


def _with_normals(polygons: np.ndarray, counts: np.ndarray, exitance: np.ndarray, sides: np.ndarray) -> EmitterSet:
    rolled = np.roll(polygons, -1, axis=1)
    vector_area = 0.5 * np.cross(polygons, rolled).sum(axis=1)
    area = np.linalg.norm(vector_area, axis=1)
    normal = vector_area / np.where(area > 0, area, 1.0)[:, None]
    keep = area > 0
    return EmitterSet(polygons[keep], counts[keep], exitance[keep], normal[keep], area[keep], sides[keep])
