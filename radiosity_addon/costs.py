"""What a bake's work costs: one model of seconds per unit of work, by phase, for the sidebar's estimate
before a bake (estimates.model_seconds) and the progress bar's shares and time left during it
(stages.lighting.plan, progress.Tracker).

The phases' unit costs are fitted by bench/estimates_bench.py to the seconds each phase of its bakes took
(the report's `seconds`: "direct", "solve", "textures"), and the preparation's to what is left of each
bake's wall time (reading the scene in Blender, orienting, the atlases, the checks) on this project's
two-core machines; tests/engine/test_estimates.py checks them against bench/results/estimates.json. A
machine's own bakes then scale the whole (estimates.Throughput, and the pace the progress bar sees).
"""
from __future__ import annotations

from dataclasses import dataclass

from . import progress
from .solvers import interim
from .solvers.solver import DENSE_UP_TO
from .transport.direct import EMITTER_SAMPLES, SKY_SAMPLES, SOFT_SAMPLES
from .transport.effects import REACHABILITY_PATCH_LIMIT

# Preparing: a start, each patch (reading, orienting, its chart in the atlas), each pair of patches of
# the reachability test (effects.reachable_patches, skipped past its patch limit) and each element
# (sampling, its footprint, the effects' tests).
SECONDS_TO_START = 0.15
SECONDS_PER_PATCH = 8.4e-05
SECONDS_PER_PATCH_PAIR = 0.0
SECONDS_PER_ELEMENT = 7.1e-05
# Direct light: each receiving texel (or element when there are no texels), each of its shadow rays, and
# each emitting face whose light it takes (its form factor and a visibility test, grouped past
# emitters.MAX_EMITTER_PATCHES: a glTF emissive map's faces).
SECONDS_PER_RECEIVER = 0.0
SECONDS_PER_RAY = 1.5e-07
SECONDS_PER_EMITTING_FACE = 6.4e-07
# Bounces: the factors (the dense solve's start and the matrix's pairs, or past DENSE_UP_TO the hierarchy's
# node links) and the gathers over them (GATHERS products, a threshold of 1e-3's usual count). bench/engine_bench.py's
# hierarchical bakes from 4.9k to 71k elements: their links per element grow as N^(LINKS_EXPONENT - 1),
# LINKS_PER_ELEMENT at the dense limit, and each link took 2.2 to 2.6 us of the solve, gathers included.
SECONDS_TO_SOLVE = 0.17  # the dense solve's start, whatever its size (its threads, the kernel's tables, the solver's set-up)
SECONDS_PER_PAIR = 9.6e-08
SECONDS_PER_SOLVED_ELEMENT = 5.9e-05  # of the dense solve, beside its pairs: each element, and more for a stand-in
SECONDS_PER_STAND_IN = 0.00064  # (an element merged from a detailed mesh's faces, whose footprint is its triangles)
SECONDS_PER_LINK = 2.4e-6
LINKS_PER_ELEMENT = 710
LINKS_EXPONENT = 1.37
SECONDS_PER_ENTRY = 1.5e-9
GATHERS = 14
# Writing textures: interpolating and writing each texel, growing each image past its charts' borders
# (every pixel of the image, covered or not: a detailed mesh's atlas holds many more pixels than
# texels) and stitching the charts' seams (by patch).
SECONDS_PER_TEXEL = 0.0
SECONDS_PER_PIXEL = 3.6e-07
SECONDS_PER_SEAM_PATCH = 5.9e-06
# The stand-in elements' factors measured by their texels' rays (lightmaps/stand_ins.py): each ray, its
# landing search included, in the bake's threads. Measured on the decimated Sponza at Draft: 616k rays
# in 1.7 s on this project's two-core machines.
SECONDS_PER_LANDING_RAY = 2.8e-06
# What follows the texels' last chunk (stages.lighting._refined): each gathering texel's smoothing
# (its view rays and its neighbours in the lightmap), and each texel's corrections for each hot
# element. Measured on the real-asset bench's furnished room at Medium: 71k gathering texels smoothed
# in 0.79 s, 1.03M texels corrected for 8 hot elements in 0.80 s.
SECONDS_PER_SMOOTHED_TEXEL = 1.1e-05
SECONDS_PER_HOT_TEXEL = 9.7e-08


@dataclass(frozen=True)
class PhaseSeconds:
    """Seconds each phase of a bake should take on the machines the costs were fitted on."""

    preparing: float
    direct: float
    assembly: float  # of the Bounces: building the factors
    solve: float  # of the Bounces: the gathers over them
    write: float

    @property
    def total(self) -> float:
        return self.preparing + self.direct + self.assembly + self.solve + self.write


def phase_seconds(patches: int, elements: int, receivers: int, rays_per_receiver: int, emitting_faces: int = 0,
                  direct_per_receiver: float | None = None, pixels: int | None = None, stand_ins: int = 0) -> PhaseSeconds:
    """The phases of a bake of `patches` patches solved on `elements` elements, whose direct light
    reaches `receivers` texels (or elements, when every texel is one) by `rays_per_receiver` rays
    each and from `emitting_faces` emitting faces (the texels of a two-level bake; 0 where unknown).
    `direct_per_receiver`: the seconds a point's lamps, sky and emitters took in this very scene
    (the bake times its elements' before planning), for the rays' and emitting faces' modelled cost.
    `pixels`: the lightmap images' pixels, once their atlases are made (before: one a receiver);
    `stand_ins`: how many of the elements are stand-ins (merged from a detailed mesh's faces)."""
    n = float(elements)
    dense = elements <= DENSE_UP_TO
    entries = n * n if dense else node_links(elements)
    pairs = float(patches) ** 2 if patches <= REACHABILITY_PATCH_LIMIT else 0.0
    return PhaseSeconds(
        preparing=SECONDS_TO_START + patches * SECONDS_PER_PATCH + pairs * SECONDS_PER_PATCH_PAIR + n * SECONDS_PER_ELEMENT,
        direct=receivers * (SECONDS_PER_RECEIVER + (rays_per_receiver * SECONDS_PER_RAY + emitting_faces * SECONDS_PER_EMITTING_FACE
                                                    if direct_per_receiver is None else direct_per_receiver)),
        assembly=((SECONDS_TO_SOLVE if elements else 0.0) + 0.5 * n * n * SECONDS_PER_PAIR + n * SECONDS_PER_SOLVED_ELEMENT
                  + stand_ins * SECONDS_PER_STAND_IN if dense else entries * (SECONDS_PER_LINK - GATHERS * SECONDS_PER_ENTRY)),
        solve=GATHERS * entries * SECONDS_PER_ENTRY,
        write=receivers * SECONDS_PER_TEXEL + (receivers if pixels is None else pixels) * SECONDS_PER_PIXEL
        + patches * SECONDS_PER_SEAM_PATCH,
    )


def shadow_rays(lamps: int, sky: bool, emitting: bool) -> int:
    """Shadow rays per receiver of the direct light (direct.py): per lamp that shines, for the sky,
    and for the emitting faces."""
    return SOFT_SAMPLES * lamps + (SKY_SAMPLES if sky else 0) + (EMITTER_SAMPLES if emitting else 0)


def node_links(elements: int) -> float:
    """The hierarchy's node and pair links for `elements` elements (past the dense limit)."""
    return LINKS_PER_ELEMENT * elements * (elements / DENSE_UP_TO) ** (LINKS_EXPONENT - 1)


def measuring_seconds(stand_ins: int, texels_per_element: float, rays_per_texel: int, texels_per_stand_in: int) -> float:
    """Seconds the stand-ins' measuring rays take: each casts `rays_per_texel` from up to
    `texels_per_stand_in` of its texels (taken as the mean texels per element, capped)."""
    return stand_ins * min(float(texels_per_element), float(texels_per_stand_in)) * rays_per_texel * SECONDS_PER_LANDING_RAY


def refining_seconds(gathering: int, texels: int, hot: int) -> float:
    """Seconds of the gathering texels' smoothing and the hot elements' corrections."""
    return gathering * SECONDS_PER_SMOOTHED_TEXEL + texels * hot * SECONDS_PER_HOT_TEXEL


def watched_seconds(assembly: float, preview: float, last_preview: float) -> float:
    """Wall seconds of an assembly that takes `assembly` seconds alone, with the bursts of shots beside
    it (solvers/interim.py) and, after a burst, a preview of `preview` seconds whenever one is due (progress.Previewer's
    spacing; the one just before the assembly took `last_preview`). Neither the bursts nor the
    previews let the assembly on: they run in its calling thread, hold the interpreter and share the
    cores (on the demo at Medium, 0.48 s of assembly took 0.78 s beside a burst and a preview of
    0.16 s). `preview` 0: no one watches, only the bursts (a time limit). With no interval between
    bursts (a burst at every tick of the assembly's wait) the assembly's own seconds are returned:
    how far it gets between ticks is not modelled."""
    if interim.INTERVAL <= 0:
        return max(assembly, 0.0)
    wall, left, shown_at, cost, previewing = 0.0, max(assembly, 0.0), 0.0, last_preview, 0.0
    while True:
        moving = max(interim.INTERVAL - previewing, 0.0)  # the assembly's seconds before the next burst
        if left <= moving:
            return wall + previewing + left
        left -= moving
        wall += max(interim.INTERVAL, previewing) + interim.BURST  # to the end of that burst
        previewing = 0.0
        if preview > 0 and wall - shown_at >= max(progress.PREVIEW_INTERVAL, cost / progress.PREVIEW_BUDGET):
            previewing, shown_at, cost = preview, wall + preview, preview
