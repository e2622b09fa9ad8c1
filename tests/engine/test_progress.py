"""The time left and the previews' pacing (progress.py), on a clock the tests drive: each tolerance
follows from how the estimate blends the cost model's rate with the rate it sees."""
from __future__ import annotations

import numpy as np
import pytest

from radiosity_addon import costs, progress
from radiosity_addon.progress import PRIOR_SECONDS, Previewer, Progress, Tracker
from radiosity_addon.solvers import interim


@pytest.fixture
def clock(monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: now[0])
    monkeypatch.setattr(progress.time, "time", lambda: now[0])
    return now


def run_phase(clock, tracker: Tracker, seconds: float, step: float = 0.1) -> None:
    """The Direct light phase at a steady pace: done in `seconds`, a step reported every `step`."""
    tracker.begin("Direct light")
    for k in range(1, round(seconds / step) + 1):
        clock[0] += step
        tracker.tell(k * step / seconds)
        if k * step >= 0.5 * seconds:
            return


@pytest.mark.parametrize("model_over_truth", [0.5, 2.0])
def test_a_long_phase_the_model_misjudged_by_two_is_told_by_its_pace(clock, model_over_truth):
    """A 20 s phase the model put at 10 s or 40 s, half done: the rest by its pace (10 s) weighs the
    10 s watched against the model's PRIOR_SECONDS, so the time left is off by
    PRIOR_SECONDS / (PRIOR_SECONDS + 10) x |model / truth - 1| of the true 10 s (no later phase: the
    model gives them nothing)."""
    tracker = Tracker(None, None, None)
    tracker.plan(direct=20.0 * model_over_truth, assembly=0.0, solve=0.0, write=0.0)
    run_phase(clock, tracker, 20.0)
    left = tracker.seconds_left()
    off = PRIOR_SECONDS / (PRIOR_SECONDS + 10.0) * (model_over_truth - 1)
    assert left == pytest.approx(10.0 * (1 + off), rel=1e-9)


def test_a_phase_as_the_model_says_is_told_exactly_and_the_wait_since_its_last_step_counts(clock):
    tracker = Tracker(None, None, None)
    tracker.plan(direct=8.0, assembly=0.0, solve=0.0, write=0.0)
    run_phase(clock, tracker, 8.0)
    assert tracker.seconds_left() == pytest.approx(4.0)
    clock[0] += 1.0  # a step under way, not yet reported
    assert tracker.seconds_left() == pytest.approx(3.0)


def test_a_phase_ending_in_a_step_timed_apart_counts_that_step_at_its_own_seconds(clock):
    """Steps at the model's pace take the phase to 80%; its rest is one step (the last preview)
    that takes 3 s, not the fifth of 8 s the pace would give it: half way, 30% of the phase at its
    rate (2.4 s) and the 3 s are left; once the steps are done, the 3 s less the wait since."""
    tracker = Tracker(None, None, None)
    tracker.plan(direct=8.0, assembly=0.0, solve=0.0, write=0.0)
    run_phase(clock, tracker, 8.0)
    tracker.ends_with(0.8, 3.0)
    assert tracker.seconds_left() == pytest.approx(0.3 * 8.0 + 3.0)
    clock[0] += 2.4
    tracker.tell(0.8)
    assert tracker.seconds_left() == pytest.approx(3.0)
    clock[0] += 2.5  # most of the last step waited for
    assert tracker.seconds_left() == pytest.approx(0.5)
    tracker.begin("Bounces")  # a new phase has no tail
    assert tracker.tail is None


def test_the_time_left_of_a_message_read_late_is_what_is_left_when_read(clock):
    told = Progress("Direct light", 0.5, 6.0, 1.0)
    clock[0] += 2.5
    assert told.left_now() == pytest.approx(3.5)
    clock[0] += 10.0
    assert told.left_now() == 0.0
    assert Progress("Preparing", 0.0, None, 1.0).left_now() is None


def test_after_a_preview_the_next_waits_its_cost_over_the_budget(clock):
    """A preview that took t seconds is followed by at least t / PREVIEW_BUDGET seconds without one
    (never less than PREVIEW_INTERVAL), so previews take at most that share of any stretch of the bake."""
    sent = []
    previewer = Previewer(lambda maps, phase: sent.append(phase), clock[0])

    def slow():  # a preview that takes 0.3 s to make
        clock[0] += 0.3
        return []

    previewer.show(slow, "Direct light")
    assert len(sent) == 1
    wait = 0.3 / progress.PREVIEW_BUDGET
    clock[0] += wait - 0.01
    assert not previewer.due()
    clock[0] += 0.02
    assert previewer.due()
    previewer.show(lambda: [], "Direct light")  # a cheap one: the interval alone spaces the next
    clock[0] += progress.PREVIEW_INTERVAL - 0.01
    assert not previewer.due()
    clock[0] += 0.02
    assert previewer.due()


STEP = 1 / 64  # seconds: the driven clock's steps below, and the intervals, in binary fractions so that they add exactly


class TimedShots:
    """What InterimShots needs of a Shooting, each shot taking a STEP of the driven clock."""

    def __init__(self, clock):
        self.clock = clock
        self.radiosity = np.zeros((1, 3))

    def stop_test(self, residual, shots):
        return None

    def residual(self):
        return 1.0

    def shoot_once(self):
        self.clock[0] += STEP
        return 0


@pytest.mark.parametrize("assembly, preview, last_preview", [(0.3, 0.25, 0.0625), (0.5, 0.1875, 0.0625), (3.0, 0.3125, 0.0625),
                                                             (2.0, 0.0, 0.0), (2.0, 0.5, 0.125)])
def test_the_bounces_model_of_shots_and_previews_beside_the_assembly_is_what_they_take(clock, monkeypatch, assembly, preview,
                                                                                       last_preview):
    """costs.watched_seconds against the shots' own pacing (InterimShots.tick) and the previewer's:
    the assembly's threads move on only while its calling thread waits (here in STEPs, a tick after
    each, as run_blocks ticks after each wait), bursts and previews in between."""
    monkeypatch.setattr(interim, "INTERVAL", 24 * STEP)
    monkeypatch.setattr(interim, "BURST", 8 * STEP)
    monkeypatch.setattr(progress, "PREVIEW_INTERVAL", 24 * STEP)
    clock[0] = 1024.0
    previewer = Previewer((lambda maps, phase: None) if preview else None, clock[0])

    def costing(seconds):
        def make():
            clock[0] += seconds
            return []
        return make

    previewer.show(costing(last_preview), "Direct light", force=True)  # the Direct light's last, just before
    shots = interim.InterimShots(TimedShots(clock), lambda radiosity, received: previewer.show(costing(preview), "Bounces"),
                                 np.zeros(1, dtype=bool))
    began, work = clock[0], 0.0
    while work < assembly:
        clock[0] += STEP
        work += STEP
        if work < assembly:  # the last step ends the assembly
            shots.tick()
    took = clock[0] - began
    assert took == pytest.approx(costs.watched_seconds(assembly, preview, last_preview), abs=STEP)
    assert shots.shots >= 8 * int(assembly // (24 * STEP))  # a burst at least each interval of the assembly's own time
    assert (previewer.count > 1) == (preview > 0 and assembly > 24 * STEP)  # previews came, where they could


def test_the_stand_ins_measuring_rays_are_told_at_their_own_pace_once_blocks_are_done(clock):
    """The Direct light's tail is the stand-ins' measuring rays, modelled at 0.2 s; they run three
    times slower. Before a block is done the model's 0.2 s is left; half way, at 0.3 s, the rest is
    the model's 0.1 s and the pace's 0.3 s weighed as PRIOR_SECONDS against the 0.3 s watched."""
    from radiosity_addon.stages.lighting import _measuring_progress

    tracker = Tracker(None, None, None)
    tracker.plan(direct=8.0, assembly=0.0, solve=0.0, write=0.0)
    run_phase(clock, tracker, 8.0)
    tracker.tell(0.9)
    tracker.ends_with(0.9, 0.2)
    tell = _measuring_progress(tracker, 0.2)
    tell(0.0)
    assert tracker.seconds_left() == pytest.approx(0.2)
    clock[0] += 0.3
    tell(0.5)
    left = tracker.seconds_left()
    assert left == pytest.approx((PRIOR_SECONDS * 0.1 + 0.3 * 0.3) / (PRIOR_SECONDS + 0.3))
    assert 0.1 < left < 0.3


def test_the_share_of_blocks_done_counts_those_under_way_by_the_time_the_finished_took(clock):
    """Four blocks in two threads: the first ends at 1 s while the second, begun with it, is 0.9 s in
    (0.9 of a block, by the first's time): 1.9 of 4 done, not 1. A block under way counts at most
    PARTLY_DONE; before any block ends, none; blocks of other sizes, by their size."""
    from radiosity_addon.solvers.blocks import PARTLY_DONE, _share_done

    now = clock[0]
    assert _share_done([1.0] * 4, {0: now - 0.5, 1: now - 0.5}, {}) == 0.0
    assert _share_done([1.0] * 4, {0: now - 1.0, 1: now - 0.9}, {0: 1.0}) == pytest.approx(1.9 / 4)
    assert _share_done([1.0] * 4, {0: now - 3.0, 1: now - 2.0}, {0: 1.0}) == pytest.approx((1 + PARTLY_DONE) / 4)
    assert _share_done([1.0] * 4, {k: now - 1.0 for k in range(4)}, {k: 1.0 for k in range(4)}) == 1.0
    # a block a quarter the size of the other ended in 0.25 s: the big one, 0.5 s in, is half done
    assert _share_done([1.0, 4.0], {0: now - 0.5, 1: now - 0.5}, {0: 0.25}) == pytest.approx((1.0 + 2.0) / 5.0)
