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
    assert (m.na, m.nb, m.nk, m.dt) == (3, 3, 6, 0.004)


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
