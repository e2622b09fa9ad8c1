"""Stage 1, the input: the caller's scene checked and made ready to bake, and the way back to it."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..lightmaps.atlas import SMALLEST_TRIANGLE
from ..lightmaps.textures import Lightmap
from ..preparation.checks import check_scene, surface_area
from ..preparation.prepare import Prepared, prepare
from ..report import BakeReport
from ..scene import Scene
from ..settings import BakeSettings
from ..transport.visibility import Visibility


@dataclass
class Input:
    """The scene as the engine bakes it (`prepared.scene`), a tracer of all its triangles, and which of
    the caller's surfaces each of its surfaces is (`kept`, of `caller_count`)."""

    prepared: Prepared
    tracer: Visibility
    kept: list[int]
    caller_count: int

    @property
    def scene(self) -> Scene:
        return self.prepared.scene

    def as_caller(self, lightmaps: list[Lightmap | None]) -> list[Lightmap | None]:
        """Lightmaps of the prepared scene's surfaces as the caller's: UVs in the caller's corner
        order, one entry per surface of the scene given (None for those skipped)."""
        every: list[Lightmap | None] = [None] * self.caller_count
        for index, (caller_index, lightmap) in enumerate(zip(self.kept, lightmaps)):  # back sheets come last, unbaked
            every[caller_index] = None if lightmap is None else replace(lightmap, uv=self.prepared.caller_uv(index, lightmap.uv))
        return every


def read_input(scene: Scene, settings: BakeSettings, report: BakeReport) -> Input:
    """Skip the surfaces with nothing to bake, refuse bad input (BakeInputError, before any work),
    and prepare the rest (preparation/prepare.py); the report gets what was skipped and turned."""
    caller_count = len(scene.surfaces)
    scene, kept = _without_empty_surfaces(scene, settings, report)
    check_scene(scene, settings, report.notes)
    prepared, notes, tracer = prepare(scene)
    report.notes += notes
    return Input(prepared, tracer, kept, caller_count)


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
    return Scene([scene.surfaces[i] for i in kept], scene.lamps, scene.sky, scene.viewpoint), kept
