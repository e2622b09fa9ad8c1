"""What a bake did, as plain data: counts, residual, stop reason, timings and effect decisions."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field


@dataclass
class EffectDecision:
    """Whether one effect (occlusion, colour, interreflection, ...) was simulated, and why."""

    name: str
    enabled: bool
    reason: str
    forced: bool = False  # True when the user overrode the automatic decision

    def describe(self) -> str:
        state = "on" if self.enabled else "off"
        how = "forced" if self.forced else "auto"
        return f"{self.name}: {state} ({how}), {self.reason}"


@dataclass
class BakeReport:
    """Summary of one bake. `residual` is the bound on the relative error still unshot:
    remaining unshot power x rho_max / (1 - rho_max) over the emitted power."""

    vpl_count: int = 0
    texel_count: int = 0  # lightmap texels of the baked objects
    two_level: bool = False  # texels lit from coarser solve elements (else every texel is an element, an element)
    texel_size: float = 0.0  # the lightmap texel side in scene units (of a surface with lightmap scale 1)
    atlases: list[dict] = field(default_factory=list)  # per baked object: width, height, texels, texels_by_area
    gathering_texels: int = 0  # of those, texels that gathered their bounced light by rays
    patch_count: int = 0
    shots: int = 0  # progressive shots (shooting solve)
    gathers: int = 0  # products with the factor matrix or the node links (gathering solves)
    solve_method: str = ""  # "southwell" (shooting), "accelerated" (GMRES on the dense factor
    # matrix) or "hierarchical" (GMRES on node links)
    links: int = 0  # node and pair links (hierarchical solve)
    emitting_faces: int = 0  # emitting faces whose light the texels take by rays (two-level bakes)
    rays_cast: int = 0
    rays_skipped: int = 0  # pairs too close to need a ray (coincident ray ends)
    residual: float = 0.0
    unshot_fraction: float = 0.0
    stop_reason: str = ""
    converged: bool = False
    stopped_by_time_limit: bool = False  # the time limit ended the bake: the light is what it had then
    previews: int = 0  # previews sent while baking
    preview_seconds: list[float] = field(default_factory=list)  # when each was ready, seconds from the bake's start
    emitted_power: float = 0.0
    direct_power: float = 0.0  # power lamps and sky deliver (reflected share), before bounces
    seconds: dict[str, float] = field(default_factory=dict)
    effects: list[EffectDecision] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # objects or materials left out, with why
    notes: list[str] = field(default_factory=list)

    def solve_summary(self) -> str:
        """The solver's work in words: shots, or gathers on the factor matrix or the node links."""
        if self.solve_method == "accelerated":
            return f"{self.gathers} gathers on the factor matrix"
        if self.solve_method == "hierarchical":
            return f"{self.gathers} gathers on {self.links / 1e6:.1f} M hierarchy links"
        return f"{self.shots} shots"

    @property
    def total_seconds(self) -> float:
        return float(sum(self.seconds.values()))

    def to_dict(self) -> dict:
        data = asdict(self)
        data["total_seconds"] = self.total_seconds
        return data

    def to_json(self, **extra: object) -> str:
        data = self.to_dict()
        data.update(extra)
        return json.dumps(data, indent=2, sort_keys=False)
