"""ArduPilot's laws and parameters: AC_PID step by step equals its family, the mapping, ranges, SID axes, the chirp."""

import numpy as np
import pytest
from scipy import signal

from tuning import ardupilot
from tuning.exceptions import TuningInputError

TS = 0.0025


def test_filter_alpha_is_ap_maths():
    assert ardupilot.filter_alpha(20.0, TS) == pytest.approx(TS / (TS + 1 / (2 * np.pi * 20.0)))
    assert ardupilot.filter_alpha(0.0, TS) == 1.0


@pytest.mark.parametrize("feedforward", [False, True])
def test_rate_step_equals_the_family_it_is_tuned_as(feedforward):
    """AC_PID replayed sample by sample (target, error and D filters, I on the current error, FF) is exactly
    the linear family tuning.controllers.ac_pid builds: u = C_r·r − C_y·y."""
    gains = ardupilot.RateGains(p=0.11, i=0.23, d=0.004, ff=0.05 if feedforward else 0.0, imax=10.0, fltt=20.0,
                                flte=10.0, fltd=15.0)  # fmt: skip
    params = {f"ATC_RAT_PIT_{k.upper()}": v for k, v in vars(gains).items()}
    family = ardupilot.rate_family("pitch", params, TS, feedforward=feedforward)
    theta = gains.theta(family.names)
    rng = np.random.default_rng(3)
    r, y = rng.standard_normal(3000), rng.standard_normal(3000)
    state, out = ardupilot.RateState(target=0.0), []
    for k in range(r.size):
        u, state = ardupilot.rate_step(state, r[k], y[k], gains, TS)
        out.append(u)
    (nr, den), (ny, _) = family.paths(theta)
    linear = signal.lfilter(nr, den, r) - signal.lfilter(ny, den, y)
    np.testing.assert_allclose(out, linear, atol=1e-10)


def test_integrator_clamps_at_imax_and_holds_while_limited():
    g = ardupilot.RateGains(p=0.0, i=1.0, d=0.0, imax=0.01, fltt=0.0, fltd=0.0)
    state = ardupilot.RateState()
    for _ in range(100):
        _, state = ardupilot.rate_step(state, 1.0, 0.0, g, TS)
    assert state.integrator == pytest.approx(0.01)
    held = ardupilot.RateState(target=0.0, integrator=0.005)
    _, after = ardupilot.rate_step(held, 1.0, 0.0, g, TS, limit=True)
    assert after.integrator == 0.005  # the output saturates: the error may not push the integrator further
    _, shrinks = ardupilot.rate_step(held, -1.0, 0.0, g, TS, limit=True)
    assert shrinks.integrator < 0.005


def test_first_step_starts_the_filters_at_the_target():
    g = ardupilot.RateGains(p=0.1, i=0.0, d=0.01, fltt=5.0, fltd=5.0)
    u, state = ardupilot.rate_step(ardupilot.RateState(), 2.0, 0.5, g, TS)
    assert (state.target, state.derivative) == (2.0, 0.0)
    assert u == pytest.approx(0.1 * 1.5)  # no derivative kick, no target lag


def test_parameters_round_trip_and_refuse_what_arducopter_lacks():
    gains = {"kp": 0.12, "ki": 0.2, "kd": 0.003, "kff": 0.01}
    names = ardupilot.parameters("roll-rate", gains)
    assert names == {"ATC_RAT_RLL_P": 0.12, "ATC_RAT_RLL_I": 0.2, "ATC_RAT_RLL_D": 0.003, "ATC_RAT_RLL_FF": 0.01}
    assert ardupilot.gains_from_parameters("roll-rate", names) == gains
    assert ardupilot.parameters("yaw-attitude", {"kp": 5.0}) == {"ATC_ANG_YAW_P": 5.0}
    with pytest.raises(TuningInputError, match=r"gains \['kd'\] do not exist for ArduPilot's 'pitch-attitude'"):
        ardupilot.parameters("pitch-attitude", {"kp": 5.0, "kd": 1.0})
    with pytest.raises(TuningInputError, match=r"expected <roll\|pitch\|yaw>-<rate\|attitude>"):
        ardupilot.parameters("x-velocity", {"kp": 1.0})


def test_defaults_fill_what_a_log_lacks():
    g = ardupilot.RateGains.from_parameters("yaw", {"ATC_RAT_YAW_P": 0.2})
    assert (g.p, g.i, g.flte, g.fltd) == (0.2, 0.018, 2.5, 0.0)
    assert ardupilot.attitude_gain({}, "pitch") == 4.5
    assert ardupilot.loop_sample_time({"SCHED_LOOP_RATE": 400}) == 0.0025
    with pytest.raises(TuningInputError, match="SCHED_LOOP_RATE must be > 0"):
        ardupilot.loop_sample_time({"SCHED_LOOP_RATE": 0})


def test_documented_ranges():
    found = ardupilot.violations({"ATC_RAT_PIT_P": 0.6, "ATC_RAT_YAW_P": 0.05, "ATC_ANG_RLL_P": 6.0, "X": 1e9})
    assert [v.describe() for v in found] == [
        "ATC_RAT_PIT_P = 0.6 is above ArduPilot's documented range [0.01, 0.5]",
        "ATC_RAT_YAW_P = 0.05 is below ArduPilot's documented range [0.1, 2.5]",
    ]


def test_sid_axes_decide_the_kind():
    kinds = {n: ardupilot.SID_AXES[n].tuned_kind for n in (2, 3, 5, 8, 11)}
    assert kinds == {2: "closed-loop-reference", 3: None, 5: "closed-loop-reference", 8: "closed-loop-reference",
                     11: "closed-loop-input"}  # fmt: skip
    assert (ardupilot.SID_AXES[10].axis, ardupilot.SID_AXES[10].units) == ("roll", "normalised")


def test_systemid_waveform_follows_mode_systemid():
    t = np.arange(0, 75, 0.0025)
    x, f = ardupilot.systemid_waveform(t, 0.1, 0.5, 40.0, 15.0, 70.0, 2.0)
    assert np.all(x[t > 70.0] == 0) and x[0] == 0
    assert np.max(np.abs(x)) <= 0.1 + 1e-12
    assert np.max(np.abs(x[(t > 20) & (t < 60)])) == pytest.approx(0.1, rel=1e-3)  # the window is 1 in between
    assert np.max(np.abs(x[t < 2])) < 0.01  # fading in
    assert f[t <= 4.0] == pytest.approx(0.5) and f[np.argmin(np.abs(t - 70.0))] == pytest.approx(40.0, rel=1e-3)
    assert np.all(np.diff(f[(t > 4) & (t <= 70)]) > 0)  # an exponential sweep
