"""Shots taken while a gathering solve's factors are assembled, so the light keeps coming in front of
the artist: about once a second the assembly's calling thread (run_blocks' waiting loop) shoots from
the brightest unshot elements for a moment, computing each shooter's factors as it shoots (the seed's
progressive radiosity), and hands the light so far to the preview. When the time limit ends the
assembly, that light is the bake's. Otherwise the gathering solve starts from the source light as it
always does, so the finished light does not depend on the previews or on their timing.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .shooting import Shooting

INTERVAL = 0.4  # seconds between bursts of shots, each a preview (progress.PREVIEW_INTERVAL)
BURST = 0.15  # seconds of shooting per burst, taken from the assembly's own threads' time


@dataclass
class InterimShots:
    """Progressive shooting beside the assembly (`tick` from its progress callback). `unshot_sources`
    (N,) marks the elements that emit: the light is previewed once each has shot (before, a preview
    would show less of their light than the direct light's preview did)."""

    shooting: Shooting
    on_iterate: Callable[[np.ndarray, np.ndarray], None] | None
    unshot_sources: np.ndarray
    shots: int = 0
    last: float = 0.0

    def __post_init__(self) -> None:
        self.shooting.received = np.zeros_like(self.shooting.radiosity)
        self.unshot_sources = self.unshot_sources.copy()
        self.last = time.perf_counter()

    def tick(self) -> None:
        """Shoot for BURST seconds if INTERVAL has passed since the last burst, then preview."""
        now = time.perf_counter()
        if now - self.last < INTERVAL:
            return
        shooting, end = self.shooting, now + BURST
        while time.perf_counter() < end and shooting.stop_test(shooting.residual(), self.shots) is None:
            self.unshot_sources[shooting.shoot_once()] = False
            self.shots += 1
        self.last = time.perf_counter()
        if self.on_iterate is not None and self.shots and not self.unshot_sources.any():
            self.on_iterate(shooting.radiosity, shooting.received)

    def caught_up(self, on_iterate: Callable[[np.ndarray, np.ndarray], None]) -> Callable[[np.ndarray, np.ndarray], None]:
        """The gathering solve's previews once its light holds as much power as the shots had shown
        (it starts again from the source light): until then the preview keeps the shots' picture."""
        area = self.shooting.kernel.elements.area
        shown = float(area @ self.shooting.radiosity.sum(axis=1)) if self.shots else 0.0
        passed = [shown <= 0.0]

        def gated(radiosity: np.ndarray, gathered: np.ndarray) -> None:
            passed[0] = passed[0] or float(area @ radiosity.sum(axis=1)) >= shown
            if passed[0]:
                on_iterate(radiosity, gathered)

        return gated
