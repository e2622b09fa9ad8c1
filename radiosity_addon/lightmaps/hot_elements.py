"""The few elements so much brighter than the rest that the shadows of their light need the texels'
own rays: the inside of a lampshade lit by its bulb.

A texel takes its bounced light from the elements around it (texel_light.interpolation_stencil), and
elements a spacing apart cannot hold a shadow smaller than that. Light reflected by wide, dim
surfaces casts soft shadows and loses little, but a small surface much brighter than the rest casts
sharp ones: a chair seat's shadow on the floor under a lampshade. Those elements (`hot_elements`)
light the texels as the virtual point lights of instant radiosity do (Keller, SIGGRAPH 97): a
shadow ray from each texel to each, and its point-to-disc factor (`point_factors`).

The solve keeps its own factors. A texel that interpolates keeps the light its elements give it and
takes, for each hot element, the difference its own ray makes: that element's light there by its
ray less the interpolation of the same at its elements (`corrections`). Where the texel and its
elements all see the element the difference is only the interpolation's, and is left out. A texel
that gathers takes a hot element's light from its ray instead of from its gathering rays that land
on it (32 rays make a small bright source noisy). Both are fixed weights on the solved values, so
previews follow the solve as before.
"""
from __future__ import annotations

import numpy as np

from ..elements.sampling import ElementSet
from ..preparation.materials import LUMINANCE
from ..transport.visibility import Visibility
from .stencil import Stencil

HOT_ELEMENTS = 8  # at most this many elements light the texels by their own rays
# An element is hot where the light it reflects straight from the lamps, sky and emitters, per area,
# is at least HOT_RATIO times the scene's mean, and it sends at least HOT_POWER of all of that light.
HOT_RATIO = 8.0
HOT_POWER = 0.005


def hot_elements(elements: ElementSet, direct: np.ndarray) -> np.ndarray:
    """The elements (indices, brightest power first) whose reflected direct light, reflectance times
    `direct` (N, 3) irradiance, is at least HOT_RATIO times the scene's mean per area and HOT_POWER
    of the whole: at most HOT_ELEMENTS."""
    reflected = (elements.reflectance * direct) @ LUMINANCE
    power = elements.area * reflected
    total = float(power.sum())
    if total <= 0:
        return np.zeros(0, dtype=np.int64)
    mean = total / float(elements.area.sum())
    hot = np.flatnonzero((reflected >= HOT_RATIO * mean) & (power >= HOT_POWER * total))
    return hot[np.argsort(-power[hot], kind="stable")][:HOT_ELEMENTS]


def point_factors(points: np.ndarray, normals: np.ndarray, elements: ElementSet, hot: np.ndarray) -> np.ndarray:
    """(M, H) the irradiance at each point (facing `normals`) per unit radiosity of each hot element,
    unoccluded: the factor of a disc of the element's area facing along its normal, A cos cos /
    (pi d^2 + A) (exact on the disc's axis), 0 behind either."""
    offset = elements.position[hot][None] - points[:, None]  # (M, H, 3) from the point to the element
    distance2 = np.einsum("mhd,mhd->mh", offset, offset)
    distance = np.sqrt(np.maximum(distance2, 1e-300))
    receiving = np.einsum("mhd,md->mh", offset, normals) / distance
    sending = -np.einsum("mhd,hd->mh", offset, elements.normal[hot]) / distance
    area = elements.area[hot][None]
    return np.where((receiving > 0) & (sending > 0), area * receiving * sending / (np.pi * distance2 + area), 0.0)


def texel_rays(points: np.ndarray, normals: np.ndarray, lift: np.ndarray, elements: ElementSet, hot: np.ndarray,
               visibility: Visibility | None) -> Stencil:
    """Each point's light from each hot element it sees (`point_factors` times a shadow ray, ends
    lifted as interpolation_stencil lifts them): rows the points, cols the elements. Empty without
    occlusion (`visibility` None: no shadows, the elements' interpolated light is the texels')."""
    if visibility is None or not len(hot) or not len(points):
        return Stencil(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), len(points))
    factor = point_factors(points, normals, elements, hot)
    rows, k = np.nonzero(factor > 0)
    seen = visibility.visible_lifted(visibility.lift(points[rows], lift[rows]),
                                     visibility.lift(elements.position[hot[k]], elements.normal[hot[k]]))
    return Stencil(rows[seen], hot[k[seen]], factor[rows[seen], k[seen]], len(points))


def corrections(positions: np.ndarray, elements: ElementSet, hot: np.ndarray, near: float, visibility: Visibility,
                stencil: Stencil, gathering: Stencil, rays: Stencil) -> Stencil:
    """The texels' gathering stencil (weights on the solved values) with the hot elements' light by
    each texel's own ray (`rays`, `texel_rays`), for the texels at `positions` farther than `near`
    (and twice the element's size) from a hot element, where one point stands for it: a texel that
    interpolates (`stencil`) takes the difference its ray makes, its own light from the element
    less the interpolation of its elements' (each by its ray; entries only where the texel or one
    of its elements does not see the element); a gathering texel takes its own in place of its
    gathering rays that land on the element."""
    count = stencil.receivers
    if not len(hot):
        return gathering
    seen = visibility.visible_lifted(
        np.repeat(visibility.lift(elements.position, elements.normal), len(hot), axis=0),
        np.tile(visibility.lift(elements.position[hot], elements.normal[hot]), (len(elements), 1))).reshape(-1, len(hot))
    seen &= np.arange(len(elements))[:, None] != hot[None]
    modelled = point_factors(elements.position, elements.normal, elements, hot) * seen  # (N, H) the elements' own
    reach = np.maximum(near, 2.0 * np.sqrt(elements.area[hot]))
    far = np.stack([np.einsum("md,md->m", positions - elements.position[h], positions - elements.position[h]) > r * r
                    for h, r in zip(hot, reach)], axis=1)  # (T, H)
    number = np.full(len(elements), -1)
    number[hot] = np.arange(len(hot))
    gathers = np.zeros(count, dtype=bool)
    gathers[gathering.rows] = True
    interpolating = np.bincount(stencil.rows, minlength=count) > 0
    k_of = number[gathering.cols]
    keep = (k_of < 0) | ~far[gathering.rows, np.maximum(k_of, 0)]
    rows, cols, weights = [gathering.rows[keep]], [gathering.cols[keep]], [gathering.weights[keep]]
    for k, element in enumerate(hot):
        mine = number[rays.cols] == k
        lit = np.zeros(count)
        lit[rays.rows[mine]] = rays.weights[mine]
        brought = np.bincount(stencil.rows, stencil.weights * modelled[stencil.cols, k], minlength=count)
        all_seen = np.bincount(stencil.rows, stencil.weights * seen[stencil.cols, k], minlength=count) >= 1.0 - 1e-9
        value = np.where(gathers, lit, lit - brought)
        changed = np.flatnonzero(far[:, k] & (gathers | (interpolating & ~((lit > 0) & all_seen))) & (value != 0))
        rows.append(changed)
        cols.append(np.full(len(changed), element))
        weights.append(value[changed])
    return Stencil(np.concatenate(rows), np.concatenate(cols), np.concatenate(weights), count)
