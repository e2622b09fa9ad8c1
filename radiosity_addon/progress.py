"""How far a bake has come, in the artist's terms: phases, the share done, the time left, previews.

A bake runs four phases: Preparing (reading the geometry into elements and texels), Direct light
(every texel's light straight from lamps, sky and emitters), Bounces (the radiosity solve) and
Writing textures. Once the elements and texels are known, each phase gets a share of the bar in
proportion to its expected seconds by the cost model (costs.py); within a phase the share done comes
from the phase's own count, so the bar fills from 0 to 1 without ever going back. The time left is
the current phase's rest at the rate it goes (the model's, until the phase has been watched a while)
and the later phases by the model.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .settings import BakeCancelled

PHASES = ("Preparing", "Direct light", "Bounces", "Writing textures")
PREPARING_SHARE = 0.05  # of the bar, before the plan is known
MEASURED_SECONDS = 0.5  # of the planned phases, before the time left is told
PACE_SECONDS = 2.0  # a phase's pace is taken over its last this many seconds
PRIOR_SECONDS = 0.5  # the cost model's time for a phase counts as this many seconds of watching it
# Seconds between previews, at least: the steps that make them (a batch of texels, a burst of shots)
# take up to a quarter second more, and the preview's budget below spaces them further on big lightmaps.
PREVIEW_INTERVAL = 0.4
PREVIEW_BUDGET = 0.2  # previews may take at most this share of the bake's time


def weighed(modelled: float, by_pace: float, watched: float) -> float:
    """Seconds left of work the cost model gives `modelled` and its pace so far `by_pace`, after it
    was watched for `watched` seconds: the model counts as PRIOR_SECONDS of watching."""
    return (PRIOR_SECONDS * modelled + watched * by_pace) / (PRIOR_SECONDS + watched)


@dataclass
class Progress:
    """What the progress callback receives.

    phase:        one of PHASES, in the artist's words.
    fraction:     share of the whole bake done, 0 to 1, never decreasing.
    seconds_left: measured estimate of the time left, None until there is enough to measure.
    residual:     bound on the light still missing from the solve, as a share of the emitted light
                  (1 before the first bounce).
    detail:       the technical step, for tooltips and logs ("form factors 40%", "gather 5").
    made:         when it was made (time.time(): the same clock in the process that shows it).
    """

    phase: str
    fraction: float
    seconds_left: float | None
    residual: float
    detail: str = ""
    made: float = field(default_factory=lambda: time.time())

    def left_now(self) -> float | None:
        """The time left as of now: a message read a while after it was made (behind a preview in the
        pipe, or between redraws) has that while less."""
        return None if self.seconds_left is None else max(self.seconds_left - (time.time() - self.made), 0.0)


class Tracker:
    """Keeps the phase shares, reports progress, polls for a cancel and watches the time limit."""

    def __init__(self, progress: Callable[[Progress], None] | None, should_cancel: Callable[[], bool] | None,
                 time_limit: float | None) -> None:
        self.callback = progress
        self.should_cancel = should_cancel
        self.started = time.perf_counter()
        self.deadline = None if time_limit is None else self.started + time_limit
        self.shares = {PHASES[0]: PREPARING_SHARE}
        self.phase = PHASES[0]
        self.base = 0.0  # bar covered by the phases before this one
        self.fraction = 0.0
        self.residual = 1.0
        self.assembly_share = 0.5  # of the Bounces phase: building the factors, before the gathers
        self.expected: dict[str, float] = {}  # seconds each phase after Preparing should take, by the cost model
        self.took: dict[str, float] = {}  # seconds each of those phases took, once over
        self.phase_began = self.started
        self.phase_done = 0.0  # share of the current phase done
        # (time, share done) of the current phase: its last PACE_SECONDS (or half its time, when longer),
        # and the point before them
        self.pace: list[tuple[float, float]] = [(self.started, 0.0)]
        self.tail: tuple[float, float] | None = None  # the current phase's (share its steps reach, seconds of its rest)

    def plan(self, direct: float, assembly: float, solve: float, write: float) -> None:
        """Share the rest of the bar by the expected seconds of each later phase."""
        rest = max(direct, 0.0) + max(assembly + solve, 0.0) + max(write, 0.0)
        remaining = 1.0 - self.fraction
        if rest <= 0:
            rest, direct, assembly, solve, write = 1.0, 0.0, 0.0, 0.0, 1.0
        self.assembly_share = assembly / (assembly + solve) if assembly + solve > 0 else 0.5
        self.shares = {PHASES[0]: self.fraction, PHASES[1]: remaining * direct / rest,
                       PHASES[2]: remaining * (assembly + solve) / rest, PHASES[3]: remaining * write / rest}
        self.expected = {PHASES[1]: direct, PHASES[2]: assembly + solve, PHASES[3]: write}

    def expect(self, phase: str, seconds: float) -> None:
        """A phase to come should take `seconds`, as this bake measured it: the time left follows (the
        bar's shares stay as planned)."""
        self.expected[phase] = seconds

    def ends_with(self, counted: float, seconds: float) -> None:
        """The current phase's steps take it to `counted` of the way; its rest is one step timed
        apart (the last preview of a phase) that takes `seconds`, whatever the steps' rate."""
        self.tail = (counted, seconds)

    def begin(self, phase: str) -> None:
        """Move on to `phase` (the bar jumps to the end of the phases before it)."""
        index = PHASES.index(phase)
        self.base = sum(self.shares.get(p, 0.0) for p in PHASES[:index])
        now = time.perf_counter()
        if self.phase in self.expected:
            self.took[self.phase] = now - self.phase_began
        self.phase, self.phase_began, self.phase_done, self.pace, self.tail = phase, now, 0.0, [(now, 0.0)], None
        self.tell(0.0)

    def tell(self, done: float, detail: str = "", residual: float | None = None) -> None:
        """The current phase is `done` (0 to 1) through; raises BakeCancelled if asked to stop."""
        if self.should_cancel is not None and self.should_cancel():
            raise BakeCancelled("bake cancelled")
        if residual is not None:
            self.residual = residual
        share = self.shares.get(self.phase, 0.0)
        done = min(max(done, 0.0), 1.0)
        if done > self.phase_done:
            self.phase_done = done
            now = time.perf_counter()
            window = max(PACE_SECONDS, 0.5 * (now - self.phase_began))  # the phase's later half, once long
            recent = [k for k, (at, _) in enumerate(self.pace) if at >= now - window]
            self.pace = self.pace[max(recent[0] - 1, 0) if recent else -1:] + [(now, done)]
        end = self.phase == PHASES[-1] and done == 1.0  # the shares' sum may round below 1
        self.fraction = 1.0 if end else max(self.fraction, min(1.0, self.base + share * done))
        if self.callback is not None:
            self.callback(Progress(self.phase, self.fraction, self.seconds_left(), self.residual, detail))

    def seconds_left(self) -> float | None:
        """The time left: the current phase's rest at its pace (and its tail, `ends_with`, at its own
        seconds), and the phases after it as the cost model expects them. The current phase's rest is
        the model's and the one its pace over its last PACE_SECONDS of steps (the later half of a long
        phase) gives, weighed as PRIOR_SECONDS against the seconds the phase has been watched: the
        first moments of a phase, with their one-off costs, move the figure only part of the way, and
        the longer a phase is watched the less the model counts. The time since its last step is taken
        off. None until MEASURED_SECONDS of the planned phases have passed.

        The pace of one phase does not carry to the next: the Direct light's model is this machine's
        own (timed on the elements), so what it misses is the phase's own work (texels that gather),
        which the later phases, fitted on their own, do not share. Carried, it doubled the decimated
        Sponza's 3 s of Bounces and Writing."""
        if not self.expected:
            return None
        current = self.phase if self.phase in self.expected else None
        measured = sum(self.took.values()) + (time.perf_counter() - self.phase_began if current else 0.0)
        if measured < MEASURED_SECONDS:
            return None
        left = 0.0
        if current is not None:
            (then, before), (last, after) = self.pace[0], self.pace[-1]
            counted, tail = self.tail if self.tail is not None else (1.0, 0.0)
            rest = max(counted - self.phase_done, 0.0)  # of the phase, from the last step done on
            seconds = rest * self.expected[current]
            watched = last - self.phase_began
            if after > before and watched > 0:
                by_pace = rest * (last - then) / (after - before)
                seconds = weighed(seconds, by_pace, watched)
            # the work since the last step goes on unseen; the tail follows at its own seconds
            left = max(seconds + tail - (time.perf_counter() - last), 0.0)
        later = PHASES[PHASES.index(self.phase) + 1:]
        return left + sum(self.expected.get(p, 0.0) for p in later)

    def out_of_time(self, grace: float = 0.0) -> bool:
        """Whether the time limit passed `grace` seconds ago or more."""
        return self.deadline is not None and time.perf_counter() >= self.deadline + grace

    def cancelled(self) -> bool:
        return self.should_cancel is not None and self.should_cancel()


class Previewer:
    """Calls `preview(lightmaps, phase)` with the bake so far, at most every PREVIEW_INTERVAL seconds
    and, after a preview that took t seconds, not before t / PREVIEW_BUDGET more have passed: previews
    take at most that share of any stretch of the bake, so its pace stays even (and the time left honest)."""

    def __init__(self, preview: Callable[[list, str], None] | None, started: float) -> None:
        self.preview = preview
        self.started = started
        self.last = -float("inf")
        self.cost = 0.0  # seconds the last preview took
        self.count = 0
        self.seconds: list[float] = []  # when each preview was ready, in seconds from the bake's start

    def due(self) -> bool:
        if self.preview is None:
            return False
        return time.perf_counter() - self.last >= max(PREVIEW_INTERVAL, self.cost / PREVIEW_BUDGET)

    def show(self, make: Callable[[], list], phase: str, force: bool = False) -> None:
        """Build the lightmaps with `make()` and send them, if a preview is due (or `force`)."""
        if self.preview is None or not (force or self.due()):
            return
        began = time.perf_counter()
        lightmaps = make()
        self.seconds.append(round(time.perf_counter() - self.started, 3))
        self.preview(lightmaps, phase)
        self.last = time.perf_counter()
        self.cost = self.last - began
        self.count += 1
