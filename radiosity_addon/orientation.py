"""Which side of each face the scene is on, so that inside-out assets and faces with flipped normals
bake as Cycles renders them: Cycles lights both sides of every face, a lightmap texel holds one.

Faces joined by shared edges into one consistently wound sheet are turned together, as Blender's
Recalculate Normals would: the sheet's faces vote, by area, on which way it faces, so a sheet never
comes out speckled. Each face looks out from both of its sides with a few probe rays and estimates
the light arriving on each: lamps and emitting faces by a shadow ray, the sky by the probes that
escape, one bounce at the probes' hit points. A back that sees clearly more of the scene (its rays
meet geometry where the front's escape: the inside of an inside-out room, the top of a floor facing
down) wins if more light arrives there; the underside of a floating plane lit from above sees more
but gets less, and its front is meant. Where neither side sees more (a block inside a room,
inside-out or not), a face wound against the faces around it (its front looks at their backs) is
turned, and failing that a side in the dark loses to a lit one. The rest keep their front, so a
correctly modelled scene is left as it is; faces lit well on both sides (a wall lit from both
rooms) keep their front and are reported. Emitting faces that emit from their front only are never
turned: their side is meant.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .direct import EmitterSet, ReceivingPoints, emitter_irradiance, lamp_irradiance
from .geometry import tangent_frame
from .scene import Scene, Surface
from .texel_light import emitting_faces
from .visibility import Visibility

PROBES_PER_SIDE = 12  # cosine-distributed rays from each side of each patch ...
PROBE_BUDGET = 4_000_000  # ... fewer (down to MIN_PROBES) where patches x 2 sides x probes would pass this
MIN_PROBES = 4
SEES_MORE = 0.25  # a side whose rays meet geometry this much more often than the other's is the one
AGAINST = 0.6  # ... failing that, a face whose front rays meet this share of backs, and back rays of fronts, is turned
DARKER = 0.1  # ... failing that, a front side lit less than this share of its back side is turned
SKY_PROBES = 4  # rays towards the sky from each point whose direct light is estimated
DECISION_ROUNDS = 3
WELD = 1e-7  # corners this close, relative to their surface's size, are one vertex for the sheets
EMITTER_WORK = 2e6  # points x emitting faces whose direct light is estimated, at most (the brightest first; ~1 s)
UNLIT = 1e-3  # ... and one that gets less than this share of it loses to the other side
ENCLOSED = 0.5  # ... if that side's rays meet geometry at least this often
BOTH_LIT = 0.2  # a face whose darker side still has this share of the other's light is lit on both
BACK_REFLECTS = 0.05  # ... and from this share on, the side not baked still reflects light into the scene
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


@dataclass
class Orientation:
    """flip: per surface, (P,) which patches to turn; back_lit: per surface, (P,) patches whose
    other side (the one not baked) gets at least BACK_REFLECTS of the baked side's light and looks
    into the scene (SEES_MORE of its rays meet geometry), so that its reflection matters (a sheet
    open to the light on both sides: a curtain, a lamp shade; not a closed room's outside); notes:
    one line per object with turned faces or faces lit on both sides."""

    flip: list[np.ndarray]
    back_lit: list[np.ndarray]
    notes: list[str]


def _patch_frames(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids, unit normals (vector areas) and areas of every patch, numbered across surfaces."""
    centres, normals, areas = [], [], []
    for surface in scene.surfaces:
        idx = surface.patch_corners.copy()
        tri = idx[:, 3] < 0
        idx[tri, 3] = idx[tri, 0]
        xyz = surface.positions[idx]  # (P, 4, 3)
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


def _emitting_faces(scene: Scene, faces: list[tuple], points: int) -> EmitterSet:
    """The scene's emitting patches (`faces`: texel_light.emitting_faces of each surface) as polygons
    (luminance of their mean exitance, both sides where they emit so), the brightest first and at
    most as many as keep points x emitters under EMITTER_WORK."""
    polygons, counts, exitance, sides = [], [], [], []
    for surface, (emits, xyz, tri, mean) in zip(scene.surfaces, faces):
        polygons.append(xyz)
        counts.append(np.where(tri, 3, 4))
        exitance.append(mean @ LUMINANCE)
        sides.append(np.full(len(emits), surface.emission_sides))
    polygons, counts, exitance, sides = (np.concatenate(x) for x in (polygons, counts, exitance, sides))
    vector = 0.5 * np.cross(polygons[:, 2] - polygons[:, 0], polygons[:, 3] - polygons[:, 1])
    area = np.linalg.norm(vector, axis=1)
    keep = np.argsort(-exitance * area)[: max(1, int(EMITTER_WORK // max(points, 1)))]
    keep = keep[area[keep] > 0]
    normal = vector[keep] / area[keep, None]
    return EmitterSet(polygons[keep], counts[keep], np.repeat(exitance[keep, None], 3, axis=1), normal, area[keep], sides[keep])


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
        prim, _, _ = visibility.first_hits(np.repeat(at.points, SKY_PROBES, axis=0), np.repeat(at.lift, SKY_PROBES, axis=0), directions)
        total += np.pi * sky * (prim < 0).reshape(-1, SKY_PROBES).mean(axis=1)
    return total


def orient(scene: Scene, visibility: Visibility, patch_of_triangle: np.ndarray, seed: int = 0) -> Orientation:
    """Decide the side to bake of every patch (module docstring). `visibility` traces all of the
    scene's triangles, `patch_of_triangle` gives each triangle's patch in the numbering across
    surfaces (`Scene.triangles`)."""
    centre, normal, area = _patch_frames(scene)
    count = len(centre)
    first = np.cumsum([0] + [s.patch_count for s in scene.surfaces])
    albedo = np.concatenate([s.reflectance @ LUMINANCE for s in scene.surfaces])
    faces = [emitting_faces(surface) for surface in scene.surfaces]
    exitance = np.zeros(count)  # each face's mean exitance, its emission texture averaged over it
    for start, (emitting, _, _, mean) in zip(first, faces):
        exitance[start + emitting] = mean @ LUMINANCE
    sides_emitting = np.concatenate([np.full(s.patch_count, s.emission_sides) for s in scene.surfaces])
    live = area > 0
    rows = np.flatnonzero(live)
    sky = float(scene.sky @ LUMINANCE)
    lamps = [lamp for lamp in scene.lamps if lamp.power > 0]
    probes = int(np.clip(PROBE_BUDGET // max(2 * len(rows), 1), MIN_PROBES, PROBES_PER_SIDE))
    emitters = _emitting_faces(scene, faces, (1 + probes) * 2 * len(rows))
    emits = np.stack([exitance, np.where(sides_emitting == 2, exitance, 0.0)])
    seen = np.zeros((2, count))  # share of each side's rays that meet geometry
    met = np.full((2, count, probes), -1, dtype=np.int64)  # the patch each ray meets
    met_front = np.zeros((2, count, probes), dtype=bool)  # ... on the side its winding faces
    light = np.zeros((2, count))  # light arriving on each side: direct, and one bounce along the rays
    for side, sign in ((0, 1.0), (1, -1.0)):
        facing = sign * normal[rows]
        directions = _probe_directions(facing, seed + side, probes).reshape(-1, 3)
        origins = np.repeat(centre[rows], probes, axis=0)
        prim, front, distance = visibility.first_hits(origins, np.repeat(facing, probes, axis=0), directions)
        hit = prim >= 0
        seen[side, rows] = hit.reshape(-1, probes).mean(axis=1)
        met[side, rows] = np.where(hit, patch_of_triangle[np.maximum(prim, 0)], -1).reshape(-1, probes)
        met_front[side, rows] = front.reshape(-1, probes)
        own = _direct(lamps, sky, emitters, ReceivingPoints.at(centre[rows], facing), visibility, seed)
        # One bounce: what each ray meets sends its emission and its albedo times its own direct light.
        which = np.flatnonzero(hit)
        target = patch_of_triangle[prim[which]]
        target_side = np.where(front[which], 0, 1)
        outward = np.where(front[which], 1.0, -1.0)[:, None] * normal[target]
        points = origins[which] + distance[which, None] * directions[which]
        bounce = np.zeros(len(prim))
        bounce[which] = emits[target_side, target] + albedo[target] * _direct(lamps, sky, emitters, ReceivingPoints.at(points, outward), visibility, seed + 2)
        light[side, rows] = own + bounce.reshape(-1, probes).mean(axis=1)
    front_light, back_light = light
    sees_back = seen[1] - seen[0] > SEES_MORE
    sees_front = seen[0] - seen[1] > SEES_MORE
    neither = ~sees_back & ~sees_front
    fixed = (exitance > 0) & (sides_emitting == 1)
    hit = met >= 0

    def decide(turned: np.ndarray) -> np.ndarray:
        """Which patches to turn, given which the faces around them are turned (as the rays meet them)."""
        # A back that sees more of the scene wins if more light arrives there (the inside of an
        # inside-out room; not the underside of a floating plane lit from above, whose front is
        # meant). A front that sees more keeps its side unless next to no light (UNLIT) arrives there
        # while the back is lit and itself looks into the scene (ENCLOSED: an inside-out block in a
        # lit room, not a closed room lit from the open outside). Where neither side sees more: a
        # face whose front looks at the backs of the faces around it while its back looks at their
        # fronts is wound against them (one flipped face of a box); failing that, a side in the dark
        # loses to a lit one.
        front_now = met_front ^ turned[np.maximum(met, 0)]
        met_back = (hit & ~front_now).mean(axis=2)
        against = (met_back[0] > AGAINST) & (seen[1] - met_back[1] > AGAINST)
        along = (met_back[1] > AGAINST) & (seen[0] - met_back[0] > AGAINST)
        dark_front = front_light <= UNLIT * back_light
        prefer_back = ((sees_back & (back_light > front_light)) | (sees_front & dark_front & (back_light > 0) & (seen[1] > ENCLOSED))
                       | (neither & against) | (neither & ~along & (front_light < DARKER * back_light)))
        prefer_front = ((sees_front & ~(dark_front & (seen[1] > ENCLOSED)) & (front_light > 0)) | (sees_back & (front_light >= back_light) & (front_light > 0))
                        | (neither & along) | (neither & ~against & (back_light < DARKER * front_light)))
        vote = np.where(live, area * (prefer_back.astype(float) - prefer_front), 0.0)
        flip = np.zeros(count, dtype=bool)
        for index, surface in enumerate(scene.surfaces):
            mine = slice(first[index], first[index + 1])
            flip[mine] = _sheet_flips(surface, vote[mine], area[mine])
        return flip & ~fixed

    # Which way the faces around a face are wound matters to it, so decide twice: the second time
    # with the first decision's turns (an inside-out room is turned first, then what stands in it).
    flip = np.zeros(count, dtype=bool)
    for _ in range(DECISION_ROUNDS):
        flip = decide(flip)
    brighter = np.maximum(front_light, back_light)
    both = live & (np.minimum(front_light, back_light) >= BOTH_LIT * brighter) & (brighter > 0)
    baked_side = np.where(flip, back_light, front_light)
    other_side = np.where(flip, front_light, back_light)
    other_seen = np.where(flip, seen[0], seen[1])
    back_lit = live & (other_side >= BACK_REFLECTS * baked_side) & (other_side > 0) & (other_seen >= SEES_MORE)
    flips, backs, notes = [], [], []
    for index, surface in enumerate(scene.surfaces):
        mine = slice(first[index], first[index + 1])
        flips.append(flip[mine].copy())
        backs.append(back_lit[mine].copy())
        turned, lit_both = int(flip[mine].sum()), int(both[mine].sum())
        if turned:
            notes.append(f"object '{surface.name}': {turned} of {surface.patch_count} faces face away from the scene; "
                         "baked on the side the scene is on, as Cycles lights it")
        if lit_both:
            notes.append(f"object '{surface.name}': {lit_both} faces are lit on both sides; a lightmap holds one side, "
                         "the one that sees the scene was baked (both sides reflect light)")
    return Orientation(flips, backs, notes)


def _sheets(surface: Surface) -> tuple[np.ndarray, np.ndarray]:
    """Consistently wound sheets: (P,) a sheet label per patch and (P,) whether the patch is wound
    against its sheet's reference. Two patches sharing an edge (used by exactly those two; corners
    within WELD of the surface's size are one) belong to one sheet, wound alike if they run along it in opposite directions. A sheet that cannot be
    wound consistently (a Moebius strip) leaves each of its patches a sheet of its own."""
    # Corners at one place are one vertex (imported meshes split vertices along UV seams and hard edges).
    extent = float(np.ptp(surface.positions, axis=0).max()) if len(surface.positions) else 1.0
    _, welded = np.unique(np.rint(surface.positions / (WELD * max(extent, 1e-300))), axis=0, return_inverse=True)
    welded = welded.reshape(-1)
    corners = np.where(surface.patch_corners >= 0, welded[np.maximum(surface.patch_corners, 0)], -1)
    count = len(corners)
    size = np.where(corners[:, 3] >= 0, 4, 3)
    slot = np.arange(4)
    start = corners
    end = np.where(slot[None, :] + 1 < size[:, None], np.roll(corners, -1, axis=1), corners[:, :1])
    live = slot[None, :] < size[:, None]
    face = np.repeat(np.arange(count), 4).reshape(count, 4)[live]
    a, b = start[live], end[live]
    forward = a < b
    key = np.where(forward, a, b) * (int(welded.max()) + 2) + np.where(forward, b, a)
    order = np.argsort(key, kind="stable")
    key, face, forward = key[order], face[order], forward[order]
    _, first, uses = np.unique(key, return_index=True, return_counts=True)
    pair = first[uses == 2]
    f, g = face[pair], face[pair + 1]
    alike = forward[pair] != forward[pair + 1]
    # Nodes (patch, 0) and (patch, 1): a patch as wound, and turned.
    link = np.concatenate([np.stack([2 * f, 2 * g + ~alike], axis=1), np.stack([2 * f + 1, 2 * g + alike], axis=1)])
    label = np.arange(2 * count)
    while len(link):
        lowest = np.minimum(label[link[:, 0]], label[link[:, 1]])
        updated = label.copy()
        np.minimum.at(updated, link[:, 0], lowest)
        np.minimum.at(updated, link[:, 1], lowest)
        updated = updated[updated]
        if np.array_equal(updated, label):
            break
        label = updated
    as_wound, turned = label[0::2], label[1::2]
    orientable = as_wound != turned
    sheet = np.where(orientable, np.minimum(as_wound, turned), 2 * count + np.arange(count))
    against = orientable & (turned < as_wound)
    return sheet, against


def _sheet_flips(surface: Surface, vote: np.ndarray, area: np.ndarray) -> np.ndarray:
    """(P,) which patches to turn: each sheet (`_sheets`) faces the way its patches' area-weighted
    votes (positive: turn this patch) say, or, when they are split within a twentieth of its area,
    the way most of its area already faces."""
    sheet, against = _sheets(surface)
    _, sheet = np.unique(sheet, return_inverse=True)
    sheet = sheet.reshape(-1)
    sign = np.where(against, -1.0, 1.0)  # a vote for turning a patch wound against its sheet keeps the sheet
    votes = np.bincount(sheet, weights=vote * sign)
    total = np.bincount(sheet, weights=area)
    wound_against = np.bincount(sheet, weights=area * against)
    turn_sheet = np.where(np.abs(votes) > 0.05 * total, votes > 0, wound_against > 0.5 * total)
    return turn_sheet[sheet] != against
