"""Bake settings and the errors a bad scene or setting raises."""
from __future__ import annotations

from dataclasses import dataclass

AUTO_ON_OFF = ("auto", "on", "off")
STORE_KINDS = ("irradiance", "radiosity")


class BakeInputError(ValueError):
    """A scene or setting the engine cannot bake; the message names the object or setting at fault."""


class BakeCancelled(RuntimeError):
    """The bake was cancelled by the caller before it finished; nothing was produced."""


@dataclass
class BakeSettings:
    """How to bake.

    spacing:       lightmap texel size in scene units (one element per texel).
    threshold:     stop when the bound on what the unshot power can still add, relative to the
                   emitted power, falls below this; None picks it from the 8-bit display step.
    visibility, colour, interreflection: "auto" lets the engine decide from the scene, "on"/"off" force.
    unreachable:   whether surfaces no light can reach are still sampled ("auto": not if any exist).
    max_shots, time_limit: caps; a bake stopped by one says so in its report.
    dilation:      texels the lightmap is grown past chart borders so filtering never pulls in black.
    padding:       texels between charts in the atlas.
    max_memory_bytes: refuse settings whose estimated memory exceeds this (None: 3/4 of physical memory).
    texel_size:    lightmap texel side in scene units (None: the spacing), divided by each surface's
                   `lightmap_scale`. Finer than the spacing, the light is solved on elements at the
                   spacing and each texel takes its own direct light (receivers.py, texel_light.py).
    two_level:     "on" solves the light on elements at the spacing and lights each lightmap texel
                   from them (direct light per texel, bounced light interpolated); "off" makes every
                   texel an element; "auto" chooses "on" when texels are finer than the spacing.
    store:         what a lightmap texel holds: "irradiance", the light arriving (over pi, so a white
                   surface shows it as is; the material multiplies it by its own colour), or
                   "radiosity", the light leaving (albedo and emission included).
    """

    spacing: float = 0.05
    threshold: float | None = None
    visibility: str = "auto"
    colour: str = "auto"
    interreflection: str = "auto"
    unreachable: str = "auto"
    max_shots: int | None = None
    time_limit: float | None = None
    dilation: int = 4
    padding: int = 2
    max_memory_bytes: int | None = None
    texel_size: float | None = None
    two_level: str = "auto"
    store: str = "radiosity"

    def texel_for(self, lightmap_scale: float = 1.0) -> float:
        """The lightmap texel side of a surface with this `Surface.lightmap_scale`, in scene units."""
        return (self.texel_size or self.spacing) / lightmap_scale

    def validate(self) -> None:
        """Raise BakeInputError naming the first setting out of range."""
        import math

        if not (isinstance(self.spacing, (int, float)) and math.isfinite(self.spacing) and self.spacing > 0):
            raise BakeInputError(f"setting 'spacing' must be a positive number of scene units, got {self.spacing!r}")
        if self.threshold is not None and not (math.isfinite(self.threshold) and 0 < self.threshold < 1):
            raise BakeInputError(f"setting 'threshold' must be in (0, 1), got {self.threshold!r}")
        for name in ("visibility", "colour", "interreflection", "unreachable", "two_level"):
            if getattr(self, name) not in AUTO_ON_OFF:
                raise BakeInputError(f"setting '{name}' must be one of {AUTO_ON_OFF}, got {getattr(self, name)!r}")
        if self.max_shots is not None and self.max_shots < 1:
            raise BakeInputError(f"setting 'max_shots' must be at least 1, got {self.max_shots!r}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise BakeInputError(f"setting 'time_limit' must be positive seconds, got {self.time_limit!r}")
        if self.texel_size is not None and not (isinstance(self.texel_size, (int, float)) and math.isfinite(self.texel_size)
                                                and self.texel_size > 0):
            raise BakeInputError(f"setting 'texel_size' must be a positive number of scene units, got {self.texel_size!r}")
        if self.store not in STORE_KINDS:
            raise BakeInputError(f"setting 'store' must be one of {STORE_KINDS}, got {self.store!r}")
        if not 0 <= self.dilation <= 64:
            raise BakeInputError(f"setting 'dilation' must be 0..64 texels, got {self.dilation!r}")
        if not 0 <= self.padding <= 64:
            raise BakeInputError(f"setting 'padding' must be 0..64 texels, got {self.padding!r}")
