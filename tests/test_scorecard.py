"""The tuned loop against the flown one: the figures, and the rule "recommended" rests on."""

import control
import numpy as np
import pytest

from tuning import controllers, px4, scorecard
from tuning.scorecard import LoopScore, judge

TS = 0.004
FLOWN = controllers.px4_rate(TS, d_filter=30.0)


def test_the_thesis_plants_flown_gains_are_short_of_gain_margin():
    """PX4's law with (0.06, 0.08, 0.0015) on plant (6.5): 42 rad/s, 34° and 2.8 dB (python-control's
    margin() agrees); the rate step peaks 3.6 % over the DC gain and then creeps (the plant's slow zero at
    z = 0.9976 under the PI): not within 5 % in 3 s."""
    G = px4.thesis_pitch_plant(TS)
    s = scorecard.score(G, FLOWN, [0.06, 0.08, 0.0015])
    (_, Dc), (Ny, _) = FLOWN.paths([0.06, 0.08, 0.0015])
    gm, pm, *_ = control.margin(control.tf(Ny, Dc, TS) * G)
    assert s.crossover == pytest.approx(42.04, abs=0.05)
    assert s.phase_margin == pytest.approx(pm, abs=0.1) and s.gain_margin == pytest.approx(20 * np.log10(gm), abs=0.1)
    assert s.overshoot == pytest.approx(3.6, abs=0.2) and s.rise_time == pytest.approx(0.04, abs=0.0041)
    assert s.settling_time == np.inf and s.stable


def test_a_p_loop_on_a_lag_has_the_textbook_figures():
    """K = 1 on 0.5/(z − 0.9) at 10 ms: closed loop 0.5/(z − 0.4), DC 0.5/0.6, no overshoot; no phase
    crossover (gain margin inf); a unit torque step settles at 0.5/0.6 too."""
    s = scorecard.score(control.tf([0.5], [1, -0.9], 0.01), controllers.proportional(), [1.0])
    assert s.gain_margin == np.inf and s.overshoot == 0.0
    assert s.disturbance_peak == pytest.approx(0.5 / 0.6, rel=1e-3)
    assert s.rise_time == pytest.approx(0.03, abs=0.011)  # 0.4ᵏ: 10 → 90 % in ≈ 2.4 samples


def test_an_unstable_loop_has_no_step_figures():
    s = scorecard.score(control.tf([0.5], [1, -0.9], 0.01), controllers.proportional(), [5.0])
    assert not s.stable and np.isnan(s.rise_time)
    assert not judge(s, s).better and judge(s, s).cause == "unstable"


FAST = LoopScore(40.0, 45.0, 8.0, True, 0.03, 20.0, 0.2, 0.02, 0.5)


@pytest.mark.parametrize(
    ("tuned", "flown", "better", "cause"),
    [
        (FAST, LoopScore(40.0, 45.0, 8.0, True, 0.03, 20.0, 0.2, 0.02, 0.5), True, "as fast"),
        (LoopScore(35.0, 45.0, 8.0, True, 0.03, 20.0, 0.2, 0.02, 0.5), FAST, False, "slower"),  # 0.875 ×
        (LoopScore(36.0, 45.0, 8.0, True, 0.03, 20.0, 0.2, 0.02, 0.5), FAST, True, "as fast"),  # 0.9 ×
        (LoopScore(40.0, 39.0, 8.0, True, 0.03, 20.0, 0.2, 0.02, 0.5), FAST, False, "short of margin"),
        (LoopScore(40.0, 45.0, 5.9, True, 0.03, 20.0, 0.2, 0.02, 0.5), FAST, False, "short of margin"),
        # the flown loop short of margin: slower but better damped is the improvement
        (LoopScore(22.0, 50.0, 9.0, True, 0.05, 5.0, 0.2, 0.03, 0.6), LoopScore(42.0, 34.0, 2.8, True, 0.02, 81.0,
         0.4, 0.02, 0.5), True, "restores margin"),
        (LoopScore(22.0, 50.0, 9.0, True, 0.05, 5.0, 0.2, 0.03, 0.6), LoopScore(42.0, 29.0, 9.0, True, 0.02, 81.0,
         0.4, 0.02, 0.5), True, "restores margin"),
        # … but not at any price: below half the flown crossover it is slower all the same
        (LoopScore(20.0, 50.0, 9.0, True, 0.05, 5.0, 0.2, 0.03, 0.6), LoopScore(42.0, 34.0, 2.8, True, 0.02, 81.0,
         0.4, 0.02, 0.5), False, "slower"),
    ],
)  # fmt: skip
def test_the_rule(tuned, flown, better, cause):
    j = judge(tuned, flown)
    assert (j.better, j.cause) == (better, cause)
    assert f"{tuned.crossover:.3g} rad/s" in j.reason and f"{flown.crossover:.3g} rad/s" in j.reason


def test_documents_are_json_ready():
    doc = scorecard.score(control.tf([0.5], [1, -0.9], 0.01), controllers.proportional(), [1.0]).document()
    assert doc["gain_margin"] is None and doc["stable"] is True and isinstance(doc["crossover"], float)
