"""What a stand-in element (a merged element of a detailed mesh: its square footprint only stands in
for its area, elements/merging.py) takes from the texels it covers.

A stand-in stands where its triangles' area is centred and faces along their mean normal: on a
column, an arcade or a cornice that point may lie inside the stone or under an overhang, and one
point and one normal say little of what its pieces see or of the light they take. Once every
texel is lit, each stand-in takes from the texels it is the nearest element of (on its own surface,
facing its way, within INTERPOLATION_RADIUS spacings: the fine grid restricted to the coarse one, as
in a two-grid solve):
- its direct light, their mean (`restricted_light`);
- the form factors it receives by, measured by rays (`measured_factors`): GATHER_RAYS cosine rays
  from each of up to TEXELS_PER_STAND_IN of its texels, each ray giving its share to the element
  nearest to where it lands (texel_light.gather_stencil, as gathering texels take their light). Its
  row of factors then covers what its surface sees, every direction that meets the scene and none
  that escapes, as the analytic kernel between two points cannot.
Its texels inside a closed object (a floor's under a column's foot) are left out where it keeps
others: rays land only on its open part, so it stands for that part's light and rays
(`StandInTexels.open_parts`), as an exact element keeps its footprint's open part.
A stand-in no texel is nearest to (a back sheet's, whose side has no lightmap) takes its direct
light at the centres of the faces nearest to it (`FacePoints`: its own point may lie off them,
inside a lampshade nearer the bulb than any of its faces), and casts the same rays from its own
point (`_with_own_points`).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..elements.sampling import ElementSet
from ..solvers.blocks import run_blocks
from ..solvers.kernel import MeasuredFactors
from ..transport.visibility import Visibility
from .receivers import Receivers
from .stencil import Stencil
from .texel_light import INTERPOLATION_RADIUS, gather_stencil, nearest_facing_back

TEXELS_PER_STAND_IN = 32  # texels whose rays measure a stand-in's factors: GATHER_RAYS each, 1024 rays in all
TEXELS_PER_BLOCK = 512  # texels whose rays one thread casts at a time: blocks of about 0.1 s, whose pace the bar follows


@dataclass
class StandInTexels:
    """(texel, element) pairs: each texel of a stand-in's surface and the stand-in it is nearest to."""

    texel: np.ndarray
    element: np.ndarray

    @classmethod
    def of(cls, receivers: Receivers, elements: ElementSet, spacing: float, tracer: Visibility | None = None) -> StandInTexels:
        """Given `tracer` (every triangle of the scene), a stand-in's texels inside a closed object
        (`Visibility.enclosed`: a floor's under a column's foot) are left out of it wherever it keeps
        one outside: a ray can only land on its open part, so the light it stands for, and the rows
        its texels measure, are the open part's (as `Footprints` keeps an element's open part)."""
        stand_in = elements.stand_in
        texels, picks = [], []
        for surface in np.unique(elements.surface[stand_in]):
            own = np.flatnonzero(stand_in & (elements.surface == surface))
            on = np.flatnonzero(receivers.surface == surface)
            if not len(on):
                continue
            # the element nearest each texel among those facing its way: facing back along its inward normal
            texel, pick = nearest_facing_back(receivers.position[on], -receivers.normal[on], elements.select(own),
                                              INTERPOLATION_RADIUS * spacing)
            texels.append(on[texel])
            picks.append(own[pick])
        empty = np.zeros(0, dtype=np.int64)
        covered = cls(np.concatenate(texels) if texels else empty, np.concatenate(picks) if picks else empty)
        return covered if tracer is None else covered.open_parts(receivers, tracer)

    def open_parts(self, receivers: Receivers, tracer: Visibility) -> StandInTexels:
        """The pairs without the texels inside a closed object, of the stand-ins keeping one outside."""
        inside = tracer.enclosed(receivers.position[self.texel], receivers.normal[self.texel])
        count = int(self.element.max(initial=-1)) + 1
        keeps_one = np.bincount(self.element[~inside], minlength=count) > 0
        kept = ~inside | ~keeps_one[self.element]
        return StandInTexels(self.texel[kept], self.element[kept])


def restricted_light(irradiance: np.ndarray, texel_light: np.ndarray, covered: StandInTexels) -> np.ndarray:
    """The elements' direct light (N, 3), each stand-in's the mean of its texels' (`texel_light`);
    stand-ins nearest to no texel keep their own."""
    return _means(irradiance, covered.element, texel_light[covered.texel], np.ones(len(covered.element)))


def _means(irradiance: np.ndarray, element: np.ndarray, light: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The elements' direct light (N, 3), each element in `element` (one per row of `light`) taking
    the `weight`-weighted mean of its rows; the others keep their own."""
    if not len(element):
        return irradiance
    total = np.bincount(element, weights=weight, minlength=len(irradiance))
    summed = np.stack([np.bincount(element, weights=weight * light[:, c], minlength=len(irradiance))
                       for c in range(irradiance.shape[1])], axis=1)
    out = irradiance.copy()
    lit = total > 0
    out[lit] = summed[lit] / total[lit, None]
    return out


def _evenly_spread(element: np.ndarray, most: int) -> np.ndarray:
    """Of rows sorted by `element`, whether each is taken: up to `most` of each element's, rank k of
    n taken where it is the nearest to one of `most` evenly spaced places among them."""
    if not len(element):
        return np.zeros(0, dtype=bool)
    runs = np.bincount(element)[element]
    rank = np.arange(len(element)) - np.searchsorted(element, element, side="left")
    taken = min(most, int(runs.max()))
    wanted = np.floor((np.arange(taken)[None, :] + 0.5) * runs[:, None] / taken).astype(np.int64)
    return (wanted == rank[:, None]).any(axis=1)


FACE_POINTS = 64  # faces whose centres give a stand-in no texel covers its direct light


@dataclass
class FacePoints:
    """For the stand-ins no texel covers (a back sheet's, whose side has no lightmap): the centres of
    the faces nearest them (up to FACE_POINTS each, evenly spread over them in the faces' order),
    their normals, areas and stand-in. A stand-in's own point may lie off its faces (inside a
    lampshade, nearer the bulb than any of its faces), so its direct light is taken there, as a
    covered stand-in's is at its texels."""

    position: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    element: np.ndarray

    @classmethod
    def of(cls, triangles: np.ndarray, triangle_surface: np.ndarray, elements: ElementSet, covered: StandInTexels,
           spacing: float) -> FacePoints:
        """`triangles` (T, 3, 3) every surface's, `triangle_surface` (T,) the surface of each."""
        alone = elements.stand_in & (elements.area > 0)
        alone[covered.element] = False
        empty = np.zeros(0, dtype=np.int64)
        found = [], [], [], []
        for surface in np.unique(elements.surface[alone]):
            own = np.flatnonzero(elements.stand_in & (elements.surface == surface))
            corners = triangles[triangle_surface == surface]
            cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
            twice = np.linalg.norm(cross, axis=1)
            live = twice > 0
            corners, cross, twice = corners[live], cross[live], twice[live]
            centre, normal = corners.mean(axis=1), cross / twice[:, None]
            face, pick = nearest_facing_back(centre, -normal, elements.select(own), INTERPOLATION_RADIUS * spacing)
            element = own[pick]
            keep = alone[element]
            face, element = face[keep], element[keep]
            by = np.lexsort((face, element))
            face, element = face[by], element[by]
            chosen = _evenly_spread(element, FACE_POINTS)
            for part, values in zip(found, (centre[face[chosen]], normal[face[chosen]], 0.5 * twice[face[chosen]],
                                            element[chosen])):
                part.append(values)
        if not found[0]:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), empty)
        return cls(*(np.concatenate(part) for part in found))

    def restricted(self, irradiance: np.ndarray, face_light: np.ndarray) -> np.ndarray:
        """The elements' direct light (N, 3), each of these stand-ins' the area-weighted mean of its
        faces' (`face_light`, one row a point)."""
        return _means(irradiance, self.element, face_light, self.area)


def _with_own_points(receivers: Receivers, covered: StandInTexels, elements: ElementSet,
                     seed: int = 0) -> tuple[Receivers, StandInTexels]:
    """The texels and the stand-ins they cover, with TEXELS_PER_STAND_IN receivers appended at the
    own point of each stand-in no texel covers, facing its way, each with its own ray offsets (so
    their rays spread over the hemisphere as those of as many texels do)."""
    alone = elements.stand_in & (elements.area > 0)
    alone[covered.element] = False
    at = np.repeat(np.flatnonzero(alone), TEXELS_PER_STAND_IN)
    if not len(at):
        return receivers, covered
    count = len(at)
    extra = Receivers(position=elements.position[at], normal=elements.normal[at], shading=elements.normal[at],
                      surface=elements.surface[at], patch=elements.patch[at], texel=np.full(count, -1, dtype=np.int64),
                      reflectance=elements.reflectance[at], emission=elements.emission[at],
                      rotation=np.random.default_rng(seed).random((count, 2)))
    return (Receivers.concatenate([receivers, extra]),
            StandInTexels(np.concatenate([covered.texel, len(receivers) + np.arange(count)]),
                          np.concatenate([covered.element, at])))


def measured_factors(receivers: Receivers, covered: StandInTexels, elements: ElementSet, spacing: float,
                     tracer: Visibility, should_cancel: Callable[[], bool] | None = None,
                     progress: Callable[[float], None] | None = None) -> MeasuredFactors | None:
    """The stand-ins' factors measured by their texels' rays (see the module's docstring): up to
    TEXELS_PER_STAND_IN texels of each, evenly spread over its texels in their lightmap order.
    A stand-in no texel covers casts as many rays from its own point (the module's docstring).
    `tracer` traces every triangle of the scene; `progress(share done)` follows the rays' blocks.
    None when there is no stand-in."""
    receivers, covered = _with_own_points(receivers, covered, elements)
    if not len(covered.element):
        return None
    by = np.lexsort((covered.texel, covered.element))
    element, texel = covered.element[by], covered.texel[by]
    chosen = _evenly_spread(element, TEXELS_PER_STAND_IN)
    element, texel = element[chosen], texel[chosen]
    # rays land on elements with an open footprint (one wholly inside a closed object delivers nothing)
    landing = np.flatnonzero(elements.area > 0)
    open_elements = elements.select(landing)
    parts: dict[int, Stencil] = {}

    def cast(k: int, rows: np.ndarray) -> None:
        parts[k] = gather_stencil(receivers, rows, open_elements, spacing, tracer)

    blocks = [texel[first:first + TEXELS_PER_BLOCK] for first in range(0, len(texel), TEXELS_PER_BLOCK)]
    run_blocks([lambda k=k, rows=rows: cast(k, rows) for k, rows in enumerate(blocks)], 0, progress, should_cancel,
               sizes=[len(rows) for rows in blocks])
    hit = np.concatenate([parts[k].rows for k in range(len(blocks))])  # receiver (texel) numbers
    cols = landing[np.concatenate([parts[k].cols for k in range(len(blocks))])]
    weights = np.concatenate([parts[k].weights for k in range(len(blocks))])
    # each of an element's texels' rays, averaged over its texels
    owner = np.full(len(receivers), -1, dtype=np.int64)
    owner[texel] = element
    per = np.bincount(element, minlength=len(elements)).astype(np.float64)
    rows = owner[hit]
    key = rows * len(elements) + cols
    unique, inverse = np.unique(key, return_inverse=True)
    factors = np.bincount(inverse, weights=weights / per[rows])
    return MeasuredFactors(np.unique(element), unique // len(elements), unique % len(elements), factors, len(elements))
