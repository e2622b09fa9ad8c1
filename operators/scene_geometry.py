"""Items -> engine Surfaces: world-space patches, shading normals, per-face materials and textures.

A patch corner keeps the face corner (loop) it came from, so lightmap coordinates go back to the
evaluated mesh corner by corner. A mirrored transform (negative determinant) reverses each face's
winding, so the front stays the side Cycles shades as the front; normals go through the inverse
transpose of the object matrix, as Cycles transforms them.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..radiosity_addon.scene import NO_CORNER, Surface
from .scene_items import Item, MeshData
from .scene_materials import MaterialRead, flatten


def patch_loops(mesh: MeshData, mirrored: bool) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) face corner (loop) of each patch corner (NO_CORNER for a triangle's fourth) and (P,)
    the face of each patch. Triangles and quads stay whole (a quad is traced as (0, 1, 2), (0, 2, 3),
    Blender's own split); n-gons become Blender's render triangles, which follow concave outlines.
    `mirrored` reverses every patch's winding (first corner kept)."""
    sizes = np.asarray(mesh.polygon_sizes, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    small = np.flatnonzero(sizes <= 4)
    slots = np.arange(4)
    n = sizes[small, None]
    order_in_face = (-slots[None, :]) % n if mirrored else np.broadcast_to(slots, (len(small), 4))
    small_loops = np.where(slots[None, :] < n, starts[small, None] + order_in_face, NO_CORNER)
    triangles = mesh.ngon_triangles[:, [0, 2, 1]] if mirrored else mesh.ngon_triangles
    ngon_loops = np.concatenate([triangles, np.full((len(triangles), 1), NO_CORNER)], axis=1)
    loops = np.concatenate([small_loops.reshape(-1, 4), ngon_loops.reshape(-1, 4)]).astype(np.int64)
    source = np.concatenate([small, mesh.ngon_of_triangle]).astype(np.int64)
    order = np.argsort(source, kind="stable")
    return loops[order], source[order]


def _unit(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return vectors / np.where(length > 0, length, 1.0), length[..., 0] > 0


def world_geometry(mesh: MeshData, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World positions (V, 3), patch corners (P, 4) as vertex indices, their loops (P, 4), the face
    of each patch (P,) and unit shading normals per patch corner (P, 4, 3)."""
    linear, offset = matrix[:3, :3], matrix[:3, 3]
    determinant = float(np.linalg.det(linear))
    loops, source = patch_loops(mesh, determinant < 0)
    positions = mesh.positions @ linear.T + offset
    valid = loops >= 0
    corners = np.where(valid, mesh.loop_vertex[np.maximum(loops, 0)], NO_CORNER)
    normal_matrix = np.linalg.inv(linear).T if abs(determinant) > 0 else linear
    normals, good = _unit(mesh.corner_normals[np.maximum(loops, 0)] @ normal_matrix.T)
    # a corner without a usable shading normal (degenerate face) takes its patch's geometric normal
    p = positions[np.maximum(corners, 0)]
    face_normal, _ = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    normals = np.where((good & valid)[..., None], normals, face_normal[:, None, :])
    normals[~valid] = 0.0
    return positions, corners, loops, source, normals


def texture_fields(name: str, mesh: MeshData, loops: np.ndarray, slot_of_patch: np.ndarray,
                   slot_reads: list[MaterialRead], images: dict[str, np.ndarray | None],
                   notes: list[str]) -> tuple[dict, list[bool]]:
    """The Surface fields textures, material_uv, reflectance_texture and emission_texture (empty when no
    face is textured), and per slot whether its textures could not be mapped (no such UV map)."""
    textures: list[np.ndarray] = []
    index_of: dict[str, int] = {}
    patch_count = len(slot_of_patch)
    material_uv = np.zeros((patch_count, 4, 2))
    reflectance_texture = np.full(patch_count, -1, dtype=np.int64)
    emission_texture = np.full(patch_count, -1, dtype=np.int64)
    unmapped = [False] * len(slot_reads)
    for slot, read in enumerate(slot_reads):
        uses = [u for u in (read.reflectance_texture, read.emission_texture) if u is not None]
        patches = np.flatnonzero(slot_of_patch == slot)
        if not uses or len(patches) == 0:
            continue
        uv_map = uses[0].uv_map
        if len(uses) == 2 and uses[1].uv_map != uv_map:
            notes.append(f"object '{name}': slot {slot} reads its textures through two UV maps; "
                         f"the emission texture uses the Base Color's ('{uv_map or 'active render'}')")
        loop_uv = mesh.uv.get(uv_map or mesh.render_uv or "")
        if loop_uv is None:
            notes.append(f"object '{name}': no UV map '{uv_map or 'active render'}' for its textures; "
                         "used each texture's mean colour")
            unmapped[slot] = True
            continue
        corners = loops[patches]
        material_uv[patches] = np.where((corners >= 0)[..., None], loop_uv[np.maximum(corners, 0)], 0.0)
        for use, target in ((read.reflectance_texture, reflectance_texture), (read.emission_texture, emission_texture)):
            if use is None:
                continue
            if use.image not in index_of:
                index_of[use.image] = len(textures)
                textures.append(images[use.image])
            target[patches] = index_of[use.image]
    fields = {}
    if textures:
        fields = dict(textures=textures, material_uv=material_uv,
                      reflectance_texture=reflectance_texture, emission_texture=emission_texture)
    return fields, unmapped


def item_surface(item: Item, slot_reads: list[MaterialRead], images: dict[str, np.ndarray | None],
                 notes: list[str]) -> tuple[Surface, np.ndarray]:
    """The engine Surface of one item (emission two-sided, as Cycles' mesh emission) and its patch
    corners' loops (P, 4)."""
    positions, corners, loops, source, normals = world_geometry(item.mesh, item.matrix)
    if not slot_reads:
        slot_reads = [MaterialRead((0.8, 0.8, 0.8), (0.0, 0.0, 0.0))]
    slot_of_patch = np.clip(item.mesh.material_index, 0, len(slot_reads) - 1)[source]
    fields, unmapped = texture_fields(item.name, item.mesh, loops, slot_of_patch, slot_reads, images, notes)
    flat = [flatten(r, images) if bad else r for r, bad in zip(slot_reads, unmapped)]
    reflectance = np.array([m.reflectance for m in flat], dtype=np.float64)[slot_of_patch]
    emission = np.array([m.emission for m in flat], dtype=np.float64)[slot_of_patch]
    surface = Surface(name=item.name, positions=positions, patch_corners=corners, reflectance=reflectance,
                      emission=emission, patch_source=source, corner_normals=normals, emission_sides=2,
                      lightmap=item.lightmap_reason is None, lightmap_scale=item.lightmap_scale, **fields)
    return surface, loops


def _as_triangles(surface: Surface) -> Surface:
    """The same surface with every quad split into its two triangles (0, 1, 2) and (0, 2, 3), as it
    is traced: a lighting-only surface writes no coordinates back, so its lightmap layout may split
    a non-planar quad across charts (a NURBS or metaball mesh has many)."""
    quad = np.flatnonzero(surface.is_quad)
    if len(quad) == 0:
        return surface
    corners = surface.patch_corners
    second = np.stack([corners[quad, 0], corners[quad, 2], corners[quad, 3], np.full(len(quad), NO_CORNER)], axis=1)
    first = corners.copy()
    first[quad, 3] = NO_CORNER
    order = np.concatenate([np.arange(surface.patch_count), quad])

    def per_patch(values, slots=None):
        if values is None:
            return None
        values = np.asarray(values)
        if slots is None:
            return values[order]
        extra = values[quad][:, [0, 2, 3, 3]]
        extra[:, 3] = 0
        head = values.copy()
        head[quad, 3] = 0
        return np.concatenate([head, extra])

    return Surface(name=surface.name, positions=surface.positions, patch_corners=np.concatenate([first, second]),
                   reflectance=per_patch(surface.reflectance), emission=per_patch(surface.emission),
                   patch_source=per_patch(surface.patch_source), textures=surface.textures,
                   material_uv=per_patch(surface.material_uv, slots=True),
                   reflectance_texture=per_patch(surface.reflectance_texture),
                   emission_texture=per_patch(surface.emission_texture),
                   corner_normals=per_patch(surface.corner_normals, slots=True),
                   emission_sides=surface.emission_sides, lightmap=False)


def merge_surfaces(name: str, surfaces: list[Surface]) -> Surface:
    """One lighting-only Surface holding several (the copies of one object): fewer, larger parts,
    traced and laid out as triangles."""
    if len(surfaces) == 1:
        return _as_triangles(replace(surfaces[0], name=name))
    offsets = np.cumsum([0] + [len(s.positions) for s in surfaces])
    corners = np.concatenate([np.where(s.patch_corners >= 0, s.patch_corners + o, NO_CORNER)
                              for s, o in zip(surfaces, offsets)])
    textures: list[np.ndarray] = []
    texture_index = []
    for s in surfaces:
        base = len(textures)
        textures.extend(s.textures)
        texture_index.append((np.where(s.reflectance_texture >= 0, s.reflectance_texture + base, -1),
                              np.where(s.emission_texture >= 0, s.emission_texture + base, -1)))
    material_uv = None
    if textures:
        material_uv = np.concatenate([s.material_uv if s.material_uv is not None else np.zeros((s.patch_count, 4, 2))
                                      for s in surfaces])
    return _as_triangles(Surface(
        name=name,
        positions=np.concatenate([s.positions for s in surfaces]),
        patch_corners=corners,
        reflectance=np.concatenate([s.reflectance for s in surfaces]),
        emission=np.concatenate([s.emission for s in surfaces]),
        patch_source=np.concatenate([s.patch_source for s in surfaces]),
        textures=textures,
        material_uv=material_uv,
        reflectance_texture=np.concatenate([t[0] for t in texture_index]),
        emission_texture=np.concatenate([t[1] for t in texture_index]),
        corner_normals=np.concatenate([s.corner_normals for s in surfaces]),
        emission_sides=2,
        lightmap=False,
    ))
