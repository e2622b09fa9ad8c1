"""Per-element material colours: flat per patch, or looked up in a texture through the material's UVs."""
from __future__ import annotations

import numpy as np

from ..scene import Surface

# Reflectance above this is clamped to it: a closed scene of perfect
# reflectors has no finite solution, and Blender's "white" base colour is exactly 1.0.
REFLECTANCE_CAP = 0.999
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709, for solving coloured scenes in grey


def sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup with repeat, Blender's default: (M, 2) UVs -> (M, 3) colours.
    Row 0 of the texture is its bottom, texel (x, y) centred at ((x + 0.5) / w, (y + 0.5) / h)."""
    height, width = texture.shape[:2]
    x = uv[:, 0] * width - 0.5
    y = uv[:, 1] * height - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x0 = x0.astype(np.int64) % width
    y0 = y0.astype(np.int64) % height
    x1 = (x0 + 1) % width
    y1 = (y0 + 1) % height
    return (
        texture[y0, x0] * (1 - fx) * (1 - fy)
        + texture[y0, x1] * fx * (1 - fy)
        + texture[y1, x0] * (1 - fx) * fy
        + texture[y1, x1] * fx * fy
    )


def material_uv_at(surface: Surface, patch: np.ndarray, position: np.ndarray) -> np.ndarray:
    """The material UV at points on given patches: barycentric coordinates in whichever of the
    patch's (one or two) triangles holds the point best, applied to that triangle's corner UVs."""
    corners = surface.patch_corners[patch]
    is_quad = corners[:, 3] >= 0
    best_uv = np.zeros((len(patch), 2))
    best_score = np.full(len(patch), -np.inf)
    for slots in ((0, 1, 2), (0, 2, 3)):
        use = np.ones(len(patch), bool) if slots == (0, 1, 2) else is_quad
        if not use.any():
            continue
        idx = corners[use][:, list(slots)]
        a, b, c = (surface.positions[idx[:, k]] for k in range(3))
        p = position[use]
        v0, v1, v2 = b - a, c - a, p - a
        d00 = np.einsum("nd,nd->n", v0, v0)
        d01 = np.einsum("nd,nd->n", v0, v1)
        d11 = np.einsum("nd,nd->n", v1, v1)
        d20 = np.einsum("nd,nd->n", v2, v0)
        d21 = np.einsum("nd,nd->n", v2, v1)
        den = d00 * d11 - d01 * d01
        den = np.where(np.abs(den) > 0, den, 1.0)
        beta = (d11 * d20 - d01 * d21) / den
        gamma = (d00 * d21 - d01 * d20) / den
        bary = np.stack([1 - beta - gamma, beta, gamma], axis=1)
        score = bary.min(axis=1)
        uv = np.einsum("nk,nkd->nd", bary, surface.material_uv[patch[use]][:, list(slots)])
        rows = np.flatnonzero(use)
        better = score > best_score[rows]
        best_uv[rows[better]] = uv[better]
        best_score[rows[better]] = score[better]
    return best_uv


def element_colours(surface: Surface, patch: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) reflectance and emission at elements of one surface: the patch's flat values, times the
    texture colour where the patch has a texture."""
    reflectance = surface.reflectance[patch].copy()
    emission = surface.emission[patch].copy()
    textured = (surface.reflectance_texture[patch] >= 0) | (surface.emission_texture[patch] >= 0)
    if not textured.any() or surface.material_uv is None:
        return reflectance, emission
    uv = material_uv_at(surface, patch, position)
    for values, which in ((reflectance, surface.reflectance_texture), (emission, surface.emission_texture)):
        index = which[patch]
        for texture_index in np.unique(index[index >= 0]):
            rows = np.flatnonzero(index == texture_index)
            values[rows] *= sample_texture(surface.textures[int(texture_index)], uv[rows])
    return reflectance, emission
