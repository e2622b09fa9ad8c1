"""Which side of each face the scene is on, so that inside-out assets and faces with flipped normals
bake as Cycles renders them: Cycles lights both sides of every face, a lightmap texel holds one, and
the renderer shows that one on both sides.

The artist's winding is kept unless it is clearly wrong. Faces are decided by parts, never one by
one: a part is a connected set of consistently wound faces (winding.py), as Blender's Recalculate
Normals would turn them together. Each face looks out from both of its sides with a few probe rays
and estimates the light arriving on each: lamps and emitting faces by a shadow ray, the sky by the
probes that escape, one bounce at the probes' hit points. A side lying against another face (each
half of a wall of two faces back to back, the back of an emitter laid on a ceiling: layers.py) is
closed off by it: it gets no light and emits none.

- A closed part (no open edge: a solid, or a room) keeps its winding, unless no light reaches its
  front while light reaches the back of most of it (a room modelled as a cube wound outwards with
  its lamp inside, a solid wound inwards in a lit room): then it is inside out beyond doubt.
- An open part faces the way its faces vote, each vote weighing the face's area times the light
  its choice is about (the difference between its two sides), so lit faces decide over faces
  hidden in the dark (a box top under a plate); where no face's sides differ, by area. A face
  prefers the side that sees clearly more of the scene (its rays meet geometry where the other's
  escape: the inside of an inside-out room) if more light arrives there, and its front otherwise
  (the underside of a floating plane lit from above); where neither side sees more, a side in
  the dark loses to a lit one, and failing that a face wound against the faces around it (its
  front looks at their backs) is turned.
- A sheet lit on both sides (a wall between two lit rooms, a curtain) keeps its front unless its
  back sees clearly more of the scene and gets more light: the side kept is the one a viewer most
  likely faces, the artist's front or the inside of a room, and it is reported.
- Where the scene is looked at from a viewpoint (Blender's scene camera), a face that emits no light
  seen from there on the side not baked bakes that side instead, however dark it is: the camera sees
  the light of the side it faces (a lamp shade lit from inside, seen from outside; a wall in shade
  whose back the sun lights). A face counts as seen where a ray from the viewpoint meets it, or its
  centre or a point halfway from it to a corner is in sight. The side no longer baked becomes a
  back sheet where its light matters.
- A part with a face that emits from its front only keeps its side: that side is meant.

The sides not baked that still matter are marked for back sheets (prepare.back_sheets): a side
that gets a share of the baked side's light and looks into the scene, and the other side of a
face emitting from both that looks at something.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..geometry import tangent_frame
from ..scene import Scene, Surface
from ..transport.direct import EmitterSet, ReceivingPoints, emitter_irradiance, lamp_irradiance
from ..transport.emitters import emitting_faces
from ..transport.layers import lying_on
from ..transport.visibility import Visibility
from .materials import LUMINANCE
from .winding import wound_parts

PROBES_PER_SIDE = 12  # cosine-distributed rays from each side of each patch ...
PROBE_BUDGET = 4_000_000  # ... fewer (down to MIN_PROBES) where patches x 2 sides x probes would pass this
MIN_PROBES = 4
# Points met by the probe rays whose own direct light is estimated for the bounce, at most; past it
# (a scene of some 100k faces) those on the smaller faces take the light at their face's centroid.
BOUNCE_BUDGET = 500_000
SEES_MORE = 0.25  # a side whose rays meet geometry this much more often than the other's is the one
DARKER = 0.1  # ... failing that, a side lit less than this share of the other loses to it
AGAINST = 0.6  # ... failing that, a face whose front rays meet this share of backs, and back rays of fronts, is turned
SKY_PROBES = 4  # rays towards the sky from each point whose direct light is estimated
DECISION_ROUNDS = 3
TURN_VOTE = 0.05  # an open part turns when its faces' votes for turning exceed this share of their weight
EMITTER_WORK = 2e6  # points x emitting faces whose direct light is estimated, at most (the brightest first; ~1 s)
UNLIT = 1e-3  # ... and one that gets less than this share of it loses to the other side (and, of the brightest, is dark)
ENCLOSED = 0.5  # ... if that side's rays meet geometry at least this often
VOID = 0.1  # a side facing down (its normal's z below -DOWNWARD, Blender's up being +z) whose rays
DOWNWARD = 0.5  # meet geometry less often than this looks into the void under the scene (a floor's underside)
BOTH_LIT = 0.2  # a face whose darker side still has this share of the other's light is lit on both
BACK_REFLECTS = 0.05  # ... and from this share on, the side not baked still reflects light into the scene
VIEW_RAYS = 1 << 18  # rays from the viewpoint over the sphere: about 0.4 degrees apart
ROUNDING = 1e-6  # light estimated below this share of the brightest is rounding error: none


@dataclass
class Orientation:
    """flip: per surface, (P,) which patches to turn; back_lit: per surface, (P,) patches whose
    other side (the one not baked) gets at least BACK_REFLECTS of the baked side's light and looks
    into the scene (SEES_MORE of its rays meet geometry), so that its reflection matters (a sheet
    open to the light on both sides: a curtain, a lamp shade; not a closed room's outside);
    back_emits: per surface, (P,) patches emitting from both sides whose other side looks at some
    geometry (its light has somewhere to go); notes: one line per object and decision, naming the
    faces."""

    flip: list[np.ndarray]
    back_lit: list[np.ndarray]
    back_emits: list[np.ndarray]
    notes: list[str]


def _patch_frames(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids, unit normals (vector areas) and areas of every patch, numbered across surfaces."""
    centres, normals, areas = [], [], []
    for surface in scene.surfaces:
        tri = ~surface.is_quad
        xyz = surface.corner_positions()
        vector = 0.5 * np.cross(xyz[:, 2] - xyz[:, 0], xyz[:, 3] - xyz[:, 1])
        area = np.linalg.norm(vector, axis=1)
        centre = np.where(tri[:, None], xyz[:, :3].mean(axis=1), xyz.mean(axis=1))
        centres.append(centre)
        normals.append(vector / np.where(area > 0, area, 1.0)[:, None])
        areas.append(area)
    return np.concatenate(centres), np.concatenate(normals), np.concatenate(areas)


def _probe_directions(normals: np.ndarray, seed: int, probes: int = PROBES_PER_SIDE) -> np.ndarray:
    """(P, probes, 3) cosine-distributed directions about each normal, stratified and rotated
    differently for every patch."""
    rng = np.random.default_rng(seed)
    k = np.arange(probes)
    r = np.sqrt((k + rng.random((len(normals), probes))) / probes)
    phi = 2.0 * np.pi * (k * 0.6180339887 + rng.random((len(normals), 1)))
    u, v = tangent_frame(normals)
    z = np.sqrt(np.clip(1.0 - r * r, 0.0, None))
    return (r * np.cos(phi))[..., None] * u[:, None] + (r * np.sin(phi))[..., None] * v[:, None] + z[..., None] * normals[:, None]


def _emitting_faces(faces: list[tuple], first: np.ndarray, sides_emitting: np.ndarray, points: int, flush: float) -> EmitterSet:
    """The scene's emitting patches (`faces`: emitters.emitting_faces of each surface, whose
    patches are numbered from `first`) as polygons (luminance of their mean exitance, both sides
    where `sides_emitting` says so; points within `flush` of one's plane get none of its light), the
    brightest first and at most as many as keep points x emitters under EMITTER_WORK."""
    polygons, counts, exitance, sides = [], [], [], []
    for start, (emits, xyz, tri, mean) in zip(first, faces):
        polygons.append(xyz)
        counts.append(np.where(tri, 3, 4))
        exitance.append(mean @ LUMINANCE)
        sides.append(sides_emitting[start + emits])
    polygons, counts, exitance, sides = (np.concatenate(x) for x in (polygons, counts, exitance, sides))
    vector = 0.5 * np.cross(polygons[:, 2] - polygons[:, 0], polygons[:, 3] - polygons[:, 1])
    area = np.linalg.norm(vector, axis=1)
    keep = np.argsort(-exitance * area)[: max(1, int(EMITTER_WORK // max(points, 1)))]
    keep = keep[area[keep] > 0]
    normal = vector[keep] / area[keep, None]
    return EmitterSet(polygons[keep], counts[keep], np.repeat(exitance[keep, None], 3, axis=1), normal, area[keep], sides[keep],
                      flush=flush)


def _direct(lamps: list, sky: float, emitters: EmitterSet, at: ReceivingPoints, visibility: Visibility, seed: int) -> np.ndarray:
    """(N,) luminance of the direct light at the points: each lamp and each emitting face by one
    shadow ray, the sky by the share of SKY_PROBES cosine rays that escape."""
    total = np.zeros(len(at.points))
    if len(emitters) and len(at.points):
        total += emitter_irradiance(emitters, at, visibility, seed=seed, samples=len(emitters))[:, 0]
    for number, lamp in enumerate(lamps):
        total += lamp_irradiance(lamp, at, visibility, seed=seed + number, samples=1) @ LUMINANCE
    if sky > 0 and len(at.points):
        directions = _probe_directions(at.normals, seed, SKY_PROBES).reshape(-1, 3)
        escaped = visibility.escapes(np.repeat(at.points, SKY_PROBES, axis=0), np.repeat(at.lift, SKY_PROBES, axis=0), directions)
        total += np.pi * sky * escaped.reshape(-1, SKY_PROBES).mean(axis=1)
    return total


@dataclass
class _Patches:
    """Every patch, numbered across surfaces (`first`: each surface's first patch): centroid, unit
    normal and area (`live`: some area), the luminance of its albedo and of its mean exitance, the
    sides it emits from (one where its back is covered) and whether its back is covered by a face it
    lies on; `faces` holds emitters.emitting_faces of each surface."""

    centre: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    live: np.ndarray
    albedo: np.ndarray
    exitance: np.ndarray
    sides_emitting: np.ndarray
    covered: np.ndarray
    first: np.ndarray
    faces: list[tuple]


def _patches(scene: Scene, visibility: Visibility, patch_of_triangle: np.ndarray) -> _Patches:
    """What orientation reads of every patch (see _Patches)."""
    centre, normal, area = _patch_frames(scene)
    first = np.cumsum([0] + [s.patch_count for s in scene.surfaces])
    albedo = np.concatenate([s.reflectance @ LUMINANCE for s in scene.surfaces])
    faces = [emitting_faces(surface) for surface in scene.surfaces]
    exitance = np.zeros(len(centre))  # each face's mean exitance, its emission texture averaged over it
    for start, (emitting, _, _, mean) in zip(first, faces):
        exitance[start + emitting] = mean @ LUMINANCE
    sides_emitting = np.concatenate([np.full(s.patch_count, s.emission_sides) for s in scene.surfaces])
    live = area > 0
    # A side lying against another face is closed off by it (layers.py): the back of each half of a
    # wall of two faces back to back, the back of an emitter laid on a face turned its way (the
    # emitter lies in front of it, as the bake shares their area), which emits nothing there.
    tris, _, _ = scene.triangles()
    under, same_way = lying_on(tris, patch_of_triangle, centre, normal, visibility.diagonal)
    two_sided = (exitance > 0) & (sides_emitting == 2)
    covered = (under >= 0) & (~same_way | (two_sided & (exitance[np.maximum(under, 0)] <= 0)))
    sides_emitting = np.where(covered, 1, sides_emitting)
    return _Patches(centre, normal, area, live, albedo, exitance, sides_emitting, covered, first, faces)


@dataclass
class _Sight:
    """What each side of each patch (0 its front, 1 its back) finds along its probe rays: `seen`,
    (2, P) the share of its rays that meet geometry; `met`, (2, P, probes) the patch each ray meets
    (-1: none), `met_front` whether it meets it on the side its winding faces; `light`, (2, P) the
    light arriving on it, direct and one bounce along the rays (none below rounding)."""

    seen: np.ndarray
    met: np.ndarray
    met_front: np.ndarray
    light: np.ndarray

    @property
    def front_light(self) -> np.ndarray:
        return self.light[0]

    @property
    def back_light(self) -> np.ndarray:
        return self.light[1]

    @cached_property
    def hit(self) -> np.ndarray:
        return self.met >= 0

    @cached_property
    def brightest(self) -> float:
        return self.light.max(initial=0.0)

    @cached_property
    def sees_back(self) -> np.ndarray:
        """Patches whose back sees clearly more of the scene than their front (SEES_MORE)."""
        return self.seen[1] - self.seen[0] > SEES_MORE

    @cached_property
    def sees_front(self) -> np.ndarray:
        return self.seen[0] - self.seen[1] > SEES_MORE

    @cached_property
    def neither(self) -> np.ndarray:
        return ~self.sees_back & ~self.sees_front


def _look_out(scene: Scene, patches: _Patches, visibility: Visibility, patch_of_triangle: np.ndarray, seed: int) -> _Sight:
    """Probe rays from both sides of every live patch, and the light arriving on each side."""
    count = len(patches.centre)
    centre, normal, exitance, sides_emitting = patches.centre, patches.normal, patches.exitance, patches.sides_emitting
    rows = np.flatnonzero(patches.live)
    sky = float(scene.sky @ LUMINANCE)
    lamps = [lamp for lamp in scene.lamps if lamp.power > 0]
    probes = int(np.clip(PROBE_BUDGET // max(2 * len(rows), 1), MIN_PROBES, PROBES_PER_SIDE))
    emitters = _emitting_faces(patches.faces, patches.first, sides_emitting, (1 + probes) * 2 * len(rows),
                               visibility.offset * visibility.diagonal)
    emits = np.stack([exitance, np.where(sides_emitting == 2, exitance, 0.0)])
    seen = np.zeros((2, count))  # share of each side's rays that meet geometry
    met = np.full((2, count, probes), -1, dtype=np.int64)  # the patch each ray meets
    met_front = np.zeros((2, count, probes), dtype=bool)  # ... on the side its winding faces
    light = np.zeros((2, count))  # light arriving on each side: direct, and one bounce along the rays
    rays = []
    for side, sign in ((0, 1.0), (1, -1.0)):
        facing = sign * normal[rows]
        directions = _probe_directions(facing, seed + side, probes).reshape(-1, 3)
        origins = np.repeat(centre[rows], probes, axis=0)
        prim, front, distance = visibility.first_hits(origins, np.repeat(facing, probes, axis=0), directions)
        hit = prim >= 0
        seen[side, rows] = hit.reshape(-1, probes).mean(axis=1)
        met[side, rows] = np.where(hit, patch_of_triangle[np.maximum(prim, 0)], -1).reshape(-1, probes)
        met_front[side, rows] = front.reshape(-1, probes)
        light[side, rows] = _direct(lamps, sky, emitters, ReceivingPoints.at(centre[rows], facing), visibility, seed)
        rays.append((origins, directions, prim, front, distance))
    # One bounce: what each ray meets sends its emission and its albedo times its own direct light,
    # estimated where it is met; past BOUNCE_BUDGET of those points, only on the largest faces met
    # (where a centroid stands worst for the face), the others taking their face's, at its centroid.
    met_area = np.concatenate([patches.area[patch_of_triangle[prim[prim >= 0]]] for _, _, prim, _, _ in rays])
    least_area = (np.partition(met_area, len(met_area) - BOUNCE_BUDGET)[len(met_area) - BOUNCE_BUDGET]
                  if len(met_area) > BOUNCE_BUDGET else -np.inf)
    own = light.copy()
    own[1, patches.covered] = 0.0  # a covered back gets no light
    for side, (origins, directions, prim, front, distance) in enumerate(rays):
        which = np.flatnonzero(prim >= 0)
        target = patch_of_triangle[prim[which]]
        target_side = np.where(front[which], 0, 1)
        arriving = own[target_side, target]
        at_point = np.flatnonzero(patches.area[target] >= least_area)
        if len(at_point):
            where = which[at_point]
            outward = np.where(front[where], 1.0, -1.0)[:, None] * normal[target[at_point]]
            # Each hit point taken a ray offset off its face, on the side the ray came from: a coplanar
            # emitter lights neither side of the plane it lies in.
            points = origins[where] + distance[where, None] * directions[where] + visibility.offset * visibility.diagonal * outward
            arriving[at_point] = _direct(lamps, sky, emitters, ReceivingPoints.at(points, outward), visibility, seed + 2)
        bounce = np.zeros(len(prim))
        bounce[which] = emits[target_side, target] + patches.albedo[target] * arriving
        light[side, rows] += bounce.reshape(-1, probes).mean(axis=1)
    # A covered back meets the face it lies on and gets no light; light below rounding is none.
    covered = patches.covered
    seen[1, covered], light[1, covered], met[1, covered] = 1.0, 0.0, -1
    light[light < ROUNDING * light.max(initial=0.0)] = 0.0
    return _Sight(seen, met, met_front, light)


@dataclass
class _Parts:
    """The winding parts (winding.py) of every surface, numbered across surfaces: `part`, (P,) each
    patch's; `closed`, per part, whether it has no open edge."""

    part: np.ndarray
    closed: np.ndarray

    @classmethod
    def of(cls, scene: Scene) -> _Parts:
        parts = [wound_parts(surface) for surface in scene.surfaces]
        part_first = np.cumsum([0] + [len(p) for p in parts])
        part = np.concatenate([start + p.part for start, p in zip(part_first, parts)])
        return cls(part, np.concatenate([p.closed for p in parts]))

    def total(self, values: np.ndarray) -> np.ndarray:
        """Per part, the sum of `values` (P,) over its patches."""
        return np.bincount(self.part, weights=values, minlength=len(self.closed))


@dataclass
class _Standing:
    """What holds in every decision round: per part, its live area, whether it keeps its side
    (`kept`), whether it is a closed part inside out beyond doubt and whether most of it faces down
    into the void under the scene (`void_part`); per patch, whether its front faces down into the
    void under the scene (`void_front`)."""

    part_area: np.ndarray
    kept: np.ndarray
    inside_out: np.ndarray
    void_front: np.ndarray
    void_part: np.ndarray


def _standing(patches: _Patches, sight: _Sight, parts: _Parts) -> _Standing:
    """The decisions that do not depend on how the faces around a face are turned (see _Standing)."""
    live, area, exitance = patches.live, patches.area, patches.exitance
    front_light, back_light = sight.light
    part_area = parts.total(np.where(live, area, 0.0))
    # A part with a face that emits from its front only keeps its side: that side is meant.
    kept = parts.total(((exitance > 0) & (patches.sides_emitting == 1)).astype(float)) > 0
    # A closed part keeps its winding unless it is inside out beyond doubt: no light reaches its
    # front while light reaches the back of most of it, and that back looks into the scene (ENCLOSED:
    # a solid wound inwards standing in a lit room, a room modelled as a cube wound outwards with its
    # lamp inside; not a closed room wound inwards under an open sky, dark inside as it should be).
    front_total, back_total = parts.total(area * front_light), parts.total(area * back_light)
    back_reached = parts.total(np.where(live & (back_light > 0), area, 0.0))
    back_encloses = parts.total(np.where(live, area * sight.seen[1], 0.0)) > ENCLOSED * part_area
    inside_out = (parts.closed & ~kept & (back_total > 0) & (front_total <= UNLIT * back_total) & (back_reached > 0.5 * part_area)
                  & back_encloses)

    # A front facing down into the void under the scene, with some light on its back (fixed for every round).
    downward_void = live & (sight.seen[0] < VOID) & (patches.normal[:, 2] < -DOWNWARD)
    void_front = downward_void & (back_light > 0)
    # An open part most of whose area faces down into the void, lit somewhere on its back, is a floor
    # wound downwards with what it joins (the decimated Sponza's courtyard floor and outer walls, one
    # part): turned whole, whatever the rest's votes, as nobody looks up from under the scene.
    void_part = (~parts.closed & (parts.total(np.where(downward_void, area, 0.0)) > 0.5 * part_area)
                 & (parts.total(np.where(live, area * back_light, 0.0)) > 0))
    return _Standing(part_area, kept, inside_out, void_front, void_part)


def _decide(turned: np.ndarray, patches: _Patches, sight: _Sight, parts: _Parts, standing: _Standing) -> np.ndarray:
    """Which patches to turn, given which the faces around them are turned (as the rays meet them)."""
    # A back that sees more of the scene wins if more light arrives there (the inside of an
    # inside-out room; not the underside of a floating plane lit from above, whose front is
    # meant), or, if any light arrives there, however much, when the front looks into the void
    # (VOID: a floor wound downwards under a building, whose underside the world lights from
    # below and nobody sees; not a plane facing up into an open sky, whose sky is the light). A front that sees more keeps its side unless next to no light (UNLIT) arrives there
    # while the back is lit and itself looks into the scene (ENCLOSED: an inside-out block in a
    # lit room, not a closed room lit from the open outside). Where neither side sees more, a
    # side in the dark (DARKER) loses to a lit one; failing that, a face whose front looks at
    # the backs of the faces around it while its back looks at their fronts is wound against
    # them (one flipped face of a box).
    seen, front_light, back_light = sight.seen, sight.front_light, sight.back_light
    sees_back, sees_front, neither, void_front = sight.sees_back, sight.sees_front, sight.neither, standing.void_front
    front_now = sight.met_front ^ turned[np.maximum(sight.met, 0)]
    met_back = (sight.hit & ~front_now).mean(axis=2)
    against = (met_back[0] > AGAINST) & (seen[1] - met_back[1] > AGAINST)
    along = (met_back[1] > AGAINST) & (seen[0] - met_back[0] > AGAINST)
    dark_front = front_light <= UNLIT * back_light
    darker_front, darker_back = front_light < DARKER * back_light, back_light < DARKER * front_light
    prefer_back = ((sees_back & ((back_light > front_light) | void_front)) | (sees_front & dark_front & (back_light > 0) & (seen[1] > ENCLOSED))
                   | (neither & (darker_front | (~darker_back & against))))
    prefer_front = ((sees_front & ~(dark_front & (seen[1] > ENCLOSED)) & (front_light > 0)) | (sees_back & (front_light >= back_light) & (front_light > 0) & ~void_front)
                    | (neither & (darker_back | (~darker_front & along))))
    # An open part faces the way its faces' votes say (by more than TURN_VOTE of their weight),
    # each face's vote weighing its area times the light the choice is about (the difference
    # between its sides): a face lit on its front outvotes faces hidden in the dark, which
    # decide only where no face's sides differ by UNLIT of the brightest light (then by area).
    area, part_area = patches.area, standing.part_area
    wish = np.where(patches.live, prefer_back.astype(float) - prefer_front, 0.0)
    weight = area * np.abs(front_light - back_light)
    lit_votes, lit_weight = parts.total(weight * wish), parts.total(weight)
    by_light = lit_weight > UNLIT * sight.brightest * part_area
    votes = np.where(by_light, lit_votes, parts.total(area * wish))
    turn = np.where(parts.closed, standing.inside_out,
                    ((votes > TURN_VOTE * np.where(by_light, lit_weight, part_area)) | standing.void_part) & ~standing.kept)
    return turn[parts.part]


def orient(scene: Scene, visibility: Visibility, patch_of_triangle: np.ndarray, seed: int = 0,
           viewpoint: np.ndarray | None = None) -> Orientation:
    """Decide the side to bake of every patch (module docstring). `visibility` traces all of the
    scene's triangles, `patch_of_triangle` gives each triangle's patch in the numbering across
    surfaces (`Scene.triangles`); `viewpoint`, where the scene is looked at from (or None)."""
    patches = _patches(scene, visibility, patch_of_triangle)
    sight = _look_out(scene, patches, visibility, patch_of_triangle, seed)
    parts = _Parts.of(scene)
    standing = _standing(patches, sight, parts)
    # Which way the faces around a face are wound matters to it, so decide again with the turns so
    # far (an inside-out room is turned first, then what stands in it).
    flip = np.zeros(len(patches.centre), dtype=bool)
    for _ in range(DECISION_ROUNDS):
        flip = _decide(flip, patches, sight, parts, standing)
    if viewpoint is None:
        return _orientation(scene, patches, sight, parts, flip)
    # the faces the viewpoint sees on the side not baked (their old side then becomes a back sheet
    # where its light matters, as `_orientation` decides again); an emitter's side is meant
    candidates = patches.live & (patches.exitance <= 0)
    seen_from_behind = _seen_from_behind(scene, patches, candidates, flip, viewpoint, visibility, patch_of_triangle)
    return _orientation(scene, patches, sight, parts, flip ^ seen_from_behind, seen_from_behind)


def _seen_from_behind(scene: Scene, patches: _Patches, candidates: np.ndarray, flip: np.ndarray, viewpoint: np.ndarray,
                      visibility: Visibility, patch_of_triangle: np.ndarray) -> np.ndarray:
    """Which of the `candidates` patches are seen from the viewpoint on the side not baked: one of
    VIEW_RAYS rays spread over every direction from the viewpoint meets that side first (a wall seen
    through an arch), or the patch lies behind the baked side's plane and its centre or a point
    halfway from it to one of its corners is in sight (a face too small for the rays to find)."""
    directions = _sphere_directions(VIEW_RAYS)
    prim, front, _ = visibility.first_hits(np.broadcast_to(viewpoint, directions.shape), np.zeros_like(directions), directions)
    met = prim >= 0
    out = np.zeros(len(flip), dtype=bool)
    patch, on_front = patch_of_triangle[prim[met]], front[met]
    out[patch[on_front == flip[patch]]] = True  # the side met is the one not baked
    out &= candidates
    baked_normal = np.where(flip[:, None], -patches.normal, patches.normal)
    behind = np.flatnonzero(candidates & ~out & (np.einsum("pd,pd->p", viewpoint[None, :] - patches.centre, baked_normal) < 0))
    if not len(behind):
        return out
    corners = np.concatenate([s.corner_positions() for s in scene.surfaces])[behind]
    centre = patches.centre[behind]
    for points in [centre] + [0.5 * (centre + corners[:, k]) for k in range(4)]:
        look = ~out[behind]
        if look.any():
            out[behind[look]] = visibility.visible(viewpoint, np.zeros(3), points[look], -baked_normal[behind[look]])
    return out


def _sphere_directions(count: int) -> np.ndarray:
    """(count, 3) unit directions spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _orientation(scene: Scene, patches: _Patches, sight: _Sight, parts: _Parts, flip: np.ndarray,
                 viewed: np.ndarray | None = None) -> Orientation:
    """The decided turns `flip` per surface, with the other sides that still matter and the notes;
    `viewed`: the patches turned to the side the viewpoint sees."""
    live, exitance = patches.live, patches.exitance
    front_light, back_light = sight.light
    seen, brightest = sight.seen, sight.brightest
    brighter = np.maximum(front_light, back_light)
    both = live & (np.minimum(front_light, back_light) >= BOTH_LIT * brighter) & (brighter > 0)
    baked_side = np.where(flip, back_light, front_light)
    other_side = np.where(flip, front_light, back_light)
    other_seen = np.where(flip, seen[0], seen[1])
    back_lit = (live & (other_side >= BACK_REFLECTS * baked_side) & (other_side > UNLIT * brightest)
                & (other_seen >= SEES_MORE))
    # A face emitting from both sides shoots from its other side too where that side looks at something.
    back_emits = live & (exitance > 0) & (patches.sides_emitting == 2) & (other_seen > 0)
    flips, backs, emitting_backs, notes = [], [], [], []
    first = patches.first
    for index, surface in enumerate(scene.surfaces):
        mine = slice(first[index], first[index + 1])
        flips.append(flip[mine].copy())
        backs.append(back_lit[mine].copy())
        emitting_backs.append(back_emits[mine].copy())
        turned_closed = flip[mine] & parts.closed[parts.part[mine]]
        toward_viewer = viewed[mine] if viewed is not None else np.zeros(surface.patch_count, dtype=bool)
        notes += _notes(surface, flip[mine] & ~toward_viewer, turned_closed & ~toward_viewer, both[mine] & ~toward_viewer,
                        toward_viewer)
    return Orientation(flips, backs, emitting_backs, notes)


def _notes(surface: Surface, flip: np.ndarray, turned_closed: np.ndarray, both: np.ndarray, viewed: np.ndarray) -> list[str]:
    """One line per decision taken on the surface's patches: `flip` turned, `turned_closed` of them
    as parts of a closed part, `both` lit on both sides, `viewed` of those baked on the side the
    viewpoint sees."""
    notes = []
    if viewed.any():
        notes.append(f"object '{surface.name}': {_faces(surface, viewed)} seen from the camera on their other side, "
                     "which gets light: baked on the side the camera sees, and both sides show it")
    if turned_closed.any():
        notes.append(f"object '{surface.name}': {_faces(surface, turned_closed)} turned: a closed part wound inside out "
                     "(no light reaches its front, light reaches its back)")
    if (flip & ~turned_closed).any():
        notes.append(f"object '{surface.name}': {_faces(surface, flip & ~turned_closed)} turned: they face away "
                     "from the scene; baked on the side the scene is on, as Cycles lights it")
    if both.any():
        notes.append(f"object '{surface.name}': {_faces(surface, both)} lit on both sides; the lightmap holds the "
                     "side baked (the one that sees more of the scene, else the front), and both sides show it")
    return notes


def _faces(surface: Surface, which: np.ndarray, shown: int = 8) -> str:
    """The caller's faces of `which` patches, as 'faces 3-7, 12 (6 of 40)': the first `shown` runs."""
    faces = np.unique(surface.patch_source[which])
    total = len(np.unique(surface.patch_source))
    runs = np.split(faces, np.flatnonzero(np.diff(faces) != 1) + 1)
    text = ", ".join(f"{r[0]}" if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs[:shown])
    more = ", ..." if len(runs) > shown else ""
    return f"{'face' if len(faces) == 1 else 'faces'} {text}{more} ({len(faces)} of {total})"
