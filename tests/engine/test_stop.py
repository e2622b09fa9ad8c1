"""Why a solve stopped: every StopReason's words for the report, and which reasons count as converged."""
from __future__ import annotations

from radiosity_addon.solvers.stop import StopReason, StopRule, stop_words

RULE = StopRule(power_threshold=1e-3, max_shots=40, time_limit=2.5)


def test_every_reason_has_its_words():
    shooting = {
        StopReason.DISPLAY_STEP: "converged: remaining light changes no texel by half an 8-bit display step",
        StopReason.THRESHOLD: "converged: residual 9.87e-04 below threshold 1.00e-03",
        StopReason.NO_UNSHOT_POWER: "converged: no unshot power left",
        StopReason.NO_RESIDUAL: "converged: no residual left",
        StopReason.NOT_FINITE: "stopped: the residual is not finite",
        StopReason.SHOT_CAP: "stopped by the shot cap (40) at residual 9.87e-04",
        StopReason.TIME_LIMIT: "stopped by the time limit (2.5 s) at residual 9.87e-04",
        StopReason.TIME_LIMIT_BEFORE_FIRST_BOUNCE:
            "stopped by the time limit (2.5 s) while the form factors were computed, before the first bounce",
    }
    assert set(shooting) == set(StopReason)
    for stop, words in shooting.items():
        assert stop_words(stop, RULE, 9.87e-4) == words


def test_a_gathering_solve_names_its_operator_and_gathers():
    words = stop_words(StopReason.SHOT_CAP, RULE, 0.5, 384, "GMRES on the dense factor matrix", 7)
    assert words == ("stopped by the shot cap (40, a sweep counting as 384 shots) at residual 5.00e-01 "
                     "(GMRES on the dense factor matrix, 7 gathers)")
    assert stop_words(StopReason.DISPLAY_STEP, RULE, 0.0, 384, "GMRES on 1,024 node and pair links", 13) == (
        "converged: remaining light changes no texel by half an 8-bit display step (GMRES on 1,024 node and pair links, 13 gathers)")


def test_converged_reasons():
    converged = {StopReason.DISPLAY_STEP, StopReason.THRESHOLD, StopReason.NO_UNSHOT_POWER, StopReason.NO_RESIDUAL}
    assert {stop for stop in StopReason if stop.converged} == converged
