"""ARX identification: exact recovery, fit figures, delay estimation, errors."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import identify, px4
from tuning.exceptions import NotIdentifiableError, TuningInputError


def test_arx_recovers_the_thesis_plant_exactly():
    P = px4.thesis_pitch_plant()
    u = prbs(5000, 3, 0.05, 0)
    y = simulate(P, u)
    m = identify.arx(u, y, 3, 3, 6, Ts=0.004)
    np.testing.assert_allclose(np.asarray(m.den[0][0])[:4], [1, -2.82, 2.643, -0.8228], atol=1e-9)
    np.testing.assert_allclose(np.trim_zeros(np.asarray(m.num[0][0])), [0.2858, -0.2068, -0.0781], atol=1e-9)
    assert m.fit.fit_percent == pytest.approx(100.0, abs=1e-6)
    assert m.fit.one_step_rmse < 1e-10
    assert (m.structure, m.nk, m.dt) == ("ARX(3,3,6)", 6, 0.004)


def test_fit_figures_under_noise():
    rng = np.random.default_rng(1)
    u = rng.standard_normal(4000)
    y0 = simulate(control.tf([0.5], [1, -0.8], 1.0), u)
    e = 0.1 * rng.standard_normal(u.size)
    m = identify.arx(u, y0 + e, 1, 1, 1)
    assert m.fit.one_step_rmse == pytest.approx(0.1 * np.sqrt(1 + 0.8**2), rel=0.1)  # ARX sees (1 − 0.8q⁻¹)e
    assert 0.0 < m.fit.nrmse < 0.3
    assert m.fit.fit_percent == pytest.approx(100 * (1 - m.fit.nrmse))


def test_estimate_delay_on_the_thesis_plant():
    P = px4.thesis_pitch_plant()
    u = prbs(5000, 3, 0.05, 2)
    y = simulate(P, u) + 1e-3 * np.random.default_rng(2).standard_normal(5000)
    assert identify.estimate_delay(u, y, 5, 5) == 6


def test_errors():
    with pytest.raises(TuningInputError, match="nb must be a whole number >= 1"):
        identify.arx(np.ones(100), np.ones(100), 1, 0, 1)
    with pytest.raises(TuningInputError, match="needs at least"):
        identify.arx(np.ones(30), np.ones(30), 5, 5, 1)
    with pytest.raises(NotIdentifiableError, match="rank-deficient"):
        identify.arx(np.zeros(500), np.arange(500.0), 1, 1, 1)


def test_oe_is_consistent_where_arx_is_biased():
    """White output noise: ARX(3,3,6) misplaces the plant's poles, Steiglitz–McBride does not."""
    P = px4.thesis_pitch_plant()
    u = prbs(15000, 5, 0.05, 4)
    y0 = simulate(P, u)
    y = y0 + 0.1 * np.std(y0) * np.random.default_rng(4).standard_normal(u.size)
    true_poles = np.sort_complex(np.roots([1, -2.82, 2.643, -0.8228]))
    arx_poles = np.sort_complex(np.roots(np.asarray(identify.arx(u, y, 3, 3, 6).den[0][0])[:4]))
    m = identify.oe(u, y, 3, 3, 6, Ts=0.004)
    oe_poles = np.sort_complex(np.roots(np.asarray(m.den[0][0])[:4]))
    assert np.max(np.abs(arx_poles - true_poles)) > 0.05
    assert np.max(np.abs(oe_poles - true_poles)) < 0.01
    assert m.structure == "OE(3,3,6)" and m.fit.fit_percent > 85.0


def test_oe_with_a_known_integrator():
    P = px4.thesis_pitch_plant()
    u = prbs(15000, 5, 0.05, 5)
    angle = simulate(px4.integrator(0.004), simulate(P, u))
    rng = np.random.default_rng(5)
    m = identify.oe(u, angle + 1e-3 * rng.standard_normal(u.size), 3, 3, 7, Ts=0.004, integrators=1)
    assert m.structure == "OE(3,3,7)+1 integrator"
    assert np.min(np.abs(np.roots(np.asarray(m.den[0][0])) - 1.0)) < 1e-9  # the integrator is put back
    assert m.fit.nrmse < 0.01


def test_oe_rejects_bad_integrators():
    with pytest.raises(TuningInputError, match="integrators must be a whole number"):
        identify.oe(np.ones(500), np.ones(500), 1, 1, 1, integrators=-1)
