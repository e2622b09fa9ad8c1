"""Decide, before solving, which effects this scene calls for; the rest is skipped."""
from __future__ import annotations

import numpy as np

from ..elements.sampling import ElementSet
from ..report import EffectDecision

# Largest triangles x vertices product the convexity test will look at (about a second of numpy).
CONVEXITY_WORK_LIMIT = 2e8


def decide(name: str, setting: str, needed: bool, reason: str) -> EffectDecision:
    if setting == "on":
        return EffectDecision(name, True, "forced on by the settings", forced=True)
    if setting == "off":
        return EffectDecision(name, False, "forced off by the settings", forced=True)
    return EffectDecision(name, needed, reason)


def plane_sides(triangles: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray] | None:
    """For each triangle: whether some vertex of the scene lies strictly behind its plane, and
    whether one of its own vertices lies strictly in front of some triangle's plane. None when the
    scene is too large for the test (every triangle must then be assumed to block)."""
    vertices, vertex_of = np.unique(triangles.reshape(-1, 3), axis=0, return_inverse=True)
    vertex_of = vertex_of.reshape(-1, 3)
    if len(triangles) * len(vertices) > CONVEXITY_WORK_LIMIT:
        return None
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normal, axis=1)
    live = np.flatnonzero(length > 0)
    unit = normal[live] / length[live, None]
    anchor = np.einsum("td,td->t", triangles[live, 0], unit)
    behind = np.zeros(len(triangles), dtype=bool)
    vertex_in_front = np.zeros(len(vertices), dtype=bool)
    chunk = max(1, int(2e6 // max(len(vertices), 1)))
    for start in range(0, len(unit), chunk):
        distance = vertices @ unit[start : start + chunk].T - anchor[start : start + chunk]
        behind[live[start : start + chunk]] = (distance < -tolerance).any(axis=0)
        vertex_in_front |= (distance > tolerance).any(axis=1)
    return behind, vertex_in_front[vertex_of].any(axis=1)


def potential_blockers(sides: tuple[np.ndarray, np.ndarray] | None, count: int) -> tuple[np.ndarray, str]:
    """Which of `count` triangles can block a segment between two surface points in front of each
    other, from `plane_sides`, and a reason for the report.

    A triangle with every vertex of the scene on or in front of its plane cannot: both ends of any
    segment lie in its closed front half-space, and so does the segment, touching the plane only
    where an end does. So only triangles with geometry behind them need to be in the ray tracer;
    when there are none, the surfaces bound one convex region seen from inside and nothing occludes.
    """
    if sides is None:
        return np.ones(count, dtype=bool), "scene too large to prove which surfaces cannot block, every surface traced"
    mask = sides[0]
    if not mask.any():
        return mask, "scene is a convex enclosure with nothing inside, nothing can block light"
    return mask, f"{int(mask.sum())} of {count} triangles have geometry behind them and can block light"


def light_blockers(sides: tuple[np.ndarray, np.ndarray] | None, count: int) -> np.ndarray:
    """Which of `count` triangles can block a ray leaving a surface point towards a lamp or the sky.

    Such a ray runs into its receiver's open front half-space, so a triangle blocking it has a
    point, hence a vertex, strictly in front of the receiver's plane. A scene where no vertex lies in
    front of any plane (one plane, or a convex object seen from outside) casts no shadows at all,
    and none of its surfaces sees another."""
    return np.ones(count, dtype=bool) if sides is None else sides[1]


# Largest patch count the pairwise "can anything reach this patch" test looks at (its P x P x 4
# heights, 4 bytes each, are computed a block of rows at a time).
REACHABILITY_PATCH_LIMIT = 6000
REACHABILITY_BLOCK = 256


def reachable_patches(corners: np.ndarray, normals: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """(P,) whether each patch can receive light: some emitting or reflecting patch (sources) other
    than itself has a corner strictly in front of this patch's plane while this patch has a corner
    strictly in front of the source's plane. Otherwise no light can ever arrive on its front side.

    corners: (P, 4, 3) patch corners (triangles repeat one); normals: (P, 3) unit normals.
    """
    count = len(corners)
    if count > REACHABILITY_PATCH_LIMIT:
        return np.ones(count, dtype=bool)
    scale = float(np.ptp(corners.reshape(-1, 3), axis=0).max()) or 1.0
    tolerance = 1e-9 * scale
    offset = np.einsum("pd,pd->p", corners[:, 0], normals)
    # ahead[q, p]: some corner of q is in front of p's plane (one block of q at a time).
    ahead = np.empty((count, count), dtype=bool)
    for start in range(0, count, REACHABILITY_BLOCK):
        block = corners[start : start + REACHABILITY_BLOCK]
        ahead[start : start + REACHABILITY_BLOCK] = ((np.einsum("qkd,pd->qpk", block, normals) - offset[None, :, None]) > tolerance).any(axis=2)
    mutual = ahead & ahead.T
    np.fill_diagonal(mutual, False)
    return (mutual & sources[:, None]).any(axis=0)


def decide_effects(
    elements: ElementSet,
    triangles: np.ndarray,
    visibility: str,
    colour: str,
    interreflection: str,
    light_colours: np.ndarray | None = None,
) -> tuple[dict[str, EffectDecision], np.ndarray, np.ndarray]:
    """Occlusion, colour and interreflection decisions, each with its reason, the mask of triangles
    that can block light between surfaces and the mask of those that can shadow lamps and the sky
    (all of them when occlusion is forced on, none when forced off). The decisions on
    unreachable surfaces and on convergence are made in `bake`, which owns the patches and the
    stopping rule."""
    diagonal = float(np.linalg.norm(np.ptp(triangles.reshape(-1, 3), axis=0))) or 1.0
    sides = plane_sides(triangles, 1e-6 * diagonal)
    blockers, why = potential_blockers(sides, len(triangles))
    shadowing = light_blockers(sides, len(triangles))
    decisions = {"occlusion": decide("occlusion", visibility, bool(blockers.any()), why)}

    def grey(values: np.ndarray) -> bool:
        if not values.size:
            return True
        return bool(np.all(values.max(axis=1) - values.min(axis=1) <= 1e-12 * max(float(values.max()), 1e-300)))

    lights = np.zeros((0, 3)) if light_colours is None else light_colours
    is_grey = grey(elements.reflectance) and grey(elements.emission) and grey(lights)
    decisions["colour"] = decide(
        "colour",
        colour,
        not is_grey,
        "every reflectance, emission and light is grey, one channel solved" if is_grey else "coloured materials, three channels solved",
    )
    reflects = bool((elements.reflectance > 0).any())
    faces_another = bool(shadowing.any())
    decisions["interreflection"] = decide(
        "interreflection",
        interreflection,
        reflects and faces_another,
        "surfaces reflect light, reflected light is shot on" if reflects and faces_another
        else "no surface reflects, only emitters shoot" if not reflects
        else "no surface faces another (one plane, or a convex object seen from outside), only emitters shoot",
    )
    if decisions["occlusion"].forced:
        blockers = np.full(len(triangles), decisions["occlusion"].enabled)
        shadowing = blockers.copy()
    return decisions, blockers, shadowing
