"""Receivers: the points where a lightmap's texels take their light, when the light is solved on
coarser elements (bake.py's two-level path).

A texel receives at the centre of its square on the surface, weighing incoming light by the
shading normal there (smooth or custom normals, as Cycles shades), and averages its shadows over
SUBSAMPLES jittered points of its square, as Cycles' bake jitters within the texel. Points of the
square that fall off the texel's patch are pulled back onto its triangle, so a texel on a chart
border never takes light from beyond its own face.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lightmap import INSIDE_TOLERANCE, barycentric, cover_texels
from .materials import vpl_colours
from .scene import Surface

SUBSAMPLE_SIDE = 2  # jittered points per texel side: 2 x 2 strata
SUBSAMPLES = SUBSAMPLE_SIDE * SUBSAMPLE_SIDE


@dataclass
class Receivers:
    """Receiver points of the lightmap texels, float64, one row per texel.

    position (R, 3) the texel centre on its triangle; normal (R, 3) that triangle's normal, which
    lifts rays off the surface; shading (R, 3) the shading normal that weighs incoming light;
    sub_points (R, SUBSAMPLES, 3) jittered points of the texel's square on its patch, where shadow
    rays start; surface, patch, texel (R,) which surface, patch and lightmap texel; reflectance and
    emission (R, 3) the material at the centre (textures looked up at full resolution).
    """

    position: np.ndarray
    normal: np.ndarray
    shading: np.ndarray
    sub_points: np.ndarray
    surface: np.ndarray
    patch: np.ndarray
    texel: np.ndarray
    reflectance: np.ndarray
    emission: np.ndarray

    def __len__(self) -> int:
        return len(self.texel)

    @staticmethod
    def concatenate(parts: list["Receivers"]) -> "Receivers":
        return Receivers(**{name: np.concatenate([getattr(p, name) for p in parts]) for name in Receivers.__dataclass_fields__})

    def select(self, rows: np.ndarray | slice) -> "Receivers":
        return Receivers(**{name: getattr(self, name)[rows] for name in Receivers.__dataclass_fields__})


def _subsample_offsets(count: int, seed: int) -> np.ndarray:
    """(count, SUBSAMPLES, 2) jittered offsets in texel units, one per cell of a 2 x 2 grid over
    the texel square [-0.5, 0.5]^2, different for every texel and the same on every run."""
    rng = np.random.default_rng(seed)
    cells = np.stack(np.meshgrid(np.arange(SUBSAMPLE_SIDE), np.arange(SUBSAMPLE_SIDE), indexing="xy"), axis=-1).reshape(-1, 2)
    return (cells[None] + rng.random((count, SUBSAMPLES, 2))) / SUBSAMPLE_SIDE - 0.5


def texel_receivers(surface: Surface, surface_index: int, seed: int = 0) -> Receivers:
    """The receivers of every texel of `surface.lightmap_uv` whose centre lies on one of its triangles."""
    cover = cover_texels(surface)
    width = surface.lightmap_size[0]
    owner, bary = cover.owner, cover.bary
    corners = cover.corner_xyz[owner]  # (R, 3, 3)
    position = np.einsum("rk,rkd->rd", bary, corners)
    normal = cover.normal[owner]
    patch = cover.patch_of_tri[owner]
    count = len(owner)

    # Jittered points: texel coordinates mapped through the owner triangle where they stay on it (or
    # on the patch's other triangle, for a quad), else clamped back onto the owner triangle.
    centre_st = np.stack([cover.texel % width, cover.texel // width], axis=1).astype(np.float64)
    st = centre_st[:, None, :] + _subsample_offsets(count, seed + surface_index)  # (R, S, 2)
    flat = st.reshape(-1, 2)
    rep = np.repeat(np.arange(count), SUBSAMPLES)
    tri_st = cover.corner_st[owner][rep]
    sub_bary = barycentric(flat, tri_st[:, 0], tri_st[:, 1], tri_st[:, 2])
    sub_corners = corners[rep]
    outside = ~(sub_bary >= -INSIDE_TOLERANCE).all(axis=1)
    if outside.any():
        second = _second_triangle(surface)[owner[rep[outside]]]  # the patch's other triangle, or -1
        rows = np.flatnonzero(outside)
        has = second >= 0
        if has.any():
            other_st = cover.corner_st[second[has]]
            other_bary = barycentric(flat[rows[has]], other_st[:, 0], other_st[:, 1], other_st[:, 2])
            on_other = (other_bary >= -INSIDE_TOLERANCE).all(axis=1)
            take = rows[has][on_other]
            sub_bary[take] = other_bary[on_other]
            sub_corners[take] = cover.corner_xyz[second[has][on_other]]
            outside[take] = False
        clamped = np.clip(sub_bary[outside], 0.0, None)
        sub_bary[outside] = clamped / np.maximum(clamped.sum(axis=1, keepdims=True), 1e-300)
    sub_points = np.einsum("mk,mkd->md", sub_bary, sub_corners).reshape(count, SUBSAMPLES, 3)

    shading = normal
    if surface.corner_normals is not None:
        slots = surface.triangle_corner_slots()[owner]  # (R, 3) corner slots of the owner triangle
        corner_normals = surface.corner_normals[patch[:, None], slots]  # (R, 3, 3)
        interpolated = np.einsum("rk,rkd->rd", bary, corner_normals)
        # A shading normal never turns below the surface: light arrives only from the front.
        interpolated += np.clip(0.05 - np.einsum("rd,rd->r", interpolated, normal), 0.0, None)[:, None] * normal
        length = np.linalg.norm(interpolated, axis=1)
        shading = np.where((length > 1e-12)[:, None], interpolated / np.where(length > 1e-12, length, 1.0)[:, None], normal)
    reflectance, emission = vpl_colours(surface, patch, position)
    return Receivers(
        position=position,
        normal=normal,
        shading=shading,
        sub_points=sub_points,
        surface=np.full(count, surface_index, dtype=np.int64),
        patch=patch,
        texel=cover.texel,
        reflectance=reflectance,
        emission=emission,
    )


def _second_triangle(surface: Surface) -> np.ndarray:
    """(T,) for each triangle of `Surface.triangles`, the other triangle of its quad patch, or -1."""
    count = surface.patch_count
    quads = np.flatnonzero(surface.is_quad)
    other = np.full(count + len(quads), -1, dtype=np.int64)
    second = count + np.arange(len(quads))
    other[quads] = second
    other[second] = quads
    return other
