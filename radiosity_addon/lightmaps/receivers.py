"""Receivers: the points where a lightmap's texels take their light, when the light is solved on
coarser elements (bake.py's two-level path).

A texel holds the light arriving at its centre, the value a renderer's bilinear lookup expects at
it: its shadow rays start there, and it weighs incoming light by the shading normal there (smooth
or custom normals, as Cycles shades). (Cycles' own bake jitters its samples over the texel's square
instead, a box filter: across a sharp shadow edge the two differ by what that filter blurs.) A
centre on a chart border (xatlas puts borders on texel centres) is moved a quarter texel into its
own triangle, where the part of the texel on the surface lies: on the border
line itself a floor texel would lie in the plane of the wall it meets and see none of it, or its
rays would leave through that wall.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..preparation.materials import element_colours
from ..rows import Rows
from ..scene import Surface
from .atlas import cover_texels, uv_charts


@dataclass
class Receivers(Rows):
    """Receiver points of the lightmap texels, float64, one row per texel.

    position (R, 3) the texel centre on its triangle; normal (R, 3) that triangle's normal, which
    lifts rays off the surface; shading (R, 3) the shading normal that weighs incoming light;
    surface, patch, texel (R,) which surface, patch and lightmap texel; reflectance and
    emission (R, 3) the material at the centre (textures looked up at full resolution); rotation
    (R, 2) the texel's own random offsets in [0, 1) for the rays it casts, so its light does not
    depend on which other texels it is computed with.
    """

    position: np.ndarray
    normal: np.ndarray
    shading: np.ndarray
    surface: np.ndarray
    patch: np.ndarray
    texel: np.ndarray
    reflectance: np.ndarray
    emission: np.ndarray
    rotation: np.ndarray


def _rotations(count: int, seed: int) -> np.ndarray:
    """(count, 2) random offsets in [0, 1): different for every texel and the same on every run."""
    return np.random.default_rng(seed).random((count, 2))


def texel_receivers(surface: Surface, surface_index: int, seed: int = 0) -> Receivers:
    """The receivers of every texel of `surface.lightmap_uv` whose centre lies on one of its
    triangles; and, for each chart too small to hold a texel centre (a chain link, a screw), the
    texel nearest to the middle of its largest triangle, receiving at that triangle's centroid: so
    every chart gets light (the texels round it are filled from it by dilation)."""
    cover = cover_texels(surface)
    width, height = surface.lightmap_size
    floor = _border_floors(cover)
    texel, owner, bary = cover.texel, cover.owner, _off_chart_borders(cover, floor)
    chart = uv_charts(cover)
    lit_chart = np.zeros(len(cover.usable), dtype=bool)
    lit_chart[chart[owner]] = True
    unlit = np.flatnonzero(cover.usable & ~lit_chart[chart])
    order = unlit[np.lexsort((-cover.area[unlit], chart[unlit]))]  # each unlit chart's largest triangle first
    tiny = order[np.concatenate([[True], chart[order][1:] != chart[order][:-1]])] if len(order) else order
    if len(tiny):
        middle = cover.corner_st[tiny].mean(axis=1)
        x = np.clip(np.rint(middle[:, 0]), 0, width - 1).astype(np.int64)
        y = np.clip(np.rint(middle[:, 1]), 0, height - 1).astype(np.int64)
        order = np.argsort(-cover.area[tiny], kind="stable")  # the largest triangle takes a shared texel
        wanted, first = np.unique((y * width + x)[order], return_index=True)
        free = ~np.isin(wanted, texel)
        texel = np.concatenate([texel, wanted[free]])
        owner = np.concatenate([owner, tiny[order][first][free]])
        bary = np.concatenate([bary, np.full((int(free.sum()), 3), 1.0 / 3.0)])
    corners = cover.corner_xyz[owner]  # (R, 3, 3)
    position = np.einsum("rk,rkd->rd", bary, corners)
    normal = cover.normal[owner]
    patch = cover.patch_of_tri[owner]
    count = len(owner)

    rotation = _rotations(count, seed + surface_index)
    shading = normal
    if surface.corner_normals is not None:
        slots = surface.triangle_corner_slots()[owner]  # (R, 3) corner slots of the owner triangle
        corner_normals = surface.corner_normals[patch[:, None], slots]  # (R, 3, 3)
        interpolated = np.einsum("rk,rkd->rd", bary, corner_normals)
        # A shading normal never turns below the surface: light arrives only from the front.
        interpolated += np.clip(0.05 - np.einsum("rd,rd->r", interpolated, normal), 0.0, None)[:, None] * normal
        length = np.linalg.norm(interpolated, axis=1)
        shading = np.where((length > 1e-12)[:, None], interpolated / np.where(length > 1e-12, length, 1.0)[:, None], normal)
    reflectance, emission = element_colours(surface, patch, position)
    return Receivers(
        position=position,
        normal=normal,
        shading=shading,
        surface=np.full(count, surface_index, dtype=np.int64),
        patch=patch,
        texel=texel,
        reflectance=reflectance,
        emission=emission,
        rotation=rotation,
    )


BORDER_INSET = 0.25  # texels a centre on a chart border moves into its triangle


def _border_floors(cover) -> np.ndarray:
    """(T, 3) for each triangle, the least barycentric coordinate opposite each edge that keeps a
    point BORDER_INSET texels off it if it is a chart border (an edge no other triangle shares in
    the atlas), 0 for an edge inside a chart (at most a third: a triangle smaller than that)."""
    st = cover.corner_st  # (T, 3, 2); edge k is opposite corner k
    start, end = np.roll(st, -1, axis=1), np.roll(st, -2, axis=1)
    scale = 1e3  # texel coordinates to integers (float32 UVs of ~1e4 texels agree to ~1e-3)
    a = np.rint(start * scale).astype(np.int64)
    b = np.rint(end * scale).astype(np.int64)
    first = (a[..., 0] < b[..., 0]) | ((a[..., 0] == b[..., 0]) & (a[..., 1] <= b[..., 1]))
    key = np.where(first[..., None], np.concatenate([a, b], axis=-1), np.concatenate([b, a], axis=-1)).reshape(-1, 4)
    _, inverse, uses = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    border = (uses[inverse.reshape(-1)] == 1).reshape(-1, 3) & cover.usable[:, None]
    length = np.linalg.norm(end - start, axis=2)
    twice_area = np.abs((st[:, 1, 0] - st[:, 0, 0]) * (st[:, 2, 1] - st[:, 0, 1]) - (st[:, 2, 0] - st[:, 0, 0]) * (st[:, 1, 1] - st[:, 0, 1]))
    height = twice_area[:, None] / np.where(length > 0, length, 1.0)  # texels from each edge to its corner
    return np.where(border, np.minimum(BORDER_INSET / np.where(height > 0, height, np.inf), 1.0 / 3.0), 0.0)


def _inset(bary: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (M, 3) raised to at least `floor` (M, 3) each, renormalised."""
    lift = np.clip(floor - bary, 0.0, None)
    return (bary + lift) / (1.0 + lift.sum(axis=1, keepdims=True))


def _off_chart_borders(cover, floor: np.ndarray) -> np.ndarray:
    """(R, 3) barycentric coordinates of the covered texels' centres, each at least BORDER_INSET
    texels from its triangle's edges that are chart borders (`_border_floors`); an edge inside a
    chart keeps its centres where they are."""
    st = cover.corner_st
    scale = 1e3
    a = np.rint(np.roll(st, -1, axis=1) * scale).astype(np.int64)
    b = np.rint(np.roll(st, -2, axis=1) * scale).astype(np.int64)
    border = floor > 0
    bary = _inset(cover.bary, floor[cover.owner])
    # A centre at a corner on the border (where no edge of its own triangle is one) moves a quarter
    # texel towards the triangle's middle, or to it in a triangle smaller than that.
    on_border = np.zeros((len(st), 3), dtype=bool)
    vertex = np.rint(st * scale).astype(np.int64).reshape(-1, 2)
    border_ends = np.concatenate([a[border], b[border]])
    if len(border_ends):
        _, index = np.unique(np.concatenate([border_ends, vertex]), axis=0, return_inverse=True)
        index = index.reshape(-1)
        on_border = np.isin(index[len(border_ends):], index[: len(border_ends)]).reshape(-1, 3)
    tri_st = st[cover.owner]
    point = np.einsum("rk,rkd->rd", bary, tri_st)
    gap = np.linalg.norm(tri_st - point[:, None, :], axis=2)
    near = (on_border[cover.owner] & (gap < BORDER_INSET)).any(axis=1)
    if near.any():
        middle = tri_st[near].mean(axis=1)
        away = np.linalg.norm(middle - point[near], axis=1)
        step = np.where(away > 0, np.minimum(BORDER_INSET / np.where(away > 0, away, 1.0), 1.0), 0.0)[:, None]
        bary[near] = bary[near] + step * (1.0 / 3.0 - bary[near])
    return bary
