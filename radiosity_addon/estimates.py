"""What a bake will cost and how close it will come, before it runs.

The quality presets carry what the accuracy study (bench/accuracy_study.py, bench/results/accuracy.csv)
measured on the Cornell box against a Cycles reference. The points, texels and time a bake will take
follow what the engine builds (`estimate_counts`) and the cost model the progress bar shares too
(costs.py, fitted by bench/estimates_bench.py), scaled by the machine's own measured throughput (`Throughput`: the ratio of
measured to modelled time of its latest bakes); until a machine has baked, or while its bakes
disagree, the time is a range. tests/engine/test_estimates.py checks the constants against the
committed results, so a new study or bench that moves them fails until they follow.
"""
from __future__ import annotations

import json
import math
import os
import statistics
from dataclasses import dataclass

import numpy as np

from .costs import phase_seconds, shadow_rays

# The study's Cornell box (radiosity_addon.scenes.cornell_box): a 2 x 2 x 2 room.
STUDY_DIAGONAL = 12.0**0.5


@dataclass(frozen=True)
class QualityPreset:
    """A point spacing and a lightmap texel size relative to the scene's size, and a stopping
    threshold, with what they measured on the study's Cornell box: texel relative RMSE against the
    Cycles reference, and the wall time of the whole bake relative to Draft's."""

    key: str
    label: str
    texels_per_diagonal: float  # spacing = scene diagonal / this
    lightmap_per_diagonal: float  # lightmap texel size = scene diagonal / this
    threshold: float
    measured_rmse: float
    measured_p95: float  # 95% of texels are within this relative error
    relative_cost: float

    def spacing(self, diagonal: float) -> float:
        return diagonal / self.texels_per_diagonal

    def texel_size(self, diagonal: float) -> float:
        return diagonal / self.lightmap_per_diagonal

    def description(self) -> str:
        return (f"Lightmap texel = scene diagonal / {self.lightmap_per_diagonal:.0f}, point spacing = diagonal / "
                f"{self.texels_per_diagonal:.0f}, stop at residual {self.threshold:g}. Its points alone (a texel each) "
                f"measured on a Cornell box against Cycles: {100 * self.measured_rmse:.1f}% texel RMSE, 95% of texels within "
                f"{100 * self.measured_p95:.0f}%, {self.relative_cost:.1f}x Draft's time")


# The lightmap densities: rendered through its lightmaps against Cycles (bench/real_assets_render.py),
# the furniture blockout's shadow-edge and contact pixels (a low sun behind 6 cm table legs) were 6.1%
# off at the scene diagonal / 400 and 5.6% at / 500, the default preset's; its whole image 1.6% and 1.5%.
PRESETS = (
    QualityPreset("DRAFT", "Draft", STUDY_DIAGONAL / 0.2, 200, 1e-2, 0.018, 0.17, 1.0),
    QualityPreset("MEDIUM", "Medium", STUDY_DIAGONAL / 0.14, 500, 1e-3, 0.018, 0.11, 1.8),
    QualityPreset("HIGH", "High", STUDY_DIAGONAL / 0.1, 700, 1e-3, 0.012, 0.088, 3.2),
    QualityPreset("REFERENCE", "Reference", STUDY_DIAGONAL / 0.07, 1200, 1e-4, 0.0076, 0.050, 9.1),
)

def preset(key: str) -> QualityPreset:
    for candidate in PRESETS:
        if candidate.key == key:
            return candidate
    raise KeyError(f"no quality preset {key!r}")


# --- what a bake will build -------------------------------------------------------------------
#
# Measured by bench/estimates_bench.py (bench/results/estimates.json) on the demo box, the Cornell box and
# the public assets, against what the engine built (bake.py: a surface with more patches than
# MERGE_ABOVE_TRIANGLES_PER_TEXEL per texel of the spacing is solved on merged elements and lit
# through a texel atlas; the others' texels are their elements).
# A detailed surface: its merged elements per area / spacing^2 (merging.py: 0.5-0.8; the least
# worst relative error over the bench's bakes of detailed meshes), and its lightmap's texels beyond
# its area over the texel size squared, per patch (its charts follow the patches; each holds at
# least one texel however small: 0.13-0.15 on the decimated Sponza from 10 to 23 cm a texel).
MERGED_ELEMENTS = 0.80
CHART_TEXELS = 0.14
# A face's atlas texels are (sqrt(its area) / texel + FACE_BORDER)^2: xatlas puts chart borders on
# texel centres (+1), and a side of over ten texels rounds up to whole texels (atlas.unstretch
# takes the rounding back from smaller ones); 0.9 to 1.24 on the Cornell box from 0.25 to 0.1 a texel.
FACE_BORDER = 1.05


@dataclass(frozen=True)
class ObjectStats:
    """What the estimate needs of one visible mesh: its world-space area, the sum of the square roots
    of its faces' areas, its faces, its patches (a triangle or quad is one, an n-gon n - 2) and its
    lightmap scale (Surface.lightmap_scale)."""

    area: float
    root_area_sum: float
    faces: int
    patches: int
    lightmap_scale: float = 1.0

    @staticmethod
    def of(face_areas: np.ndarray, patches: int, lightmap_scale: float = 1.0) -> ObjectStats:
        return ObjectStats(float(face_areas.sum()), float(np.sqrt(np.maximum(face_areas, 0.0)).sum()), len(face_areas), patches,
                           lightmap_scale)


@dataclass(frozen=True)
class SceneStats:
    objects: tuple[ObjectStats, ...]
    lamps: int = 0  # lamps that shine
    sky: bool = False  # world light

    @property
    def area(self) -> float:
        return float(sum(o.area for o in self.objects))

    @property
    def patches(self) -> int:
        return sum(o.patches for o in self.objects)


@dataclass(frozen=True)
class Counts:
    """What a bake will build: solve elements (the points), lightmap texels lit from them (0 when
    every texel is an element), patches, and direct-light rays per receiving texel or point."""

    elements: int
    texels: int
    patches: int
    rays_per_receiver: int
    emitting_faces: int = 0  # whose light the texels take (the report's; the panel does not read materials)


def estimate_counts(stats: SceneStats, spacing: float, texel_size: float | None = None) -> Counts:
    """The points and texels a bake at `spacing` and `texel_size` (None: the spacing; each object's
    divided by its lightmap scale) builds, by the engine's own rule for each object."""
    from .stages.elements import MERGE_ABOVE_TRIANGLES_PER_TEXEL

    elements = texels = 0.0
    two_level = False
    for obj in stats.objects:
        cells = obj.area / spacing**2
        texel = (texel_size or spacing) / obj.lightmap_scale if obj.lightmap_scale > 0 else spacing
        if not (math.isfinite(cells) and math.isfinite(obj.root_area_sum) and math.isfinite(texel) and cells > 0):
            continue  # nothing to estimate (the bake's checks name an object with NaN or infinite vertices)
        if obj.patches / cells > MERGE_ABOVE_TRIANGLES_PER_TEXEL:
            two_level = True
            elements += MERGED_ELEMENTS * cells
            texels += obj.area / texel**2 + CHART_TEXELS * obj.patches
        else:
            elements += _face_atlas(obj, spacing)
            texels += _face_atlas(obj, texel)
            two_level |= texel < 0.99 * spacing
    if not two_level:
        texels = 0.0  # one level: the texels are the elements
    return Counts(max(round(elements), 1), round(texels), stats.patches, direct_rays(stats.lamps, stats.sky, two_level))


def _face_atlas(obj: ObjectStats, texel: float) -> float:
    """Texels of an atlas whose charts are the object's faces: the sum over faces of
    (sqrt(area) / texel + FACE_BORDER)^2."""
    return obj.area / texel**2 + 2 * FACE_BORDER * obj.root_area_sum / texel + FACE_BORDER**2 * obj.faces


def direct_rays(lamps: int, sky: bool, two_level: bool) -> int:
    """Shadow rays per receiver of the direct light (costs.shadow_rays), as the panel guesses them
    without reading materials: with neither lamps nor sky, a two-level bake's texels take the
    emitting surfaces' light by rays."""
    return shadow_rays(lamps, sky, emitting=two_level and not (lamps or sky))


# --- how long it will take -----------------------------------------------------------------------
#
# A bake's wall seconds by the one cost model (costs.py) the progress bar also shares its phases by; a
# machine's own bakes then scale it (Throughput). The panel does not read materials, so its estimate
# leaves the emitting faces' cost in the direct light out (an emissive glTF map's asset takes longer than
# estimated); a finished bake's counts include them, so its recorded throughput stays the machine's.


def model_seconds(counts: Counts) -> float:
    """Seconds of a whole bake of these counts on the machine the costs were fitted on."""
    return phase_seconds(counts.patches, counts.elements, counts.texels or counts.elements, counts.rays_per_receiver,
                         counts.emitting_faces).total


# How many of a machine's latest bakes its throughput is taken from, and how far their ratios may
# spread (largest over smallest) for the estimate to be one number rather than a range.
REMEMBERED_BAKES = 8
SURE_SPREAD = 1.5
UNSURE_RANGE = (0.5, 2.0)  # the range around the model before this machine has baked anything


class Throughput:
    """A machine's own measured speed: for each of its latest bakes, the measured seconds over what
    the model says for the counts it built. Kept as JSON at `path` (Blender's user folder for the
    extension); a missing or unreadable file is a machine with no bakes yet."""

    def __init__(self, path: str | None) -> None:
        self.path = path
        self.ratios: list[float] = []
        if path is not None:
            try:
                with open(path, encoding="utf-8") as handle:
                    ratios = json.load(handle).get("ratios", [])
                self.ratios = [float(r) for r in ratios if isinstance(r, (int, float)) and 0 < r < 1e6][-REMEMBERED_BAKES:]
            except (OSError, ValueError, AttributeError):
                self.ratios = []

    def record(self, counts: Counts, seconds: float) -> None:
        """Remember one finished bake (its real counts and wall seconds) and save."""
        if not (seconds > 0 and math.isfinite(seconds)):
            return
        self.ratios = (self.ratios + [seconds / model_seconds(counts)])[-REMEMBERED_BAKES:]
        if self.path is not None:
            try:
                os.makedirs(os.path.dirname(self.path), exist_ok=True)
                with open(self.path + ".part", "w", encoding="utf-8") as handle:
                    json.dump({"ratios": self.ratios}, handle)
                os.replace(self.path + ".part", self.path)
            except OSError:
                pass  # an estimate is not worth failing a bake over

    def seconds(self, counts: Counts) -> tuple[float, float]:
        """The time a bake of these counts will take here: (low, high), equal when sure."""
        model = model_seconds(counts)
        if not self.ratios:
            return model * UNSURE_RANGE[0], model * UNSURE_RANGE[1]
        low, high = min(self.ratios), max(self.ratios)
        if high / low > SURE_SPREAD:
            return model * low, model * high
        middle = statistics.median(self.ratios)
        return model * middle, model * middle


def duration(seconds: float, about: bool = True) -> str:
    """A time span in an artist's words: "about 12 s", "about 3 min", "about 1.5 h" ("12 s" without `about`)."""
    if seconds < 60:
        text = f"{max(seconds, 1):.0f} s"
    elif seconds < 3600:
        text = f"{seconds / 60:.0f} min"
    else:
        text = f"{seconds / 3600:.1f} h"
    return f"about {text}" if about else text


def duration_range(low: float, high: float) -> str:
    """ "about 12 s" when sure, else "5 s to 20 s"."""
    shown = duration(low, about=False), duration(high, about=False)
    if high <= 1.05 * low or shown[0] == shown[1]:
        return duration(0.5 * (low + high))
    return f"{shown[0]} to {shown[1]}"
