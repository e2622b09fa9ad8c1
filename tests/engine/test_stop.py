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



def test_the_display_rule_can_hold_while_no_reflector_has_light():
    """The display rule measures what the unshot light can still change against the brightest
    reflector. When no reflector gets any light (the demo box with its panel turned to face the
    ceiling it lies on), that peak is 0 and no residual could ever be small enough: the solve ran
    to its time limit, 22k gathers. It measures against the brightest element then. Two elements,
    an emitter at B = 10 and a reflector no light reaches: a residual of 1e-12 on the emitter,
    amplified by 1 / (1 - q) = 10 (q = 0.9, its row), is far below half a display step of 10, and
    one of 1 is not; in both shooting and gathering."""
    import numpy as np

    from radiosity_addon.solvers.gathering import Gathering
    from radiosity_addon.solvers.shooting import Shooting

    reflectance, emission = np.array([[0.9], [0.5]]), np.array([[1.0], [0.0]])
    radiosity = np.array([[10.0], [0.0]])
    reflector = np.array([False, True])

    def product(x: np.ndarray) -> np.ndarray:
        return np.vstack([x[:1], np.zeros_like(x[1:])])

    gathering = Gathering(product, reflectance, emission, np.ones(2), reflector, 1.0, 0.9, StopRule())
    assert gathering.display_converged(radiosity, np.array([[1e-12], [0.0]]))
    assert not gathering.display_converged(radiosity, np.array([[1.0], [0.0]]))
    for unshot, converged in ((1e-12, True), (1.0, False)):
        shooting = Shooting(None, reflectance, radiosity.copy(), np.array([[unshot], [0.0]]), np.array([unshot, 0.0]),
                            reflector, 1.0, 9.0, StopRule(), True)
        assert shooting.display_converged() is converged
