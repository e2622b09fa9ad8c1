"""Decide, before solving, which effects this scene calls for; the rest is skipped."""
from __future__ import annotations

import numpy as np

from .report import EffectDecision
from .sampling import VPLSet

# Largest triangles x vertices product the convexity test will look at (about a second of numpy).
CONVEXITY_WORK_LIMIT = 2e8


def _decide(name: str, setting: str, needed: bool, reason: str) -> EffectDecision:
    if setting == "on":
        return EffectDecision(name, True, "forced on by the settings", forced=True)
    if setting == "off":
        return EffectDecision(name, False, "forced off by the settings", forced=True)
    return EffectDecision(name, needed, reason)


def can_occlude(triangles: np.ndarray, tolerance: float) -> tuple[bool, str]:
    """Whether any triangle can block a segment between two points that face each other.

    If every vertex of the scene lies on or in front of every triangle's plane, all surfaces bound
    one convex region seen from inside, and a segment between two of its points stays inside it:
    nothing can block. Otherwise occlusion is possible.
    """
    vertices = np.unique(triangles.reshape(-1, 3), axis=0)
    edge1 = triangles[:, 1] - triangles[:, 0]
    edge2 = triangles[:, 2] - triangles[:, 0]
    normal = np.cross(edge1, edge2)
    length = np.linalg.norm(normal, axis=1)
    live = length > 0
    normal = normal[live] / length[live, None]
    anchor = triangles[live, 0]
    if len(normal) * len(vertices) > CONVEXITY_WORK_LIMIT:
        return True, "scene too large to prove that nothing occludes"
    chunk = max(1, int(2e6 // max(len(vertices), 1)))
    for start in range(0, len(normal), chunk):
        n = normal[start : start + chunk]
        d = vertices @ n.T - np.einsum("td,td->t", anchor[start : start + chunk], n)
        if (d < -tolerance).any():
            return True, "geometry lies behind some surface, so it can block light"
    return False, "scene is a convex enclosure with nothing inside, nothing can block light"


def decide_effects(vpls: VPLSet, triangles: np.ndarray, visibility: str, colour: str, interreflection: str) -> dict[str, EffectDecision]:
    """Occlusion, colour and interreflection decisions, each with its reason."""
    diagonal = float(np.linalg.norm(np.ptp(triangles.reshape(-1, 3), axis=0))) or 1.0
    occludes, why = can_occlude(triangles, 1e-6 * diagonal)
    decisions = {"occlusion": _decide("occlusion", visibility, occludes, why)}

    def grey(values: np.ndarray) -> bool:
        return bool(np.all(values.max(axis=1) - values.min(axis=1) <= 1e-12 * max(float(values.max()), 1e-300)))

    is_grey = grey(vpls.reflectance) and grey(vpls.emission)
    decisions["colour"] = _decide(
        "colour",
        colour,
        not is_grey,
        "every reflectance and emission is grey, one channel solved" if is_grey else "coloured materials, three channels solved",
    )
    reflects = bool((vpls.reflectance > 0).any())
    decisions["interreflection"] = _decide(
        "interreflection",
        interreflection,
        reflects,
        "surfaces reflect light, reflected light is shot on" if reflects else "no surface reflects, only emitters shoot",
    )
    return decisions
