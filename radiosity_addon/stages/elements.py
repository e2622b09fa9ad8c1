"""Stages 2 and 3, the elements: each surface's solve elements (the texels of its lightmap atlas at the
spacing, or merged from a detailed mesh's triangles) with the back sheets, then the one set the solve
runs on, coincident layers shared and unreachable patches left out."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..elements.coincident import share_coincident
from ..elements.merging import merge_elements, triangles_per_texel
from ..elements.sampling import ElementSet, place_elements
from ..geometry import triangle_normals
from ..lightmaps.atlas import parametrize
from ..lightmaps.atlas_worker import AtlasWorker
from ..preparation.checks import surface_area
from ..preparation.materials import REFLECTANCE_CAP, element_colours
from ..preparation.prepare import Prepared, back_sheets
from ..progress import Tracker
from ..report import BakeReport, EffectDecision
from ..scene import Scene, Surface
from ..settings import BakeSettings
from ..transport.direct import area_lamp_polygon
from ..transport.effects import decide, reachable_patches
from ..transport.visibility import RAY_OFFSET

# A surface with more patches than this per texel of the spacing is solved on merged elements
# (merging.py): its lightmap atlas at the spacing would hold far more texels than its area needs.
MERGE_ABOVE_TRIANGLES_PER_TEXEL = 0.5
# ... and so is one whose atlas at the spacing still holds more elements than this many times its area
# over the spacing squared (a coarse mesh cut into many small charts), plus a few per chart.
FRAGMENTED_ATLAS = 3.0


@dataclass
class ElementLayouts:
    """Each surface's elements (`parts`) and, where they are its atlas's texels, that atlas
    (`layouts[s]`: UVs and size, else None); `scene` has the back sheets after the `baked` surfaces;
    `two_level`: texels will be lit from the elements rather than be them."""

    scene: Scene
    parts: list[ElementSet]
    layouts: list
    baked: int
    two_level: bool
    diagonal: float


@dataclass
class Elements:
    """The elements the solve runs on, the decision on unreachable surfaces, and the scene's
    triangles (`triangles`, the patch of each, each surface's first patch)."""

    elements: ElementSet
    unreachable: EffectDecision
    triangles: np.ndarray
    triangle_patch: np.ndarray
    patch_base: np.ndarray


def lay_out_elements(prepared: Prepared, settings: BakeSettings, atlases: AtlasWorker, tracker: Tracker,
                     report: BakeReport) -> ElementLayouts:
    """The elements of every surface and back sheet; reflectance above REFLECTANCE_CAP is clamped, with a note."""
    scene = prepared.scene
    corners = np.concatenate([s.positions for s in scene.surfaces])
    low = corners.min(axis=0)
    parts, layouts = [], []
    for index, surface in enumerate(scene.surfaces):
        part, layout = _surface_elements(surface, index, settings, low, atlases)
        layouts.append(layout)
        if (part.reflectance > REFLECTANCE_CAP).any():  # flat or textured (a texture times a factor)
            report.notes.append(f"object '{surface.name}': reflectance above {REFLECTANCE_CAP} clamped to {REFLECTANCE_CAP}")
        part.reflectance = np.minimum(part.reflectance, REFLECTANCE_CAP)
        parts.append(part)
        tracker.tell(0.3 * (index + 1) / len(scene.surfaces), "lightmap UVs")
    two_level = _two_level(settings, scene, any(layout is None for layout in layouts))
    # Faces whose other side reflects light too get it as a lighting-only sheet (Cycles lights both sides).
    baked = len(scene.surfaces)
    sheets = back_sheets(prepared, emit=not two_level)
    for index, sheet in enumerate(sheets, start=baked):
        part, layout = _surface_elements(sheet, index, settings, low, atlases)
        part.reflectance = np.minimum(part.reflectance, REFLECTANCE_CAP)
        parts.append(part)
        layouts.append(layout)
    if sheets:
        scene = Scene(scene.surfaces + sheets, scene.lamps, scene.sky)
    diagonal = float(np.linalg.norm(corners.max(axis=0) - low)) or 1.0
    return ElementLayouts(scene, parts, layouts, baked, two_level, diagonal)


def sample_elements(laid: ElementLayouts, settings: BakeSettings, report: BakeReport) -> Elements:
    """One element set. Coincident layers (duplicated faces, an emitter laid on its ceiling) shoot as one
    surface; planes closer than the visibility ray offset are one plane, since rays cannot tell them apart."""
    elements = ElementSet.concatenate(laid.parts)
    if len(laid.scene.surfaces) > laid.baked:
        elements = _without_sheets_on_faces(elements, laid, report)
    elements = share_coincident(elements, RAY_OFFSET * laid.diagonal)
    elements, unreachable = _drop_unreachable(laid.scene, elements, settings.unreachable)
    report.vpl_count = len(elements)
    report.patch_count = sum(s.patch_count for s in laid.scene.surfaces)
    triangles, triangle_patch, patch_base = laid.scene.triangles()
    return Elements(elements, unreachable, triangles, triangle_patch, patch_base)


def _without_sheets_on_faces(elements: ElementSet, laid: ElementLayouts, report: BakeReport) -> ElementSet:
    """A back sheet lying on another face turned its way (the other half of a wall of two faces back
    to back) is that face already: those of its elements go. The report counts the faces left lit from both sides."""
    shared = share_coincident(elements, RAY_OFFSET * laid.diagonal)
    lies_on = (elements.surface >= laid.baked) & (shared.area < elements.area * (1.0 - 1e-9))
    elements = elements.select(~lies_on)
    back = elements.surface >= laid.baked
    faces = len(np.unique(np.stack([elements.surface[back], elements.patch[back]], axis=1), axis=0)) if back.any() else 0
    if faces:
        report.notes.append("1 face also reflects (or emits) light from its other side, as in Cycles" if faces == 1 else
                            f"{faces} faces also reflect (or emit) light from their other side, as in Cycles")
    return elements


def _surface_elements(surface: Surface, index: int, settings: BakeSettings, origin: np.ndarray, atlases: AtlasWorker):
    """A surface's solve elements and, when they are the texels of its lightmap atlas at the
    spacing, that atlas's UVs and size (else None: merged elements, merging.py)."""
    spacing = settings.spacing
    may_merge = surface.lightmap_uv is None and settings.two_level != "off"  # "off": every texel an element
    if may_merge and triangles_per_texel(surface, spacing) > MERGE_ABOVE_TRIANGLES_PER_TEXEL:
        return merge_elements(surface, index, spacing, origin), None
    if surface.lightmap_uv is None:
        layout = parametrize(surface, spacing, settings.padding, atlases)
    else:
        layout = (surface.lightmap_uv, tuple(surface.lightmap_size))
    sampled = replace(surface, lightmap_uv=layout[0], lightmap_size=layout[1])
    part = place_elements(sampled, index)
    if may_merge and len(part) > FRAGMENTED_ATLAS * surface_area(surface).sum() / spacing**2 + 64:
        return merge_elements(surface, index, spacing, origin), None
    if (sampled.reflectance_texture >= 0).any() or (sampled.emission_texture >= 0).any():
        part.reflectance, part.emission = element_colours(sampled, part.patch, part.position)
    return part, layout


def _smooth_shaded(surface: Surface) -> bool:
    """Whether the surface's shading normals bend away from its faces' (by more than ~2 degrees)."""
    if surface.corner_normals is None:
        return False
    tris, patch_of_tri = surface.triangles()
    normal, _ = triangle_normals(surface.positions[tris])
    slots = surface.triangle_corner_slots()
    shading = surface.corner_normals[patch_of_tri[:, None], slots]  # (T, 3, 3)
    return bool((np.einsum("tkd,td->tk", shading, normal) < 0.9994).any())


def _two_level(settings: BakeSettings, scene: Scene, merged: bool) -> bool:
    """Whether the light is solved on elements at the spacing and each texel lit from them: when
    asked, or when the lightmap has a texel size of its own (every bake from Blender), some surface
    is solved on merged elements, or some surface is smooth-shaded (texels then weigh light by
    their own shading normals). Otherwise every texel is an element (the analytic checks)."""
    if settings.two_level != "auto":
        return settings.two_level == "on"
    return settings.texel_size is not None or merged or any(_smooth_shaded(s) for s in scene.surfaces)


def _drop_unreachable(scene: Scene, elements: ElementSet, setting: str) -> tuple[ElementSet, EffectDecision]:
    """Leave out the elements of non-emitting patches that no light can reach: they would stay black,
    shoot nothing and only cost time. Their texels stay empty (black, transparent)."""
    corners, normals, sources, offsets = [], [], [], [0]
    for surface in scene.surfaces:
        xyz = surface.corner_positions()
        cross = np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0])
        length = np.linalg.norm(cross, axis=1)
        corners.append(xyz)
        normals.append(cross / np.where(length > 0, length, 1.0)[:, None])
        sources.append((surface.emission.max(axis=1) > 0) | (surface.reflectance.max(axis=1) > 0))
        offsets.append(offsets[-1] + surface.patch_count)
    corners, normals = np.concatenate(corners), np.concatenate(normals)
    reachable = reachable_patches(corners, normals, np.concatenate(sources)) | _lit_by_lamps_or_sky(scene, corners, normals)
    patch = np.asarray(offsets[:-1])[elements.surface] + elements.patch
    useless = ~reachable[patch] & (elements.emission.max(axis=1) <= 0)
    needed = not useless.any()
    count = int(np.unique(patch[useless]).size)
    decision = decide(
        "unreachable surfaces",
        setting,
        needed,
        "every surface can receive light" if needed else f"{count} patches face away from all light, left unsampled ({int(useless.sum())} VPLs)",
    )
    if decision.enabled:
        return elements, decision
    keep = ~useless
    return elements.select(keep), decision


def _lit_by_lamps_or_sky(scene: Scene, corners: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(P,) patches a lamp or the sky could light: the sky surrounds everything; a sun lights
    patches facing against its direction; other lamps light patches with the lamp (any point of an
    area lamp's outline) in front of them and, for area lamps, in front of the lamp."""
    count = len(corners)
    if scene.sky.max() > 0:
        return np.ones(count, dtype=bool)
    lit = np.zeros(count, dtype=bool)
    offset = np.einsum("pd,pd->p", corners[:, 0], normals)
    for lamp in scene.lamps:
        if not (lamp.power > 0 and lamp.colour.max() > 0):
            continue
        if lamp.kind == "sun":
            lit |= normals @ lamp.direction < 0
            continue
        sources = area_lamp_polygon(lamp) if lamp.kind == "area" else lamp.position[None, :] + lamp.radius * np.vstack([np.eye(3), -np.eye(3), np.zeros((1, 3))])
        ahead = ((normals @ sources.T) - offset[:, None] > 0).any(axis=1)
        if lamp.kind == "area":
            ahead &= ((corners - lamp.position) @ lamp.direction > 0).any(axis=1)
        lit |= ahead
    return lit
