"""The scene as the engine bakes it, and the way back for what the bake returns.

Three things are normalised before anything else runs:
- The scene is moved so its bounding box is centred on the origin (in float64), so a scene placed
  far from the origin hands float32 code (xatlas, Embree) the same numbers as one at the origin.
- A planar quad that is concave at corner 0 or 2 is split along its other diagonal, as Blender
  renders it: its corners are rotated by one, since a quad patch is traced as (0, 1, 2), (0, 2, 3).
- Faces are turned to the side the scene is on (orientation.py).
Each patch's corners keep a record of where they came from, so the lightmap UVs a bake returns are
put back in the order of the caller's own corners.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..scene import Scene, Surface
from ..transport.visibility import Visibility
from .orientation import orient

REVERSED = {4: np.array([0, 3, 2, 1]), 3: np.array([0, 2, 1, 3])}


@dataclass
class Prepared:
    """The scene to bake; order[s] (P, 4): corner slot k of patch p of surface s is the caller's
    slot order[s][p, k]; centre: what was subtracted from every position; back_lit[s] (P,): patches
    whose side not baked reflects light too, back_emits[s] (P,): patches whose side not baked emits
    towards something (`back_sheets`)."""

    scene: Scene
    order: list[np.ndarray]
    centre: np.ndarray
    back_lit: list[np.ndarray]
    back_emits: list[np.ndarray]

    def caller_uv(self, index: int, uv: np.ndarray) -> np.ndarray:
        """(P, 4, 2) per-corner values of surface `index` back in the caller's corner order."""
        out = np.empty_like(uv)
        rows = np.arange(len(uv))[:, None]
        out[rows, self.order[index]] = uv
        return out


def _concave_rotation(surface: Surface) -> np.ndarray:
    """(P,) quads whose diagonal 0-2 lies outside them (the triangles (0, 1, 2) and (0, 2, 3) face
    opposite ways), which Blender splits along 1-3 instead."""
    corners = surface.patch_corners
    quad = corners[:, 3] >= 0
    xyz = surface.positions[np.where(corners < 0, corners[:, :1], corners)]
    first = np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0])
    second = np.cross(xyz[:, 2] - xyz[:, 0], xyz[:, 3] - xyz[:, 0])
    return quad & (np.einsum("pd,pd->p", first, second) < 0)


def reorder(surface: Surface, order: np.ndarray, turned: np.ndarray) -> Surface:
    """The surface with each patch's corners taken in `order` ((P, 4) caller slots), the shading
    normals of `turned` patches reversed with them."""
    rows = np.arange(surface.patch_count)[:, None]
    corners = surface.patch_corners[rows, order]
    fields = dict(patch_corners=corners)
    for name in ("lightmap_uv", "material_uv"):
        value = getattr(surface, name)
        if value is not None:
            fields[name] = value[rows, order]
    if surface.corner_normals is not None:
        normals = surface.corner_normals[rows, order]
        normals[turned] *= -1.0
        fields["corner_normals"] = normals
    return replace(surface, **fields)


def recentred(scene: Scene) -> tuple[Scene, np.ndarray]:
    """The scene moved so its surfaces' bounding box is centred on the origin, and the move."""
    positions = np.concatenate([s.positions for s in scene.surfaces])
    centre = 0.5 * (positions.min(axis=0) + positions.max(axis=0))
    surfaces = [replace(s, positions=s.positions - centre) for s in scene.surfaces]
    lamps = [replace(lamp, position=lamp.position - centre) for lamp in scene.lamps]
    return Scene(surfaces, lamps, scene.sky, None if scene.viewpoint is None else scene.viewpoint - centre), centre


def concave_quads_split(scene: Scene) -> tuple[Scene, list[np.ndarray]]:
    """Concave quads rotated by one corner; returns the scene and each surface's corner order."""
    surfaces, orders = [], []
    for surface in scene.surfaces:
        order = np.tile(np.arange(4), (surface.patch_count, 1))
        concave = _concave_rotation(surface)
        order[concave] = np.array([1, 2, 3, 0])
        surfaces.append(reorder(surface, order, np.zeros(surface.patch_count, dtype=bool)) if concave.any() else surface)
        orders.append(order)
    return Scene(surfaces, scene.lamps, scene.sky, scene.viewpoint), orders


def turned(scene: Scene, orders: list[np.ndarray], flips: list[np.ndarray]) -> tuple[Scene, list[np.ndarray]]:
    """Each surface with its `flips` patches' winding reversed (corner 0 kept), and the composed orders."""
    surfaces, composed = [], []
    for surface, order, flip in zip(scene.surfaces, orders, flips):
        if not flip.any():
            surfaces.append(surface)
            composed.append(order)
            continue
        local = np.tile(np.arange(4), (surface.patch_count, 1))
        is_quad = surface.patch_corners[:, 3] >= 0
        local[flip & is_quad] = REVERSED[4]
        local[flip & ~is_quad] = REVERSED[3]
        surfaces.append(reorder(surface, local, flip))
        composed.append(np.take_along_axis(order, local, axis=1))
    return Scene(surfaces, scene.lamps, scene.sky), composed


def prepare(scene: Scene) -> tuple[Prepared, list[str], Visibility]:
    """The scene normalised for the bake (module docstring), report lines on the faces turned, and a
    tracer of all its triangles as turned: the side a ray meets (`Visibility.first_hits`,
    `side_normals`) is the turned winding's, the side that is baked."""
    scene, centre = recentred(scene)
    scene, orders = concave_quads_split(scene)
    tris, tri_patch, _ = scene.triangles()
    tracer = Visibility(tris, triangle_patch=tri_patch)
    orientation = orient(scene, tracer, tri_patch, viewpoint=scene.viewpoint)
    if any(flip.any() for flip in orientation.flip):
        scene, orders = turned(scene, orders, orientation.flip)
        tris, tri_patch, _ = scene.triangles()
        tracer = Visibility(tris, triangle_patch=tri_patch)
    return Prepared(scene, orders, centre, orientation.back_lit, orientation.back_emits), orientation.notes, tracer


def back_sheets(prepared: Prepared, emit: bool) -> list[Surface]:
    """For each surface with back-lit patches, those patches turned over as a surface that lights
    and shadows the rest but gets no lightmap: Cycles reflects light off both sides of every face.
    When `emit` (a solve that shoots the emitters' light itself, rather than lighting texels
    directly from both sides), the faces of a two-sided emitter whose other side looks at something
    are turned over too, and emit."""
    sheets = []
    for surface, lit, emitting in zip(prepared.scene.surfaces, prepared.back_lit, prepared.back_emits):
        emits = emitting & emit
        which = lit | emits
        if not which.any():
            continue
        corners = surface.patch_corners[which].copy()
        quad = corners[:, 3] >= 0
        corners[quad] = corners[quad][:, REVERSED[4]]
        corners[~quad] = corners[~quad][:, REVERSED[3]]
        emission = np.where(emits[which, None], surface.emission[which], 0.0)
        sheets.append(Surface(f"{surface.name} (back)", surface.positions, corners, surface.reflectance[which], emission,
                              lightmap=False))
    return sheets
