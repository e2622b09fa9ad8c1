"""The bake pipeline: checks -> lightmap UVs -> elements -> effect decisions -> shooting -> lightmaps."""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .elements.merging import merge_elements, triangles_per_texel
from .elements.sampling import ElementSet, place_elements, share_coincident
from .geometry import triangle_normals
from .lightmaps.atlas import SMALLEST_TRIANGLE, parametrize
from .lightmaps.atlas_worker import AtlasWorker
from .lightmaps.receivers import Receivers, texel_receivers
from .lightmaps.seams import find_seams, stitch
from .lightmaps.texel_light import (
    TEXELS_PER_JOB,
    TexelJob,
    TexelRunner,
    direct_light,
    local_texel_runner,
    merged,
)
from .lightmaps.textures import Lightmap, dilate, splat_radiance, to_rgba
from .preparation.checks import BYTES_PER_ELEMENT, check_scene, memory_limit, surface_area
from .preparation.materials import element_colours
from .preparation.prepare import back_sheets, prepare
from .progress import (
    SECONDS_PER_ENTRY,
    SECONDS_PER_LINK,
    SECONDS_PER_PAIR,
    SECONDS_PER_RAY,
    SECONDS_PER_TEXEL,
    Previewer,
    Progress,
    Tracker,
)
from .report import BakeReport, EffectDecision
from .scene import Scene, Surface
from .settings import BakeSettings
from .solvers.kernel import FACTOR_MATRIX_BYTES, ShotKernel
from .solvers.solver import DENSE_UP_TO, solve
from .solvers.stop import StopReason, StopRule
from .transport.direct import (
    SKY_SAMPLES,
    SOFT_SAMPLES,
    EmitterSet,
    ReceivingPoints,
    area_lamp_polygon,
    emitter_irradiance,
)
from .transport.effects import decide, decide_effects, reachable_patches
from .transport.emitters import emitter_set
from .transport.visibility import RAY_OFFSET, Visibility

# Reflectance above this is clamped to it: a closed scene of perfect
# reflectors has no finite solution, and Blender's "white" base colour is exactly 1.0.
REFLECTANCE_CAP = 0.999
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709, for solving coloured scenes in grey


@dataclass
class BakeResult:
    """lightmaps: one per scene surface, same order (None for a surface with lightmap=False).
    vpl_*: the elements, for the point view."""

    lightmaps: list[Lightmap | None]
    report: BakeReport
    element_positions: np.ndarray
    element_radiosity: np.ndarray
    element_surface: np.ndarray


def _drop_unreachable(scene: Scene, elements: ElementSet, setting: str) -> tuple[ElementSet, EffectDecision]:
    """Leave out the elements of non-emitting patches that no light can reach: they would stay black,
    shoot nothing and only cost time. Their texels stay empty (black, transparent)."""
    corners, normals, sources, offsets = [], [], [], [0]
    for surface in scene.surfaces:
        idx = surface.patch_corners.copy()
        idx[idx[:, 3] < 0, 3] = idx[idx[:, 3] < 0, 0]
        xyz = surface.positions[idx]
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
    return ElementSet(**{name: getattr(elements, name)[keep] for name in ElementSet.__dataclass_fields__}), decision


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


# A surface with more patches than this per texel of the spacing is solved on merged elements
# (merging.py): its lightmap atlas at the spacing would hold far more texels than its area needs.
MERGE_ABOVE_TRIANGLES_PER_TEXEL = 0.5
# ... and so is one whose atlas at the spacing still holds more elements than this many times its area
# over the spacing squared (a coarse mesh cut into many small charts), plus a few per chart.
FRAGMENTED_ATLAS = 3.0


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


def _as_rgb(values: np.ndarray) -> np.ndarray:
    """(N, C) values of a solve in three channels or in grey (C = 1) as (N, 3)."""
    return values if values.shape[1] == 3 else np.repeat(values, 3, axis=1)


def _texel_layouts(scene: Scene, settings: BakeSettings, element_layouts: list, tracker: Tracker, atlases: AtlasWorker):
    """Each lightmap surface's atlas at its texel size (a surface whose elements are the texels of its
    atlas at that size keeps that atlas; None for lighting-only surfaces) and its texels' receivers."""
    parts, layouts = [], []
    for index, surface in enumerate(scene.surfaces):
        if not surface.lightmap:
            layouts.append(None)
            continue
        texel_size = settings.texel_for(surface.lightmap_scale)
        if texel_size == settings.spacing and element_layouts[index] is not None:
            uv, size = element_layouts[index]
        else:
            uv, size = parametrize(surface, texel_size, settings.padding, atlases)
        layouts.append((uv, size))
        parts.append(texel_receivers(replace(surface, lightmap_uv=uv, lightmap_size=size), index))
        tracker.tell(0.5 + 0.5 * (index + 1) / len(scene.surfaces), "lightmap UVs")
    return layouts, Receivers.concatenate(parts) if parts else None


# A surface whose lightmap holds more texels than this many times its area over the texel size
# squared, and at least PADDING_NOTE_TEXELS more, gets a note: its charts are small for the texel
# size, and each carries a border of texels.
PADDING_NOTE_ABOVE = 1.2
PADDING_NOTE_TEXELS = 1000


def _atlas_accounts(surfaces: list[Surface], layouts: list, settings: BakeSettings, two_level: bool,
                    texel_surface: np.ndarray) -> tuple[list[dict], list[str]]:
    """Each baked surface's lightmap: its size, the texels lit and what its area alone would need
    at its texel size; and a note for each whose texels exceed that by over PADDING_NOTE_ABOVE."""
    lit = np.bincount(texel_surface, minlength=len(surfaces))
    accounts, notes = [], []
    for index, (surface, layout) in enumerate(zip(surfaces, layouts)):
        if layout is None or not surface.lightmap:
            continue
        texel = settings.texel_for(surface.lightmap_scale) if two_level else settings.spacing
        by_area = float(surface_area(surface).sum()) / texel**2
        width, height = layout[1]
        accounts.append({"object": surface.name, "width": int(width), "height": int(height), "texels": int(lit[index]),
                         "texels_by_area": round(by_area, 1), "texel_size": texel})
        if lit[index] > PADDING_NOTE_ABOVE * by_area and lit[index] > by_area + PADDING_NOTE_TEXELS:
            notes.append(f"object '{surface.name}': {int(lit[index]):,} lightmap texels where its area needs {by_area:,.0f} "
                         f"at {texel:.3g} per texel: its lightmap's pieces are small for the texel size, and each "
                         "has a border of texels")
    return accounts, notes


def _lightmaps(scene: Scene, layouts: list, surface_of: np.ndarray, texel: np.ndarray, value: np.ndarray,
               dilation: int, patch_of: np.ndarray | None = None) -> list[Lightmap | None]:
    """One lightmap per surface (None where it has no layout): `value` (M, 3) splatted into texel
    `texel` (M,) of the lightmap of surface `surface_of` (M,), grown `dilation` texels past its charts,
    and, given the patch `patch_of` (M,) of each value (the finished bake, not a preview), stitched
    across its smooth seams (seams.py)."""
    lightmaps: list[Lightmap | None] = []
    for index, (surface, layout) in enumerate(zip(scene.surfaces, layouts)):
        if layout is None or not surface.lightmap:
            lightmaps.append(None)
            continue
        uv, (width, height) = layout
        mine = surface_of == index
        image, covered = splat_radiance(width, height, texel[mine], value[mine])
        if dilation:
            image, covered = dilate(image, covered, dilation)
        if patch_of is not None:
            owner = np.full(width * height, -1, dtype=np.int64)
            owner[texel[mine]] = patch_of[mine]
            image = stitch(image, covered, find_seams(surface, uv, (width, height)), owner)
        lightmaps.append(Lightmap(surface.name, width, height, to_rgba(image, covered), uv))
    return lightmaps


def _without_empty_surfaces(scene: Scene, settings: BakeSettings, report: BakeReport) -> tuple[Scene, list[int]]:
    """The scene without surfaces that have no faces, no area, or only faces far smaller than a
    texel (each skipped with a report line, unless none is left: then the checks refuse the
    scene), and the indices of those kept."""
    kept = []
    for index, surface in enumerate(scene.surfaces):
        scale = surface.lightmap_scale if np.isfinite(surface.lightmap_scale) and surface.lightmap_scale > 0 else 1.0
        texel = min(settings.spacing, settings.texel_for(scale))  # a bad scale is refused by the checks
        finite = np.isfinite(surface.positions).all()
        area = surface_area(surface) if finite and surface.patch_count else np.zeros(0)
        if finite and not area.sum() > 0:
            report.skipped.append(f"object '{surface.name}': no faces with any area, nothing to bake")
        elif finite and area.max() < SMALLEST_TRIANGLE * texel * texel:
            report.skipped.append(f"object '{surface.name}': every face is under a millionth of a texel "
                                  f"({texel:g} across), too small to bake")
        else:
            kept.append(index)
    if not kept or len(kept) == len(scene.surfaces):
        return scene, list(range(len(scene.surfaces)))
    return Scene([scene.surfaces[i] for i in kept], scene.lamps, scene.sky), kept


def _light_decisions(scene: Scene, textured: bool) -> list[EffectDecision]:
    """Lamps, sky and textures are simulated exactly when the scene has them."""
    lamps = [lamp for lamp in scene.lamps if lamp.power > 0 and lamp.colour.max() > 0]
    return [
        EffectDecision("lamps", bool(lamps), f"{len(lamps)} lamps shoot first" if lamps else "no lamp in the scene"),
        EffectDecision("sky", bool(scene.sky.max() > 0), "world light reaches surfaces through escaping rays" if scene.sky.max() > 0 else "no world light"),
        EffectDecision("textures", textured, "textured materials are looked up per VPL" if textured else "no textured material"),
    ]


def bake(
    scene: Scene,
    settings: BakeSettings,
    progress: Callable[[Progress], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    preview: Callable[[list[Lightmap | None], str], None] | None = None,
    texel_runner: TexelRunner | None = None,
) -> BakeResult:
    """Bake the diffuse light of every surface into its lightmap. Never modifies the inputs'
    geometry; raises BakeInputError on bad input and BakeCancelled when should_cancel() says so.
    progress(Progress) follows the phases (progress.py); preview(lightmaps, phase) receives the
    lightmaps so far, about once a second, while the light is being solved. A time limit covers
    the whole bake: when it passes, the bake returns the light it has, never less than the
    direct light, and its report says so. texel_runner lights the texels' chunks (texel_light.py:
    in this process's threads by default, or on a cluster)."""
    with AtlasWorker() as atlases:  # xatlas's own process (atlas_worker.py), for the whole bake
        return _bake(scene, settings, progress, should_cancel, preview, texel_runner, atlases)


def _bake(scene: Scene, settings: BakeSettings, progress, should_cancel, preview, texel_runner,
          atlases: AtlasWorker) -> BakeResult:
    report = BakeReport()
    tracker = Tracker(progress, should_cancel, settings.time_limit)

    def as_result(lightmaps: list[Lightmap | None]) -> list[Lightmap | None]:
        """Lightmaps of the prepared scene's surfaces as the caller's: UVs in the caller's corner
        order, one entry per surface of the scene given (None for those skipped)."""
        every: list[Lightmap | None] = [None] * surface_count
        for index, (caller_index, lightmap) in enumerate(zip(baked, lightmaps)):  # back sheets come last, unbaked
            every[caller_index] = None if lightmap is None else replace(lightmap, uv=prepared.caller_uv(index, lightmap.uv))
        return every

    previews = Previewer(None if preview is None else lambda lightmaps, phase: preview(as_result(lightmaps), phase),
                         tracker.started)
    clock = time.perf_counter()

    def phase_done(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        report.seconds[name] = report.seconds.get(name, 0.0) + now - clock
        clock = now

    tracker.begin("Preparing")
    surface_count = len(scene.surfaces)
    scene, baked = _without_empty_surfaces(scene, settings, report)
    check_scene(scene, settings, report.notes)
    prepared, notes, tracer = prepare(scene)
    scene = prepared.scene
    report.notes += notes
    phase_done("check")

    corners = np.concatenate([s.positions for s in scene.surfaces])
    low = corners.min(axis=0)
    uvs: list[tuple[np.ndarray, tuple[int, int]] | None] = []
    parts = []
    for index, surface in enumerate(scene.surfaces):
        part, layout = _surface_elements(surface, index, settings, low, atlases)
        uvs.append(layout)
        if (part.reflectance > REFLECTANCE_CAP).any():  # flat or textured (a texture times a factor)
            report.notes.append(f"object '{surface.name}': reflectance above {REFLECTANCE_CAP} clamped to {REFLECTANCE_CAP}")
        part.reflectance = np.minimum(part.reflectance, REFLECTANCE_CAP)
        parts.append(part)
        tracker.tell(0.3 * (index + 1) / len(scene.surfaces), "lightmap UVs")
    two_level = _two_level(settings, scene, any(layout is None for layout in uvs))
    # Faces whose other side reflects light too get it as a lighting-only sheet (Cycles lights both sides).
    baked_surfaces = len(scene.surfaces)
    sheets = back_sheets(prepared, emit=not two_level)
    for index, sheet in enumerate(sheets, start=baked_surfaces):
        part, layout = _surface_elements(sheet, index, settings, low, atlases)
        part.reflectance = np.minimum(part.reflectance, REFLECTANCE_CAP)
        parts.append(part)
        uvs.append(layout)
    if sheets:
        scene = Scene(scene.surfaces + sheets, scene.lamps, scene.sky)
    phase_done("lightmap")

    # Coincident layers (duplicated faces, an emitter laid on its ceiling) shoot as one surface; planes
    # closer than the visibility ray offset are one plane, since rays cannot tell them apart.
    diagonal = float(np.linalg.norm(corners.max(axis=0) - low)) or 1.0
    elements = ElementSet.concatenate(parts)
    if sheets:
        # A back sheet lying on another face turned its way (the other half of a wall of two faces back
        # to back) is that face already: those of its points go.
        shared = share_coincident(elements, RAY_OFFSET * diagonal)
        lies_on = (elements.surface >= baked_surfaces) & (shared.area < elements.area * (1.0 - 1e-9))
        elements = ElementSet(**{name: getattr(elements, name)[~lies_on] for name in ElementSet.__dataclass_fields__})
        back = elements.surface >= baked_surfaces
        faces = len(np.unique(np.stack([elements.surface[back], elements.patch[back]], axis=1), axis=0)) if back.any() else 0
        if faces:
            report.notes.append("1 face also reflects (or emits) light from its other side, as in Cycles" if faces == 1 else
                                f"{faces} faces also reflect (or emit) light from their other side, as in Cycles")
    elements = share_coincident(elements, RAY_OFFSET * diagonal)
    elements, unreachable = _drop_unreachable(scene, elements, settings.unreachable)
    report.vpl_count = len(elements)
    report.patch_count = sum(s.patch_count for s in scene.surfaces)
    tris, tri_patch, patch_base = scene.triangles()
    phase_done("sampling")
    tracker.tell(0.35, "effects")

    light_colours = np.array([lamp.colour for lamp in scene.lamps if lamp.power > 0] + [scene.sky]).reshape(-1, 3)
    # A back sheet lies on its faces: it adds nothing to what blocks rays (nor to what the scene calls
    # for), and a ray must meet the face itself, whose side tells inside from outside (Visibility.enclosed).
    front = tri_patch < patch_base[baked_surfaces]
    effects, front_blockers, front_shadowing = decide_effects(elements, tris[front], settings.visibility, settings.colour,
                                                              settings.interreflection, light_colours)
    blockers, shadowing = np.zeros(len(tris), dtype=bool), np.zeros(len(tris), dtype=bool)
    blockers[front], shadowing[front] = front_blockers, front_shadowing
    convergence = EffectDecision(
        "convergence",
        True,
        f"stop at residual {settings.threshold:g} from the settings"
        if settings.threshold is not None
        else "stop once the unshot light can change no texel by half an 8-bit display step",
        forced=settings.threshold is not None,
    )
    report.effects = [unreachable, *effects.values(), convergence]
    colour = effects["colour"].enabled
    visibility = Visibility(tris[blockers], diagonal, tri_patch[blockers]) if effects["occlusion"].enabled and blockers.any() else None
    # The dense factor matrix may take half of what the memory check allows less what the elements
    # already hold, at most its own cap; otherwise the solve shoots (memory O(N)).
    limit = settings.max_memory_bytes if settings.max_memory_bytes is not None else memory_limit()
    kernel = ShotKernel(elements, visibility, matrix_bytes=int(min(FACTOR_MATRIX_BYTES, 0.5 * limit - BYTES_PER_ELEMENT * len(elements))),
                        patch_ids=patch_base[elements.surface] + elements.patch, should_cancel=should_cancel, probed=elements.exact_footprint)
    elements = kernel.elements  # footprints partly inside closed objects moved to their open part
    report.effects += _light_decisions(scene, textured=any((s.reflectance_texture >= 0).any() or (s.emission_texture >= 0).any() for s in scene.surfaces))
    # Lamps and the sky may lie outside every convex region: their rays see every triangle that
    # lies in front of some surface, even in a convex enclosure.
    full = Visibility(tris[shadowing], diagonal) if (scene.lamps or scene.sky.max() > 0) and shadowing.any() else None
    layouts, receivers = (_texel_layouts(scene, settings, uvs, tracker, atlases) if two_level else (uvs, None))
    atlases.close()
    report.two_level = two_level
    report.texel_size = settings.texel_for() if two_level else settings.spacing
    report.atlases, padding_notes = _atlas_accounts(scene.surfaces[:baked_surfaces], layouts, settings, two_level,
                                                    receivers.surface if receivers is not None else elements.surface)
    report.notes += padding_notes
    report.texel_count = sum(account["texels"] for account in report.atlases)
    emitters = emitter_set(scene, settings.spacing) if two_level else None
    phase_done("effects")

    count = len(elements)
    texels = len(receivers) if receivers is not None else 0
    rays = SOFT_SAMPLES * sum(lamp.power > 0 for lamp in scene.lamps) + (SKY_SAMPLES if scene.sky.max() > 0 else 0)
    rays += 64 if emitters is not None and len(emitters) else 0
    dense = count <= DENSE_UP_TO
    tracker.plan(direct=rays * (texels or count) * SECONDS_PER_RAY,
                 assembly=0.5 * count * count * SECONDS_PER_PAIR if dense else 1000 * count * SECONDS_PER_LINK,
                 solve=14 * (count * count if dense else 1000 * count) * SECONDS_PER_ENTRY,
                 write=(texels or count) * SECONDS_PER_TEXEL)

    tracker.begin("Direct light")
    if texel_runner is not None and not two_level:
        report.notes.append("the texel runner (a cluster) had nothing to do: every texel is a solve element in this bake")
    if two_level:
        # Elements take their direct light from every source as the texels do (their mean over the
        # element: its footprint's Gauss points); the solve then carries only reflected light, B - E.
        job = TexelJob(scene.lamps, scene.sky, emitters, elements, settings.spacing, tris[blockers] if visibility is not None else None,
                       tris[shadowing] if full is not None else None, tris, diagonal, built=(visibility, full, tracer))
        starts = list(range(0, texels, TEXELS_PER_JOB))
        chunks = [receivers.select(slice(start, start + TEXELS_PER_JOB)) for start in starts]
        runner = texel_runner or local_texel_runner
        texel = merged(runner(job, chunks, lambda done: tracker.tell(0.9 * done, "direct light"), tracker.should_cancel), starts, texels)
        texel_direct, stencil, gathering = texel.direct, texel.stencil, texel.gathering
        points, weights = kernel.area_points()
        flat = ReceivingPoints.at(points.reshape(-1, 3), np.repeat(elements.normal, points.shape[1], axis=0))
        direct = np.einsum("np,npc->nc", weights, direct_light(scene.lamps, scene.sky, emitters, flat, visibility, full)
                           .reshape(count, points.shape[1], 3))
        report.gathering_texels = int(len(np.unique(gathering.rows)))
        texel_albedo = np.minimum(receivers.reflectance, REFLECTANCE_CAP)

        def texel_value(incoming: np.ndarray) -> np.ndarray:
            return incoming if settings.store == "irradiance" else receivers.emission + texel_albedo * incoming

        def texel_preview(reflected: np.ndarray | None, gathered: np.ndarray | None, dilation: int = 0, final: bool = False) -> list:
            """Texels lit directly plus, given the elements' reflected radiosity B - E and the
            irradiance F (B - E) it gives them, their bounced light."""
            incoming = texel_direct
            if reflected is not None:
                incoming = incoming + stencil.apply(_as_rgb(gathered)) + gathering.apply(_as_rgb(reflected))
            return _lightmaps(scene, layouts, receivers.surface, receivers.texel, texel_value(incoming), dilation,
                              receivers.patch if final else None)

        previews.show(lambda: texel_preview(None, None), "Direct light", force=True)
    else:
        element_points = ReceivingPoints.at(elements.position, elements.normal)
        direct = direct_light(scene.lamps, scene.sky, EmitterSet.empty(), element_points, visibility, full)
        tracker.tell(1.0, "direct light")

        def direct_preview() -> list:
            # Emitting surfaces light the elements only in the solve's first sweep, after the factors
            # are built; the preview computes their light ahead (the bake itself does not use it).
            own_surfaces = Scene(scene.surfaces[:baked_surfaces], scene.lamps, scene.sky)  # back sheets' emission is two-sidedness
            incoming = direct + emitter_irradiance(emitter_set(own_surfaces, settings.spacing), element_points, visibility)
            value = incoming if settings.store == "irradiance" else elements.emission + elements.reflectance * incoming
            return _lightmaps(scene, layouts, elements.surface, elements.texel, value * kernel.open_share[:, None], 0)

        previews.show(direct_preview, "Direct light", force=True)
    report.rays_cast += full.rays_cast if full is not None else 0
    report.direct_power = float(elements.area @ (elements.reflectance * direct).sum(axis=1))
    phase_done("direct")

    tracker.begin("Bounces")
    reflectance = elements.reflectance if colour else (elements.reflectance @ LUMINANCE)[:, None]
    emission = (elements.emission if colour else (elements.emission @ LUMINANCE)[:, None]) * (0.0 if two_level else 1.0)
    reflected_direct = elements.reflectance * direct if colour else (elements.reflectance * direct) @ LUMINANCE[:, None]
    open_share = kernel.open_share[:, None]

    def on_iterate(x: np.ndarray, gathered: np.ndarray) -> None:
        if two_level:
            previews.show(lambda: texel_preview(x, gathered), "Bounces")
        else:
            value = _as_rgb(x) if settings.store == "radiosity" else direct + _as_rgb(gathered)
            previews.show(lambda: _lightmaps(scene, layouts, elements.surface, elements.texel, value * open_share, 0), "Bounces")

    rule = StopRule(settings.threshold, settings.max_shots, tracker.deadline, settings.time_limit)
    threshold = settings.threshold or 4e-3
    result = solve(
        kernel,
        reflectance,
        emission,
        rule,
        interreflection=effects["interreflection"].enabled,
        progress=lambda shots, residual: tracker.tell(tracker.assembly_share + (1 - tracker.assembly_share)
                                                      * np.log(max(residual, 1e-12)) / np.log(threshold), "gathers", residual),
        should_cancel=should_cancel,
        direct=reflected_direct,
        assembly_progress=lambda done: tracker.tell(tracker.assembly_share * done, f"form factors {100 * done:.0f}%"),
        on_iterate=on_iterate,
    )
    if not two_level and result.stop is StopReason.TIME_LIMIT_BEFORE_FIRST_BOUNCE:
        # Out of time before any bounce: the emitters still shoot once, so texels get their direct light.
        first = solve(kernel, reflectance, emission, StopRule(), interreflection=False, should_cancel=should_cancel, direct=reflected_direct)
        result = replace(first, stop=result.stop, stop_reason=result.stop_reason, converged=False, residual=result.residual)
    report.shots = result.shots
    report.gathers = result.sweeps
    report.solve_method = result.method
    report.links = result.links
    report.rays_cast += result.rays_cast
    report.rays_skipped = visibility.rays_skipped if visibility is not None else 0
    report.residual = result.residual
    report.unshot_fraction = result.unshot_fraction
    report.stop_reason = result.stop_reason
    report.converged = result.converged
    report.stopped_by_time_limit = result.stop in (StopReason.TIME_LIMIT, StopReason.TIME_LIMIT_BEFORE_FIRST_BOUNCE)
    report.emitted_power = float(elements.area @ elements.emission.sum(axis=1))
    radiosity = _as_rgb(result.radiosity) + (elements.emission if two_level else 0.0)
    phase_done("solve")

    tracker.begin("Writing textures")
    if two_level:
        bounced = result.product(result.radiosity) if result.product is not None and result.sweeps else np.zeros((count, 1))
        lightmaps = texel_preview(result.radiosity if result.sweeps else np.zeros((count, 1)), bounced, settings.dilation, True)
    else:
        store = radiosity
        if settings.store == "irradiance":
            gathered = _as_rgb(result.product(result.radiosity)) if result.product is not None else np.zeros((count, 3))
            store = direct + gathered
        lightmaps = _lightmaps(scene, layouts, elements.surface, elements.texel, store * open_share, settings.dilation, elements.patch)
    report.previews = previews.count
    tracker.tell(1.0, "done")
    phase_done("textures")
    own = elements.surface < baked_surfaces  # the points of the caller's surfaces, not of the back sheets
    return BakeResult(as_result(lightmaps), report, elements.position[own] + prepared.centre, radiosity[own],
                      np.asarray(baked)[elements.surface[own]])
