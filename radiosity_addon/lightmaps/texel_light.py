"""The light of each lightmap texel when the radiosity is solved on coarser elements.

Direct light (lamps, sky, emitting surfaces) is evaluated at every texel (direct.py), so shadows are
as sharp as the texels. Bounced light varies slowly and comes from the solve: each element's
irradiance from reflected light, F (B - E), is interpolated to the texels from the elements around
them that face the same way, lie on the same surface sheet, are in view (one ray each, so no
light leaks through a wall or past a contact line) and see the same surroundings (`view_distances`:
not the open floor beside a table for a texel under it). A texel with too little such support (on an
object smaller than the spacing, a column or a chair leg, whose few elements face every way; under a
table or a chair seat; beside a contact) gathers instead: GATHER_RAYS cosine rays, each taking the
reflected radiosity B - E of the element facing it nearest to where it lands (of those in view of it, where any is).
Both are fixed weights on the elements' values, computed once, so the texels follow the solve at
the cost of two sparse products (the bake's previews use that); the gathering texels' noise is
filtered in texel space after (smoothing.py).
"""
from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..elements.sampling import ElementSet
from ..geometry import tangent_frame
from ..scene import Lamp
from ..solvers.blocks import run_blocks
from ..transport.direct import EmitterSet, ReceivingPoints, emitter_irradiance, lamp_irradiance, sky_irradiance
from ..transport.visibility import Visibility
from .hot_elements import texel_rays
from .receivers import Receivers
from .stencil import Stencil

# Elements within this many spacings of a texel may give it their bounced light.
INTERPOLATION_RADIUS = 1.5
NEIGHBOURS = 8  # most elements a texel interpolates from
NORMAL_COS = 0.7  # an element whose normal is further than ~45 degrees from the texel's gives nothing
RECEIVERS_PER_CHUNK = 1 << 15  # texels whose candidates are gathered at once (bounds the temporaries)
TEXELS_PER_JOB = 1 << 14  # texels lit by one task (a thread's, or a cluster worker's, unit of work)
CANDIDATES_PER_CHUNK = 1 << 22  # (texel, element) candidate pairs at once, at most (about 300 MB of temporaries)
SUPPORT = 0.5  # a texel whose in-view neighbours weigh less than this (one element in the same plane weighs 1) gathers
GATHER_RAYS = 32  # rays a gathering texel casts
# An element gives a texel its bounced light only where the two see the same surroundings: their
# distances to the first surface along the normal and four directions VIEW_TILT from it
# (`view_distances`) agree within VIEW_AGREEMENT of the nearer (or of the interpolation radius,
# whichever is larger). Under a table or beside a contact the texel's are short and the open
# floor's long, so the lit elements beside a shadow do not brighten it.
VIEW_TILT = np.pi / 3
VIEW_AGREEMENT = 0.5
LANDING_TRIES = 8  # elements a gathering ray tries after its pick, nearest first, for one its landing point sees


def _cell_keys(cells: np.ndarray) -> np.ndarray:
    return (cells[:, 0] * 2097152 + cells[:, 1]) * 2097152 + cells[:, 2]


NEAR_CELLS = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)])  # 27 cells about one
BLOCK_CELLS = np.array([(dx, dy, dz) for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)])  # 2 x 2 x 2 cells from one


def _candidates(positions: np.ndarray, sorted_keys: np.ndarray, order: np.ndarray, origin: np.ndarray,
                cell: float, cells: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(receiver, element) pairs of elements in the 27 grid cells around each position (or in
    `cells`, (N, K, 3) the cells to look in for each position)."""
    if cells is None:
        cells = np.floor((positions - origin) / cell).astype(np.int64)[:, None] + NEAR_CELLS
    rows, cols = [], []
    for k in range(cells.shape[1]):
        key = _cell_keys(cells[:, k])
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


def _element_grid(elements: ElementSet, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted cell keys, the element order they sort, and the grid's origin, for `_candidates`."""
    origin = elements.position.min(axis=0) - cell
    keys = _cell_keys(np.floor((elements.position - origin) / cell).astype(np.int64))
    order = np.argsort(keys, kind="stable")
    return keys[order], order, origin


def view_distances(tracer: Visibility, position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(M, 5) distances from each point to the first surface along its `normal` and four directions
    VIEW_TILT from it (two in each of its tangent directions); a ray that meets nothing counts as
    twice the scene's size."""
    u, v = tangent_frame(normal)
    tilted = [np.cos(VIEW_TILT) * normal + np.sin(VIEW_TILT) * sign * t for t in (u, v) for sign in (1.0, -1.0)]
    return np.stack([tracer.first_hits(position, normal, d)[2] for d in [normal] + tilted], axis=1)


def same_surroundings(mine: np.ndarray, theirs: np.ndarray, radius: float) -> np.ndarray:
    """(K,) whether each pair's view distances (K, 5) agree (VIEW_AGREEMENT)."""
    return np.all(np.abs(mine - theirs) <= VIEW_AGREEMENT * np.maximum(np.minimum(mine, theirs), radius), axis=1)


def interpolation_stencil(receivers: Receivers, elements: ElementSet, spacing: float, visibility: Visibility | None,
                          support: float = SUPPORT, views: tuple[Visibility, np.ndarray] | None = None
                          ) -> tuple[Stencil, np.ndarray]:
    """Weights that carry element values to the receivers: elements within INTERPOLATION_RADIUS
    spacings, facing within ~45 degrees of the receiver, off its tangent plane by at most half their
    distance (not a parallel sheet above or below), weighted by (1 - (d / R)^2)^2 times how well they
    face the same way, the NEIGHBOURS best (and any tied with the last), and of those the ones a ray reaches
    and, given `views` (a tracer of every triangle and the elements' `view_distances`), that see the
    same surroundings. Also returns the
    receivers whose weights sum to less than `support` (to gather instead; `gather_stencil`); their
    rows are left out of the stencil."""
    radius = INTERPOLATION_RADIUS * spacing
    sorted_keys, order, origin = _element_grid(elements, radius)
    lifted = visibility.lift(elements.position, elements.normal) if visibility is not None else None
    per_cell = max(1.0, len(elements) / max(len(np.unique(sorted_keys)), 1))
    chunk = int(max(1024, min(RECEIVERS_PER_CHUNK, CANDIDATES_PER_CHUNK / (27 * per_cell))))
    all_rows, all_cols, all_weights, weak = [], [], [], []
    for start in range(0, len(receivers), chunk):
        stop = min(start + chunk, len(receivers))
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
        # Neighbours tied with the last one kept are kept too (on a regular grid, which of equals
        # survived a cut would depend on rounding).
        cut = np.full(stop - start, -np.inf)
        cut[rows[rank == NEIGHBOURS - 1]] = weight[rank == NEIGHBOURS - 1]
        best = (rank < NEIGHBOURS) | (weight >= cut[rows] * (1.0 - 1e-9))
        rows, cols, weight = rows[best], cols[best], weight[best]
        if visibility is not None and len(rows):
            ends = visibility.lift(position[rows], normal[rows])
            weight = weight * visibility.visible_lifted(ends, lifted[cols])
        if views is not None and len(rows):
            tracer, element_views = views
            weight = weight * same_surroundings(view_distances(tracer, position, normal)[rows], element_views[cols], radius)
        total = np.bincount(rows, weights=weight, minlength=stop - start)
        strong = total >= support
        live = (weight > 0) & strong[rows]
        rows, cols, weight = rows[live], cols[live], weight[live]
        all_rows.append(start + rows)
        all_cols.append(cols)
        all_weights.append(weight / total[rows])
        weak.append(start + np.flatnonzero(~strong))
    stencil = Stencil(np.concatenate(all_rows) if all_rows else np.zeros(0, dtype=np.int64),
                      np.concatenate(all_cols) if all_cols else np.zeros(0, dtype=np.int64),
                      np.concatenate(all_weights) if all_weights else np.zeros(0), len(receivers))
    return stencil, np.concatenate(weak) if weak else np.zeros(0, dtype=np.int64)


def gather_stencil(receivers: Receivers, rows: np.ndarray, elements: ElementSet, spacing: float, tracer: Visibility) -> Stencil:
    """Weights by which each receiver in `rows` gathers the elements' reflected radiosity: GATHER_RAYS
    cosine rays about its shading normal (stratified, rotated by the receiver's own offsets), each giving 1 /
    GATHER_RAYS of the value of the element nearest to where it lands among those within an
    interpolation radius that face back along it, those facing the way of the side it meets first
    (`nearest_facing_back`), of those the landing point sees (`_in_view_of_landing`); a ray that escapes or finds none gives nothing
    (the sky is direct light). The irradiance gathered is then sum(weights x B) (radiosity leaving
    a Lambertian surface as seen along a ray, pi L, over the cosine-weighted rays). `tracer` traces
    every triangle of the scene."""
    count = len(rows)
    if not count:
        return Stencil(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), len(receivers))
    k = np.arange(GATHER_RAYS)
    rotation = receivers.rotation[rows]
    r = np.sqrt(np.mod((k + 0.5) / GATHER_RAYS + rotation[:, :1], 1.0))
    phi = 2.0 * np.pi * np.mod(k * 0.6180339887 + rotation[:, 1:], 1.0)
    shading = receivers.shading[rows]
    u, v = tangent_frame(shading)
    directions = ((r * np.cos(phi))[..., None] * u[:, None] + (r * np.sin(phi))[..., None] * v[:, None]
                  + np.sqrt(np.clip(1.0 - r * r, 0.0, None))[..., None] * shading[:, None]).reshape(-1, 3)
    lift = np.repeat(receivers.normal[rows], GATHER_RAYS, axis=0)
    above = np.einsum("kd,kd->k", directions, lift) > 0  # rays into the surface itself meet it
    origins = np.repeat(receivers.position[rows], GATHER_RAYS, axis=0)
    prim, front, distance = tracer.first_hits(origins, lift, directions)
    hit = np.flatnonzero(above & (prim >= 0))
    points = origins[hit] + distance[hit, None] * directions[hit]
    sides = tracer.side_normals(prim[hit], front[hit])
    radius = INTERPOLATION_RADIUS * spacing
    ray, cols = nearest_facing_back(points, directions[hit], elements, radius, sides)
    cols = _in_view_of_landing(points, directions[hit], sides, elements, radius, tracer, ray, cols)
    ray, cols = ray[cols >= 0], cols[cols >= 0]
    return Stencil(rows[hit[ray] // GATHER_RAYS], cols, np.full(len(cols), 1.0 / GATHER_RAYS), len(receivers))


def _in_view_of_landing(points: np.ndarray, directions: np.ndarray, sides: np.ndarray, elements: ElementSet, radius: float,
                        tracer: Visibility, ray: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The picks `cols` of the rays `ray` (landing at `points` along `directions` on the sides `sides`),
    each replaced, where the landing point cannot see it (an element across the foot of a wall, on
    the sunlit outside of a room's wall), by the nearest it can see of the next LANDING_TRIES within
    `radius` facing back (`nearest_facing_back`'s order), or -1 where it sees none of them. A
    stand-in (a merged element, whose point may lie off every face it stands for) counts as seen.
    The landing point lies up to a ray offset past the surface (first_hits counts the origin's lift
    along the ray), so it is lifted twice. The candidates are tried in rounds, the next of each ray
    still without one, so a ray costs as many visibility tests as it takes to find one."""
    start = tracer.lift(points + tracer.offset * tracer.diagonal * sides, sides)
    ends = tracer.lift(elements.position, elements.normal)
    exact = np.flatnonzero(~elements.stand_in[cols])
    unseen = exact[~tracer.visible_lifted(start[ray[exact]], ends[cols[exact]])]
    if not len(unseen):
        return cols
    cols = cols.copy()
    sorted_keys, order, origin = _element_grid(elements, radius)
    per_cell = max(1.0, len(elements) / max(len(np.unique(sorted_keys)), 1))
    chunk = int(max(1024, CANDIDATES_PER_CHUNK / (27 * per_cell)))
    for first in range(0, len(unseen), chunk):
        picks = unseen[first:first + chunk]
        rays = ray[picks]
        pair_ray, pair_col = _candidates(points[rays], sorted_keys, order, origin, radius)
        other = pair_col != cols[picks][pair_ray]  # the pick itself was tried
        by, col, _, _ = _ranked(points[rays], directions[rays], elements, radius, (pair_ray[other], pair_col[other]), sides[rays])
        rank = np.arange(len(by)) - np.searchsorted(by, by)
        found = np.full(len(picks), -1)
        for k in range(LANDING_TRIES):
            tried = np.flatnonzero((rank == k) & (found[by] < 0))
            if not len(tried):
                break
            seen = elements.stand_in[col[tried]].copy()
            tested = np.flatnonzero(~seen)
            seen[tested] = tracer.visible_lifted(start[rays[by[tried[tested]]]], ends[col[tried[tested]]])
            found[by[tried[seen]]] = col[tried[seen]]
        cols[picks] = found
    return cols


def nearest_facing_back(points: np.ndarray, directions: np.ndarray, elements: ElementSet, radius: float,
                        sides: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """For rays landing at `points` along `directions`: (ray, element) pairs of the nearest element
    within `radius` facing back along each ray (the lowest-numbered of equals), in chunks of at most
    CANDIDATES_PER_CHUNK candidate pairs. Given `sides` (M, 3), the unit normal of the side each ray
    meets, the elements facing within ~45 degrees of it (NORMAL_COS) come first: the nearest of
    them, else the nearest of the rest. A ray landing on the back of a thin wall then takes the light
    of that side (its back sheet's) before that of another surface nearby, which may face the ray
    too but lies in the light of its own side (a courtyard's sun seen from under an arcade).
    Each point looks first in the 2 x 2 x 2 grid cells of that size nearest it, which hold every
    element closer than its distance to their border; a point whose nearest there is not that close
    (or, given `sides`, not facing its side's way) looks in all 27 cells around it."""
    sorted_keys, order, origin = _element_grid(elements, radius)
    per_cell = max(1.0, len(elements) / max(len(np.unique(sorted_keys)), 1))
    chunk = int(max(1024, CANDIDATES_PER_CHUNK / (27 * per_cell)))
    rays, picks = [], []
    for start in range(0, len(points), chunk):
        at, towards = points[start:start + chunk], directions[start:start + chunk]
        scaled = (at - origin) / radius
        base = np.floor(scaled)
        below = scaled - base < 0.5  # the block reaches one cell down on this axis, else one up
        block = (base - below).astype(np.int64)[:, None] + BLOCK_CELLS
        clear = radius * np.min(np.maximum(scaled - base, 1.0 - (scaled - base)), axis=1)  # to the block's border
        side = None if sides is None else sides[start:start + chunk]
        ray, cols, distance2, matched = _nearest_of(at, towards, elements, radius,
                                                    _candidates(at, sorted_keys, order, origin, radius, block), side)
        sure = (distance2 < (clear[ray] * (1.0 - 1e-9)) ** 2) & matched
        ray, cols = ray[sure], cols[sure]
        again = np.setdiff1d(np.arange(len(at)), ray)
        if len(again):
            far, far_cols, _, _ = _nearest_of(at[again], towards[again], elements, radius,
                                              _candidates(at[again], sorted_keys, order, origin, radius),
                                              None if side is None else side[again])
            ray, cols = np.concatenate([ray, again[far]]), np.concatenate([cols, far_cols])
            by = np.argsort(ray, kind="stable")
            ray, cols = ray[by], cols[by]
        rays.append(start + ray)
        picks.append(cols)
    empty = np.zeros(0, dtype=np.int64)
    return (np.concatenate(rays), np.concatenate(picks)) if rays else (empty, empty)


def _nearest_of(points: np.ndarray, directions: np.ndarray, elements: ElementSet, radius: float,
                candidates: tuple[np.ndarray, np.ndarray], sides: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Of the (ray, element) `candidates`, each ray's nearest element within `radius` facing back
    along it (the lowest-numbered of equals), given `sides` those facing the way of the side the ray
    meets first (`nearest_facing_back`): (ray, element, squared distance, whether it faces that
    way), by ray. `_ranked`'s first of each ray, by a minimum over each ray's candidates (sorting
    them all took most of a gathering texel's time where elements crowd)."""
    ray, cols, distance2, matched = _facing_back(points, directions, elements, radius, candidates, sides)
    if not len(ray):
        return ray, cols, distance2, matched
    by = np.argsort(ray, kind="stable")
    ray, cols, distance2, matched = ray[by], cols[by], distance2[by], matched[by]
    starts = np.flatnonzero(np.concatenate([[True], ray[1:] != ray[:-1]]))
    owner = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(ray))))
    score = np.where(matched, distance2, distance2 + 4.0 * radius * radius)  # every match before the rest
    tied = score == np.minimum.reduceat(score, starts)[owner]
    lowest = np.minimum.reduceat(np.where(tied, cols, np.iinfo(np.int64).max), starts)
    first = np.flatnonzero(tied & (cols == lowest[owner]))  # an element is in one cell: once per ray
    return ray[first], cols[first], distance2[first], matched[first]


def _ranked(points: np.ndarray, directions: np.ndarray, elements: ElementSet, radius: float,
            candidates: tuple[np.ndarray, np.ndarray], sides: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The (ray, element) `candidates` within `radius` facing back along their ray (`_facing_back`),
    by ray and, for each, nearest first (the lowest-numbered of equals), given `sides` those facing
    the way of the side the ray meets first before the rest."""
    ray, cols, distance2, matched = _facing_back(points, directions, elements, radius, candidates, sides)
    by = np.lexsort((cols, distance2, ~matched, ray))
    return ray[by], cols[by], distance2[by], matched[by]


def _facing_back(points: np.ndarray, directions: np.ndarray, elements: ElementSet, radius: float,
                 candidates: tuple[np.ndarray, np.ndarray], sides: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The (ray, element) `candidates` within `radius` of the ray's landing point and facing back
    along it: (ray, element, squared distance, whether it faces within ~45 degrees of the ray's
    side, NORMAL_COS; all do without `sides`)."""
    ray, cols = candidates
    offset = elements.position[cols] - points[ray]
    distance2 = np.einsum("kd,kd->k", offset, offset)
    keep = (np.einsum("kd,kd->k", elements.normal[cols], directions[ray]) < 0) & (distance2 < radius * radius)
    ray, cols, distance2 = ray[keep], cols[keep], distance2[keep]
    matched = (np.ones(len(ray), dtype=bool) if sides is None
               else np.einsum("kd,kd->k", elements.normal[cols], sides[ray]) > NORMAL_COS)
    return ray, cols, distance2, matched


@dataclass
class TexelJob:
    """Everything a chunk of texels needs to take its light, as plain arrays (it pickles, so a
    cluster ships it to each worker once): the lights, the solve's elements, and the triangles
    the rays test. blockers: triangles that can block a segment between two surface points (None:
    occlusion is off); shadowing: those that can shadow lamps and the sky (None: none can); every
    triangle of the scene for the gathering rays; diagonal: the scene's size, which sets the rays'
    offsets; hot: the elements that light the texels by their rays (hot_elements.py). The tracers
    built from them (`tracers`) stay with this copy of the job: the bake hands in its own, a cluster
    worker builds them once for every chunk it lights (Embree scenes never pickle)."""

    lamps: list[Lamp]
    sky: np.ndarray
    emitters: EmitterSet
    elements: ElementSet
    spacing: float
    blockers: np.ndarray | None
    shadowing: np.ndarray | None
    triangles: np.ndarray
    diagonal: float
    hot: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # elements lighting texels by their rays
    token: str = field(default_factory=lambda: uuid.uuid4().hex)
    built: tuple[Visibility | None, Visibility | None, Visibility] | None = field(default=None, repr=False,
                                                                                  compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False, compare=False)
    _element_views: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        return {**self.__dict__, "built": None, "_lock": None, "_element_views": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _lock=threading.Lock())

    def views(self) -> tuple[Visibility, np.ndarray]:
        """The tracer of every triangle and the elements' view distances, computed on first use by this copy."""
        tracer = self.tracers()[2]
        with self._lock:
            if self._element_views is None:
                self._element_views = view_distances(tracer, self.elements.position, self.elements.normal)
            return tracer, self._element_views

    def tracers(self) -> tuple[Visibility | None, Visibility | None, Visibility]:
        """The blockers', shadowing and every triangle's tracers, built on first use by this copy."""
        with self._lock:
            if self.built is None:
                self.built = tuple(None if t is None or not len(t) else Visibility(t, self.diagonal)
                                   for t in (self.blockers, self.shadowing)) + (Visibility(self.triangles, self.diagonal),)
            return self.built


@dataclass
class TexelLight:
    """What a chunk of texels takes: (R, 3) direct irradiance, its rows of the interpolation
    and gathering stencils, and its light from each hot element it sees (hot_elements.texel_rays;
    rows numbered within the chunk)."""

    direct: np.ndarray
    stencil: Stencil
    gathering: Stencil
    hot: Stencil


def direct_light(lamps: list[Lamp], sky: np.ndarray, emitters: EmitterSet, at: ReceivingPoints,
                 visibility: Visibility | None, shadowing: Visibility | None) -> np.ndarray:
    """(N, 3) irradiance at the points from the lamps (seeded by their place in the scene's list),
    the sky and the emitting surfaces."""
    incoming = np.zeros((len(at.points), 3))
    for number, lamp in enumerate(lamps):
        if lamp.power > 0:
            incoming += lamp_irradiance(lamp, at, shadowing, seed=number)
    if sky.max() > 0:
        incoming += sky_irradiance(sky, at, shadowing)
    if len(emitters):
        incoming += emitter_irradiance(emitters, at, visibility)
    return incoming


def light_texels(job: TexelJob, receivers: Receivers) -> TexelLight:
    """A chunk of texels' direct light and their stencils onto the elements. The same texel gets
    the same answer in whatever chunk and process it is computed."""
    visibility, shadowing, tracer = job.tracers()
    at = ReceivingPoints(receivers.position, receivers.shading, receivers.normal)
    direct = direct_light(job.lamps, job.sky, job.emitters, at, visibility, shadowing)
    stencil, weak = interpolation_stencil(receivers, job.elements, job.spacing, visibility, views=job.views())
    hot = texel_rays(receivers.position, receivers.shading, receivers.normal, job.elements, job.hot, visibility)
    return TexelLight(direct, stencil, gather_stencil(receivers, weak, job.elements, job.spacing, tracer), hot)


# How texel chunks get lit: runner(job, chunks, progress(share done), should_cancel()) -> one
# TexelLight per chunk, in order. The bake's own runs them in threads (`local_texel_runner`); a
# cluster's (cluster.py) on the workers of a Dask scheduler.
TexelRunner = Callable[[TexelJob, list[Receivers], Callable[[float], None], Callable[[], bool] | None], list[TexelLight]]


def local_texel_runner(job: TexelJob, chunks: list[Receivers], progress: Callable[[float], None],
                       should_cancel: Callable[[], bool] | None) -> list[TexelLight]:
    """Light the chunks in one thread per CPU (Embree and numpy release the GIL)."""
    parts: dict[int, TexelLight] = {}

    def task(k: int) -> None:
        parts[k] = light_texels(job, chunks[k])

    run_blocks([lambda k=k: task(k) for k in range(len(chunks))], 0, progress, should_cancel,
               sizes=[len(chunk.position) for chunk in chunks])
    return [parts[k] for k in range(len(chunks))]


def merged(parts: list[TexelLight], rows: list[np.ndarray], count: int) -> TexelLight:
    """Chunks' results (chunk k's row r is texel rows[k][r]) as one result over `count` texels."""
    def stencils(which: str) -> Stencil:
        items = [getattr(p, which) for p in parts]
        return Stencil(np.concatenate([of[st.rows] for st, of in zip(items, rows)]) if items else np.zeros(0, dtype=np.int64),
                       np.concatenate([st.cols for st in items]) if items else np.zeros(0, dtype=np.int64),
                       np.concatenate([st.weights for st in items]) if items else np.zeros(0), count)
    direct = np.zeros((count, 3))
    for part, of in zip(parts, rows):
        direct[of] = part.direct
    return TexelLight(direct, stencils("stencil"), stencils("gathering"), stencils("hot"))
