"""What a bake will cost and how close it will come, before it runs: the quality presets and the fits
behind the sidebar's estimate, all measured by the accuracy study (bench/accuracy_study.py, whose rows
are in docs/accuracy.csv) on the Cornell box against a Cycles reference. They are estimates for
scenes like that one (a closed room with blocks, lit by one panel); tests/engine/test_estimates.py
checks them against the committed study, so a new study that moves them fails until they follow.
"""
from __future__ import annotations

from dataclasses import dataclass

# The study's Cornell box (radiosity_addon.scenes.cornell_box): a 2 x 2 x 2 room.
STUDY_DIAGONAL = 12.0**0.5


@dataclass(frozen=True)
class QualityPreset:
    """A spacing relative to the scene's size and a stopping threshold, with what they measured on
    the study's Cornell box: texel relative RMSE against the Cycles reference, and the wall time of
    the whole bake relative to Draft's."""

    key: str
    label: str
    texels_per_diagonal: float  # spacing = scene diagonal / this
    threshold: float
    measured_rmse: float
    measured_p95: float  # 95% of texels are within this relative error
    relative_cost: float

    def spacing(self, diagonal: float) -> float:
        return diagonal / self.texels_per_diagonal

    def description(self) -> str:
        return (f"Spacing = scene diagonal / {self.texels_per_diagonal:.0f}, stop at residual {self.threshold:g}. "
                f"Measured on a Cornell box against Cycles: {100 * self.measured_rmse:.1f}% texel RMSE, 95% of texels "
                f"within {100 * self.measured_p95:.0f}%, {self.relative_cost:.1f}x Draft's time")


PRESETS = (
    QualityPreset("DRAFT", "Draft", STUDY_DIAGONAL / 0.2, 1e-2, 0.018, 0.17, 1.0),
    QualityPreset("MEDIUM", "Medium", STUDY_DIAGONAL / 0.14, 1e-3, 0.018, 0.11, 1.8),
    QualityPreset("HIGH", "High", STUDY_DIAGONAL / 0.1, 1e-3, 0.012, 0.088, 3.2),
    QualityPreset("REFERENCE", "Reference", STUDY_DIAGONAL / 0.07, 1e-4, 0.0076, 0.050, 9.1),
)

# Wall seconds of a whole bake against its VPL count N, t = SECONDS_AT_1000 * (N / 1000) ** SECONDS_EXPONENT:
# the least-squares line in log-log through the study's Cornell rows (all spacings and thresholds,
# 876 to STUDY_LARGEST VPLs, on a 2-core machine). Past that the estimate grows as N^LARGE_EXPONENT
# from the fit's value there: the hierarchical solve's largest exponent over 5k -> 18k -> 71k VPLs in
# bench/engine_bench.py (docs/engine_bench.json). Draft and Medium measure the same RMSE on this box
# (Medium's texels do not line up with the blocks' edges); Medium's p95 is lower.
SECONDS_AT_1000 = 0.39
SECONDS_EXPONENT = 1.28
STUDY_LARGEST = 10897
LARGE_EXPONENT = 1.45


def preset(key: str) -> QualityPreset:
    for candidate in PRESETS:
        if candidate.key == key:
            return candidate
    raise KeyError(f"no quality preset {key!r}")


def estimate_vpl_count(area: float, spacing: float) -> int:
    """About how many VPLs a bake places: one per texel of side `spacing` over the surface area."""
    return max(round(area / spacing**2), 1) if spacing > 0 else 0


def estimate_seconds(vpl_count: int) -> float:
    """About how long a whole bake of this many VPLs takes on the study's machine."""
    n = max(vpl_count, 1)
    fitted = SECONDS_AT_1000 * (min(n, STUDY_LARGEST) / 1000.0) ** SECONDS_EXPONENT
    return fitted * (n / STUDY_LARGEST) ** LARGE_EXPONENT if n > STUDY_LARGEST else fitted


def duration(seconds: float, about: bool = True) -> str:
    """A time span in an artist's words: "about 12 s", "about 3 min", "about 1.5 h" ("12 s" without `about`)."""
    if seconds < 60:
        text = f"{max(seconds, 1):.0f} s"
    elif seconds < 3600:
        text = f"{seconds / 60:.0f} min"
    else:
        text = f"{seconds / 3600:.1f} h"
    return f"about {text}" if about else text
