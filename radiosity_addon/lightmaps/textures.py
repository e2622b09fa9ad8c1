"""Lightmap images: element radiosity splatted into texels, grown past chart borders, and 8-bit export."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Lightmap:
    """The baked image of one surface.

    pixels: (height, width, 4) float32 RGBA, scene-linear outgoing radiance (radiosity / pi), so an
            Emission shader of strength 1 shows it; alpha is 1 on covered and dilated texels, 0 elsewhere.
            Row 0 is the bottom of the image (Blender's pixel order); texel (x, y) has its centre at UV
            ((x + 0.5) / width, (y + 0.5) / height).
    uv:     (P, 4, 2) float64 lightmap UVs of the surface's patch corners, the parametrisation the
            pixels belong to (write them as the object's lightmap UV layer).
    """

    name: str
    width: int
    height: int
    pixels: np.ndarray
    uv: np.ndarray


def splat_radiance(width: int, height: int, texel: np.ndarray, radiosity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Write each element's radiosity (W/m^2) into its texel as radiance (/pi).

    texel: (N,) flat texel index y * width + x, or -1 for elements that own no texel.
    Returns (height, width, 3) float32 radiance and the (height, width) coverage mask.
    """
    image = np.zeros((height * width, 3), dtype=np.float64)
    covered = np.zeros(height * width, dtype=bool)
    owns = texel >= 0
    image[texel[owns]] = radiosity[owns] / np.pi
    covered[texel[owns]] = True
    image = np.nan_to_num(image, nan=0.0, posinf=0.0, neginf=0.0)
    return image.reshape(height, width, 3).astype(np.float32), covered.reshape(height, width)


def dilate(image: np.ndarray, covered: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Grow covered texels outwards by `steps` rings: each empty texel next to covered ones takes
    the mean of its covered 8-neighbours, so bilinear filtering at chart borders never mixes in black."""
    image = image.astype(np.float64)
    covered = covered.copy()
    height, width = covered.shape
    shifts = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]
    for _ in range(steps):
        if covered.all():
            break
        padded_image = np.pad(image * covered[..., None], ((1, 1), (1, 1), (0, 0)))
        padded_cover = np.pad(covered, 1).astype(np.float64)
        total = np.zeros_like(image)
        count = np.zeros(covered.shape)
        for dy, dx in shifts:
            total += padded_image[1 + dy : 1 + dy + height, 1 + dx : 1 + dx + width]
            count += padded_cover[1 + dy : 1 + dy + height, 1 + dx : 1 + dx + width]
        grow = (~covered) & (count > 0)
        if not grow.any():
            break
        image[grow] = total[grow] / count[grow][:, None]
        covered = covered | grow
    return image.astype(np.float32), covered


def to_rgba(image: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """(h, w, 3) radiance plus coverage to (h, w, 4) float32 RGBA with alpha = coverage."""
    rgba = np.empty(image.shape[:2] + (4,), dtype=np.float32)
    rgba[..., :3] = image
    rgba[..., 3] = covered
    return rgba
