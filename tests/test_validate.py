"""Closed loops, the model-matching cost (Campi's published values), step metrics, stability."""

import control
import numpy as np
import pytest
from scipy import optimize

from tuning import controllers, px4, reference, validate
from tuning.exceptions import TuningInputError

P = control.tf([1], [1, -0.6], 1.0)  # Campi et al. 2002, Example 1: z⁻¹/(1 − 0.6 z⁻¹)
M = control.tf([0.6], [1, -0.4], 1.0)
FAM = controllers.linear([control.tf([1, 0], [1, -1], 1.0)])  # θ/(1 − z⁻¹)


def _J(theta, convention="mean"):
    return validate.model_matching_cost(validate.closed_loop(P, FAM, [theta]), M, convention=convention)


def test_campi_published_costs_with_the_2pi_convention():
    assert _J(0.339, "2pi") == pytest.approx(1.3503, abs=5e-5)
    assert _J(0.44, "2pi") == pytest.approx(1.4502, abs=5e-5)
    assert _J(0.339, "2pi") == pytest.approx(2 * np.pi * _J(0.339), rel=1e-12)


def test_campi_model_matching_optimum():
    best = optimize.minimize_scalar(_J, bounds=(0.1, 0.9), method="bounded", options={"xatol": 1e-6})
    assert best.x == pytest.approx(0.339, abs=5e-4)


def test_cost_equals_impulse_response_energy():
    """Parseval: 2π·mean|H|² on [0, π] is 2π·Σh²."""
    T = validate.closed_loop(P, FAM, [0.4])
    _, h = control.impulse_response(T - M, T=np.arange(400))
    assert _J(0.4, "2pi") == pytest.approx(2 * np.pi * np.sum(np.squeeze(h) ** 2), rel=1e-9)


def test_weighting_scales_the_cost():
    T = validate.closed_loop(P, FAM, [0.4])
    assert validate.model_matching_cost(T, M, control.tf([2.0], [1.0], 1.0)) == pytest.approx(4 * _J(0.4), rel=1e-12)


def test_closed_loop_has_exactly_the_closed_loop_poles():
    Ts = 0.004
    fam = controllers.px4_rate(Ts)
    T = validate.closed_loop(px4.thesis_pitch_plant(), fam, [0.09143, 0.2067, 0.0016])
    # characteristic polynomial degree: plant (8) + controller's z(z − 1) (2); no spurious factors
    assert len(np.asarray(T.den[0][0])) - 1 == 10
    assert validate.is_stable(T)
    assert float(T.dcgain()) == pytest.approx(1.0, abs=1e-9)  # the integral makes DC gain one


def test_closed_loop_miso_against_feedback_algebra():
    Ts = 0.01
    Pz = control.tf([0.1], [1, -0.9], Ts)
    fam = controllers.px4_rate(Ts, feedforward=True)
    theta = [0.3, 0.5, 0.8, 0.02]
    (Nr, Dc), (Ny, _) = fam.paths(theta)
    Cr, Cy = control.tf(Nr, Dc, Ts), control.tf(Ny, Dc, Ts)
    T_ref = Pz * Cr / (1 + Pz * Cy)
    T = validate.closed_loop(Pz, fam, theta)
    w = np.linspace(1.0, np.pi / Ts - 1.0, 50)  # the un-cancelled TF quotient loses digits near z = 1
    np.testing.assert_allclose(T(np.exp(1j * w * Ts)), T_ref(np.exp(1j * w * Ts)), rtol=1e-7)


def test_step_metrics_first_order():
    # y_k = 1 − 0.5^k: rise 10 → 90 % takes from k=1 (0.5) ... fine enough: compare to control.step_info
    T = control.tf([0.5], [1, -0.5], 0.01)
    m = validate.step_metrics(T, 1.0)
    assert m.overshoot == 0.0 and m.steady_state_error == pytest.approx(0.0, abs=1e-12)
    assert m.rise_time == pytest.approx(0.03, abs=0.011)
    assert m.settling_time <= 0.07


def test_step_metrics_second_order_overshoot():
    zeta = 0.33
    M2 = reference.second_order(56.0, zeta, 0.0005)
    m = validate.step_metrics(M2, 0.5)
    assert m.overshoot == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=0.01)


def test_step_metrics_unstable():
    m = validate.step_metrics(control.tf([1], [1, -1.5], 0.01), 1.0)
    assert np.isinf(m.rise_time) and np.isnan(m.steady_state_error)


def test_is_stable():
    assert validate.is_stable(control.tf([1], [1, -0.99], 1.0))
    assert not validate.is_stable(control.tf([1], [1, -1.0], 1.0))
    assert validate.is_stable(control.tf([1], [1, 2.0]))  # continuous time, pole at −2


def test_cost_needs_matching_sample_times():
    with pytest.raises(TuningInputError, match="share one explicit sample time"):
        validate.model_matching_cost(control.tf([1], [1, 0], 0.1), control.tf([1], [1, 0], 0.2))


def test_loop_figures_of_the_flown_and_a_slower_rate_loop_on_plant_65():
    """The simulator's C_d (0.06, 0.08, 0.0015) crosses over at 42 rad/s with 34° margin on plant (6.5);
    the autotuner-style log's certified design (0.0077, 0.085, 0.00042) at 10.7 rad/s — what "keep
    current" compares. A destabilising loop is reported unstable."""
    P = px4.thesis_pitch_plant(0.004)
    fam = controllers.px4_rate(0.004, d_filter=30.0)
    flown = validate.loop_figures(P, fam, [0.06, 0.08, 0.0015])
    assert flown.crossover == pytest.approx(42.0, abs=0.5) and flown.phase_margin == pytest.approx(33.8, abs=0.5)
    assert flown.stable
    slow = validate.loop_figures(P, fam, [0.00765, 0.0855, 0.000416])
    assert slow.crossover == pytest.approx(10.7, abs=0.3) and slow.phase_margin > 60 and slow.stable
    assert not validate.loop_figures(P, fam, [0.2, 0.3, 0.004]).stable
