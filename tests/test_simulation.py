"""Closed-loop experiments: the LTI algebra against a sample-by-sample PX4 loop, and its errors."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import controllers, px4, simulation
from tuning.exceptions import TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant()
RATE = px4.RateGains(p=0.06, i=0.1, d=0.001, ff=0.0, k=1.0, int_lim=10.0)
FAMILY = controllers.px4_rate(TS)
THETA = [0.06, 0.1, 0.001]


def _px4_cascade(excitation, where, kp_att, noise_q, noise_att):
    """Sample by sample: plant (6.5) as a state-space model, PX4's rate and attitude P laws."""
    ss = control.ss(PLANT)
    A, B, C = np.asarray(ss.A), np.asarray(ss.B).ravel(), np.asarray(ss.C).ravel()
    x, state, q_prev, angle = np.zeros(A.shape[0]), px4.RateState(), 0.0, 0.0
    n = excitation.size
    u, q_meas, att_meas = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        q = C @ x
        q_meas[k], att_meas[k] = q + noise_q[k], angle + noise_att[k]
        rate_sp = kp_att * (0.0 - att_meas[k]) + (excitation[k] if where == "reference" else 0.0)
        tau, state = px4.rate_step(state, rate_sp, q_meas[k], (q_meas[k] - q_prev) / TS, RATE, TS)
        q_prev = q_meas[k]
        u[k] = tau + (excitation[k] if where == "input" else 0.0)
        x = A @ x + B * u[k]
        angle += TS * q
    return u, q_meas, att_meas


@pytest.mark.parametrize("where", ["input", "reference"])
def test_cascade_matches_a_sample_by_sample_px4_loop(where):
    n = 3000
    rng = np.random.default_rng(0)
    ub = prbs(n, 5, 1e-3 if where == "input" else 1e-2, 1)  # small: PX4's iterm factor stays at 1 − 1e-6
    nq, na = 1e-4 * rng.standard_normal(n), 1e-5 * rng.standard_normal(n)
    u, q, att = _px4_cascade(ub, where, 8.0, nq, na)
    exp = simulation.closed_loop_experiment(
        PLANT,
        (FAMILY, THETA),
        ub,
        where=where,
        outer_plant=px4.integrator(TS),
        outer=(controllers.proportional(), [8.0]),
        noise_inner=nq,
        noise_outer=na,
    )
    scale = np.max(np.abs(u))
    np.testing.assert_allclose(exp.u, u, atol=1e-5 * scale)
    np.testing.assert_allclose(exp.y_inner, q, atol=1e-5 * np.max(np.abs(q)))
    np.testing.assert_allclose(exp.y_outer, att, atol=1e-5 * np.max(np.abs(att)))
    # the logged rate setpoint: attitude P on the measured angle, plus ū when injected there
    want_r = -8.0 * exp.y_outer + (ub if where == "reference" else 0.0)
    np.testing.assert_allclose(exp.r_inner, want_r, atol=1e-9)


def test_outputs_are_the_plant_driven_by_command_plus_disturbance():
    n = 4000
    rng = np.random.default_rng(1)
    d = 0.01 * rng.standard_normal(n)
    exp = simulation.closed_loop_experiment(
        PLANT, (FAMILY, THETA), prbs(n, 5, 0.05, 2), input_disturbance=d, noise_inner=0.02 * rng.standard_normal(n)
    )
    np.testing.assert_allclose(exp.y_inner_true, simulate(PLANT, exp.u + d), atol=1e-8)
    assert exp.y_outer is None


def test_outer_plant_from_the_input():
    n = 2000
    G = px4.integrator(TS)
    a = simulation.closed_loop_experiment(
        PLANT, (FAMILY, THETA), prbs(n, 5, 0.05, 3), outer_plant=G, outer=(controllers.proportional(), [8.0])
    )
    b = simulation.closed_loop_experiment(
        PLANT,
        (FAMILY, THETA),
        prbs(n, 5, 0.05, 3),
        outer_plant=PLANT * G,
        outer=(controllers.proportional(), [8.0]),
        outer_input="u",
    )
    np.testing.assert_allclose(a.y_outer, b.y_outer, atol=1e-8)


def test_errors():
    with pytest.raises(TuningInputError, match="does not stabilise"):
        simulation.closed_loop_experiment(PLANT, (FAMILY, [-0.5, 0.1, 0.0]), np.ones(100))
    with pytest.raises(TuningInputError, match="where must be"):
        simulation.closed_loop_experiment(PLANT, (FAMILY, THETA), np.ones(100), where="output")
    with pytest.raises(TuningInputError, match="needs both outer and outer_plant"):
        simulation.closed_loop_experiment(PLANT, (FAMILY, THETA), np.ones(100), outer_plant=px4.integrator(TS))
