"""Checks before a bake: every input the engine cannot bake is refused with one line naming the
object or setting at fault, and a bake that would not fit in memory is refused before it allocates."""
from __future__ import annotations

import math

import numpy as np

from .. import resources
from ..scene import AREA_SHAPES, LAMP_KINDS, Lamp, Scene, Surface
from ..settings import BakeInputError, BakeSettings

# element arrays, footprints, and the node and pair links of the hierarchical solve with its walk's
# temporaries: tracemalloc's peak over a bake was 34 KB per element at 3k elements and 43 KB at 9.4k; the
# process's peak resident set (Embree's BVH and the interpreter included) was 82-90 KB per element at
# 70.7k over two runs (links per element grow slowly with N).
BYTES_PER_ELEMENT = 96 * 1024
# A texel lit from the elements: its receiver (centre, normals, jittered points, material), its
# direct light, its interpolation weights and the lightmap's float RGBA; the Cornell box at 1.0M
# texels peaked at 1.25 GB (all of the process).
BYTES_PER_TEXEL = 1536
# A patch: its triangles, Embree's copy and BVH, and the orientation probes from both sides.
BYTES_PER_PATCH = 2048
# Solve elements per area over the spacing squared, at most: merged elements measured 0.5-0.8
# (merging.py), texels of an atlas at the spacing 1.0-1.3 (padding and partly covered texels).
ELEMENTS_PER_SPACING_SQUARED = 1.3


def surface_area(surface: Surface) -> np.ndarray:
    tris, patch_of_tri = surface.triangles()
    corners = surface.positions[tris]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    per_patch = np.zeros(surface.patch_count)
    np.add.at(per_patch, patch_of_tri, area)
    return per_patch


def check_scene(scene: Scene, settings: BakeSettings, notes: list[str]) -> None:
    """Raise BakeInputError naming the object or setting at fault, before any heavy work.
    Reflectance in (REFLECTANCE_CAP, 1] will be clamped to the cap (noted when the elements are placed)."""
    settings.validate()
    if not scene.surfaces:
        raise BakeInputError("the scene has no visible mesh object with faces to bake")
    total_area = texel_area = 0.0
    patches = 0
    has_emitter = False
    for surface in scene.surfaces:
        area = _check_surface(surface)
        has_emitter |= bool((surface.emission.max(axis=1) * area > 0).any())
        total_area += float(area.sum())
        texel_area += float(area.sum()) / settings.texel_for(surface.lightmap_scale) ** 2
        patches += surface.patch_count
    for lamp in scene.lamps:
        _check_lamp(lamp)
    if not np.isfinite(scene.sky).all() or (scene.sky < 0).any():
        raise BakeInputError("the world (sky) colour must be finite and non-negative")
    has_light = has_emitter or any(lamp.power > 0 and lamp.colour.max() > 0 for lamp in scene.lamps) or scene.sky.max() > 0
    if not has_light:
        raise BakeInputError("the scene has no light: no emitting material, no lamp and no world light")
    _check_memory(settings, total_area, texel_area, patches)


def _check_surface(surface: Surface) -> np.ndarray:
    """Raise BakeInputError if the engine cannot bake the surface; returns its area per patch."""
    name = surface.name
    if surface.patch_count == 0:
        raise BakeInputError(f"object '{name}' has no faces")
    if not np.isfinite(surface.positions).all():
        raise BakeInputError(f"object '{name}' has NaN or infinite vertex positions")
    corners = surface.patch_corners
    used = np.where(corners < 0, 0, corners)
    if corners.min(initial=0) < -1 or used.max(initial=0) >= len(surface.positions):
        raise BakeInputError(f"object '{name}' has faces that index missing vertices")
    for label, values in (("reflectance", surface.reflectance), ("emission", surface.emission)):
        if not np.isfinite(values).all():
            raise BakeInputError(f"object '{name}' has a NaN or infinite {label}")
        if (values < 0).any():
            raise BakeInputError(f"object '{name}' has a negative {label}")
    if (surface.reflectance > 1.0).any():
        raise BakeInputError(f"object '{name}' has a reflectance above 1, which would create energy")
    _check_textures(surface)
    area = surface_area(surface)
    if not area.sum() > 0:
        raise BakeInputError(f"object '{name}' has zero surface area")
    if surface.lightmap_uv is not None and (surface.lightmap_size is None or min(surface.lightmap_size) < 1):
        raise BakeInputError(f"object '{name}' has lightmap UVs but no lightmap size")
    scale = surface.lightmap_scale
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise BakeInputError(f"object '{name}' has a lightmap scale of {scale!r}; it must be a positive number")
    return area


def _check_memory(settings: BakeSettings, total_area: float, texel_area: float, patches: int) -> None:
    """Refuse a bake that would not fit in memory, naming the setting to make larger: its elements
    over `total_area`, its texels over `texel_area` (the surfaces' area in texels) and its `patches`."""
    elements = ELEMENTS_PER_SPACING_SQUARED * total_area / settings.spacing**2
    texels = ELEMENTS_PER_SPACING_SQUARED * texel_area
    need = elements * BYTES_PER_ELEMENT + texels * BYTES_PER_TEXEL + patches * BYTES_PER_PATCH
    limit = settings.max_memory_bytes if settings.max_memory_bytes is not None else memory_limit()
    if need > limit:
        setting = "spacing" if elements * BYTES_PER_ELEMENT >= texels * BYTES_PER_TEXEL else "texel_size"
        value = settings.spacing if setting == "spacing" else (settings.texel_size or settings.spacing)
        raise BakeInputError(
            f"setting '{setting}' = {value:g} needs about {elements:,.0f} points, {texels:,.0f} texels and "
            f"{need / 2**30:.1f} GiB, more than the {limit / 2**30:.1f} GiB this bake may use; use a larger {setting}"
        )


def _check_lamp(lamp: Lamp) -> None:
    if lamp.kind not in LAMP_KINDS:
        raise BakeInputError(f"lamp '{lamp.name}' has unknown kind {lamp.kind!r}; expected one of {LAMP_KINDS}")
    numbers = np.concatenate([lamp.colour, lamp.position, lamp.direction, lamp.axis_u, np.asarray(lamp.size, float),
                              [lamp.power, lamp.radius, lamp.spot_size, lamp.spot_blend]])
    if not np.isfinite(numbers).all():
        raise BakeInputError(f"lamp '{lamp.name}' has a NaN or infinite setting")
    if lamp.power < 0 or (lamp.colour < 0).any() or lamp.radius < 0:
        raise BakeInputError(f"lamp '{lamp.name}' has a negative power, colour or radius")
    if not np.isclose(np.linalg.norm(lamp.direction), 1.0):
        raise BakeInputError(f"lamp '{lamp.name}' has no direction")
    if lamp.kind == "area":
        if lamp.shape not in AREA_SHAPES:
            raise BakeInputError(f"lamp '{lamp.name}' has unknown shape {lamp.shape!r}; expected one of {AREA_SHAPES}")
        if min(lamp.size) <= 0 or not np.isclose(np.linalg.norm(lamp.axis_u), 1.0):
            raise BakeInputError(f"area lamp '{lamp.name}' needs a positive size and an axis in its plane")


def _check_textures(surface: Surface) -> None:
    name = surface.name
    for label in ("reflectance_texture", "emission_texture"):
        index = getattr(surface, label)
        if (index >= len(surface.textures)).any() or (index < -1).any():
            raise BakeInputError(f"object '{name}' refers to a texture it does not have ({label})")
        if (index >= 0).any() and surface.material_uv is None:
            raise BakeInputError(f"object '{name}' has textured faces but no material UVs")
    for texture in surface.textures:
        if texture.size == 0 or not np.isfinite(texture).all() or (texture < 0).any():
            raise BakeInputError(f"object '{name}' has a texture that is empty, negative, NaN or infinite")
    if surface.material_uv is not None and not np.isfinite(surface.material_uv).all():
        raise BakeInputError(f"object '{name}' has NaN or infinite material UVs")


def memory_limit() -> float:
    """Bytes a bake may plan to use: 3/4 of what this process may use at most (the smallest of
    physical RAM, RLIMIT_AS and its cgroup's limit; resources.py), leaving room for Blender."""
    limit = resources.memory_limit_bytes()
    return 0.75 * (limit if limit is not None else 8 * 2**30)
