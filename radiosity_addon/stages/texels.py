"""Stage 5, the texels: each lightmap's atlas at its texel size and the texels that receive light; and
the painter that turns the light so far into lightmaps (previews and the finished bake)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..elements.sampling import ElementSet
from ..lightmaps.atlas import parametrize
from ..lightmaps.atlas_worker import AtlasWorker
from ..lightmaps.receivers import Receivers, texel_receivers
from ..lightmaps.seams import find_seams, stitch
from ..lightmaps.textures import Lightmap, dilate, splat_radiance, to_rgba
from ..preparation.checks import surface_area
from ..progress import Tracker
from ..report import BakeReport
from ..scene import Scene, Surface
from ..settings import BakeSettings
from .elements import ElementLayouts

# A surface whose lightmap holds more texels than this many times its area over the texel size
# squared, and at least PADDING_NOTE_TEXELS more, gets a note: its charts are small for the texel
# size, and each carries a border of texels.
PADDING_NOTE_ABOVE = 1.2
PADDING_NOTE_TEXELS = 1000


@dataclass
class Texels:
    """Each surface's lightmap layout (UVs and size, None for a lighting-only surface); in a
    two-level bake its texels as receivers, else None (the elements are the texels)."""

    layouts: list
    receivers: Receivers | None


def lay_out_texels(laid: ElementLayouts, elements: ElementSet, settings: BakeSettings, atlases: AtlasWorker,
                   tracker: Tracker, report: BakeReport) -> Texels:
    """The lightmaps' layouts and texels, and the report's account of them (texel size and count,
    each object's atlas, a note where charts too small for the texel size waste texels)."""
    scene, two_level = laid.scene, laid.two_level
    layouts, receivers = _texel_layouts(scene, settings, laid.layouts, tracker, atlases) if two_level else (laid.layouts, None)
    report.two_level = two_level
    report.texel_size = settings.texel_for() if two_level else settings.spacing
    report.atlases, padding_notes = _atlas_accounts(scene.surfaces[:laid.baked], layouts, settings, two_level,
                                                    receivers.surface if receivers is not None else elements.surface)
    report.notes += padding_notes
    report.texel_count = sum(account["texels"] for account in report.atlases)
    return Texels(layouts, receivers)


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


def stored(store: str, incoming: np.ndarray, emission: np.ndarray, albedo: np.ndarray) -> np.ndarray:
    """What a texel holds for the light arriving at it (BakeSettings.store): that light, or the light
    leaving (emission plus albedo times it)."""
    return incoming if store == "irradiance" else emission + albedo * incoming


def as_rgb(values: np.ndarray) -> np.ndarray:
    """(N, C) values of a solve in three channels or in grey (C = 1) as (N, 3)."""
    return values if values.shape[1] == 3 else np.repeat(values, 3, axis=1)


@dataclass
class Painter:
    """Lightmaps of the light so far. Two-level (`receivers` given): each texel's direct light
    (`direct`, (T, 3) irradiance) plus, given the elements' reflected radiosity B - E and the
    irradiance F (B - E) it gives them, the bounced light through the texels' interpolation
    (`stencil`) and gathering rays (`gathering`). Otherwise the elements are the texels: their
    radiosity, or their `direct` irradiance plus the gathered F B, times each one's open share."""

    scene: Scene
    layouts: list
    store: str
    elements: ElementSet
    direct: np.ndarray
    receivers: Receivers | None = None
    stencil: object = None
    gathering: object = None
    smoothing: object = None  # the gathering texels' filter (lightmaps/smoothing.py)
    albedo: np.ndarray | None = None  # the texels' reflectance, capped
    open_share: np.ndarray | None = None  # (N, 1) the elements' share outside closed objects

    def paint(self, solved: np.ndarray | None, gathered: np.ndarray | None, dilation: int = 0,
              final: bool = False) -> list[Lightmap | None]:
        """The lightmaps for the solve's state: `solved`, its unknowns (B - E two-level, else B; None:
        direct light only), and `gathered`, the irradiance F x they give (None: none yet). `final`
        stitches the seams."""
        if self.receivers is None:
            value = as_rgb(solved) if self.store == "radiosity" else (
                self.direct if gathered is None else self.direct + as_rgb(gathered))
            return lightmaps(self.scene, self.layouts, self.elements.surface, self.elements.texel, value * self.open_share,
                             dilation, self.elements.patch if final else None)
        incoming = self.direct
        if solved is not None:
            # never below none (the hot elements' shadows take off what their elements brought, hot_elements.py)
            bounced = np.maximum(self.stencil.apply(as_rgb(gathered)) + self.gathering.apply(as_rgb(solved)), 0.0)
            incoming = incoming + (bounced if self.smoothing is None else self.smoothing.apply(bounced))
        value = stored(self.store, incoming, self.receivers.emission, self.albedo)
        return lightmaps(self.scene, self.layouts, self.receivers.surface, self.receivers.texel, value, dilation,
                         self.receivers.patch if final else None)

    def paint_lit(self, direct: np.ndarray, rows: np.ndarray | slice) -> list[Lightmap | None]:
        """Two-level, while the texels take their direct light: the texels `rows` (indices or a
        slice), lit by `direct` (one row each); the others stay empty."""
        value = stored(self.store, direct, self.receivers.emission[rows], self.albedo[rows])
        return lightmaps(self.scene, self.layouts, self.receivers.surface[rows], self.receivers.texel[rows], value, 0)


@dataclass
class PartPainter:
    """A two-level bake's painter when the time limit stopped the texels' light part way: objects
    whose texels were all lit (`complete`) from `fine` (those texels), the others from the elements at
    their own resolution (`coarse`: the elements' direct irradiance plus what they gather), where
    they have a lightmap at the spacing."""

    fine: Painter
    coarse: Painter
    complete: np.ndarray

    @property
    def receivers(self) -> Receivers:
        return self.fine.receivers

    @property
    def store(self) -> str:
        return self.fine.store

    def paint(self, solved: np.ndarray | None, gathered: np.ndarray | None, dilation: int = 0,
              final: bool = False) -> list[Lightmap | None]:
        fine = self.fine.paint(solved, gathered, dilation, final)
        elements = self.coarse.elements
        incoming = self.coarse.direct if gathered is None else self.coarse.direct + as_rgb(gathered)
        value = stored(self.store, incoming, elements.emission, elements.reflectance)
        coarse = replace(self.coarse, store="radiosity").paint(value, None, dilation, final)
        return [f if self.complete[s] or c is None else c for s, (f, c) in enumerate(zip(fine, coarse))]


def lightmaps(scene: Scene, layouts: list, surface_of: np.ndarray, texel: np.ndarray, value: np.ndarray,
              dilation: int, patch_of: np.ndarray | None = None) -> list[Lightmap | None]:
    """One lightmap per surface (None where it has no layout): `value` (M, 3) splatted into texel
    `texel` (M,) of the lightmap of surface `surface_of` (M,), grown `dilation` texels past its charts,
    and, given the patch `patch_of` (M,) of each value (the finished bake, not a preview), stitched
    across its smooth seams (seams.py)."""
    result: list[Lightmap | None] = []
    for index, (surface, layout) in enumerate(zip(scene.surfaces, layouts)):
        if layout is None or not surface.lightmap:
            result.append(None)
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
        result.append(Lightmap(surface.name, width, height, to_rgba(image, covered), uv))
    return result


def finished(painter: Painter, result, count: int, dilation: int) -> list[Lightmap | None]:
    """The finished lightmaps from the solve's `result` (solvers' result: its unknowns, sweeps, product)."""
    if painter.receivers is not None:
        none = np.zeros((count, 1))
        bounced = result.product(result.radiosity) if result.product is not None and result.sweeps else none
        return painter.paint(result.radiosity if result.sweeps else none, bounced, dilation, True)
    gathered = result.product(result.radiosity) if painter.store == "irradiance" and result.product is not None else None
    return painter.paint(result.radiosity, gathered, dilation, True)
