"""Stage 4, transport: which effects the scene calls for (each decision with its reason), the tracers
that test rays, and the kernel that gives the elements' form factors."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..elements.sampling import ElementSet
from ..preparation.checks import BYTES_PER_ELEMENT, memory_limit
from ..report import BakeReport, EffectDecision
from ..scene import Scene
from ..settings import BakeSettings
from ..solvers.kernel import FACTOR_MATRIX_BYTES, ShotKernel
from ..transport.effects import decide_effects
from ..transport.visibility import Visibility
from .elements import ElementLayouts, Elements


@dataclass
class Transport:
    """The effects decided, the tracers (`visibility` between surface points, None when occlusion is
    off; `full`, the lamps' and the sky's shadow rays, None when nothing can shadow them), the
    triangles each holds (`blockers`, `shadowing`), and the kernel with its elements (footprints
    partly inside closed objects moved to their open part)."""

    effects: dict[str, EffectDecision]
    visibility: Visibility | None
    full: Visibility | None
    blockers: np.ndarray
    shadowing: np.ndarray
    kernel: ShotKernel

    @property
    def elements(self) -> ElementSet:
        return self.kernel.elements


def decide_transport(laid: ElementLayouts, sampled: Elements, settings: BakeSettings, report: BakeReport,
                     should_cancel: Callable[[], bool] | None) -> Transport:
    """The effects (report.effects, in the order the report shows them), the tracers and the kernel."""
    scene, elements, tris, tri_patch = laid.scene, sampled.elements, sampled.triangles, sampled.triangle_patch
    light_colours = np.array([lamp.colour for lamp in scene.lamps if lamp.power > 0] + [scene.sky]).reshape(-1, 3)
    # A back sheet lies on its faces: it adds nothing to what blocks rays (nor to what the scene calls
    # for), and a ray must meet the face itself, whose side tells inside from outside (Visibility.enclosed).
    front = tri_patch < sampled.patch_base[laid.baked]
    effects, front_blockers, front_shadowing = decide_effects(elements, tris[front], settings.visibility, settings.colour,
                                                              settings.interreflection, light_colours)
    blockers, shadowing = np.zeros(len(tris), dtype=bool), np.zeros(len(tris), dtype=bool)
    blockers[front], shadowing[front] = front_blockers, front_shadowing
    report.effects = [sampled.unreachable, *effects.values(), _convergence(settings)]
    occluded = effects["occlusion"].enabled and blockers.any()
    visibility = Visibility(tris[blockers], laid.diagonal, tri_patch[blockers]) if occluded else None
    # The dense factor matrix may take half of what the memory check allows less what the elements
    # already hold, at most its own cap; otherwise the solve shoots (memory O(N)).
    limit = settings.max_memory_bytes if settings.max_memory_bytes is not None else memory_limit()
    kernel = ShotKernel(elements, visibility, matrix_bytes=int(min(FACTOR_MATRIX_BYTES, 0.5 * limit - BYTES_PER_ELEMENT * len(elements))),
                        patch_ids=sampled.patch_base[elements.surface] + elements.patch, should_cancel=should_cancel,
                        probed=elements.exact_footprint)
    textured = any((s.reflectance_texture >= 0).any() or (s.emission_texture >= 0).any() for s in scene.surfaces)
    report.effects += _light_decisions(scene, textured)
    # Lamps and the sky may lie outside every convex region: their rays see every triangle that
    # lies in front of some surface, even in a convex enclosure.
    full = Visibility(tris[shadowing], laid.diagonal) if (scene.lamps or scene.sky.max() > 0) and shadowing.any() else None
    return Transport(effects, visibility, full, blockers, shadowing, kernel)


def _convergence(settings: BakeSettings) -> EffectDecision:
    """When the solve stops: a setting, not an automatic decision a user overrides (a preset's error
    bound is no more forced than the display-step rule), so never marked forced."""
    return EffectDecision(
        "convergence",
        True,
        f"stop at residual {settings.threshold:g} from the settings"
        if settings.threshold is not None
        else "stop once the unshot light can change no texel by half an 8-bit display step",
    )


def _light_decisions(scene: Scene, textured: bool) -> list[EffectDecision]:
    """Lamps, sky and textures are simulated exactly when the scene has them."""
    lamps = [lamp for lamp in scene.lamps if lamp.power > 0 and lamp.colour.max() > 0]
    return [
        EffectDecision("lamps", bool(lamps), f"{len(lamps)} lamps shoot first" if lamps else "no lamp in the scene"),
        EffectDecision("sky", bool(scene.sky.max() > 0), "world light reaches surfaces through escaping rays" if scene.sky.max() > 0 else "no world light"),
        EffectDecision("textures", textured, "textured materials are looked up per VPL" if textured else "no textured material"),
    ]
