"""The bake pipeline: lightmap UVs -> VPLs -> effect decisions -> progressive shooting -> lightmaps."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .report import BakeReport
from .scene import Scene
from .settings import BakeSettings
from .textures import Lightmap


@dataclass
class Progress:
    """Sent to the progress callback between shots: phase name, shots so far, and the residual bound."""

    phase: str
    shots: int
    residual: float


@dataclass
class BakeResult:
    """lightmaps: one per scene surface, same order. vpl_*: the VPLs, for the point view."""

    lightmaps: list[Lightmap]
    report: BakeReport
    vpl_positions: np.ndarray
    vpl_radiosity: np.ndarray
    vpl_surface: np.ndarray


def bake(
    scene: Scene,
    settings: BakeSettings,
    progress: Callable[[Progress], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> BakeResult:
    raise NotImplementedError
