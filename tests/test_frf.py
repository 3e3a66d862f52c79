"""Sweep identification: the excitation's cross-spectral ratio, fitted in the frequency domain, in closed loop."""

import control
import numpy as np
import pytest
from conftest import sweep_experiment

from tuning import frf, px4
from tuning.exceptions import NotIdentifiableError

TS = 0.004


def test_exact_response_gives_the_exact_model():
    """The ideal case: the true frequency response of plant (6.5) is fitted back to its coefficients and delay."""
    G = px4.thesis_pitch_plant(TS)
    w = np.linspace(1.0, 250.0, 400)
    g = frf.FrequencyResponse(w, G(np.exp(1j * w * TS)), np.ones(w.size), TS)
    m = frf.fit_frequency_response(g, 3, 3)
    assert m.nk == 6
    np.testing.assert_allclose(np.trim_zeros(m.num[0][0], "b"), [0.2858, -0.2068, -0.0781], atol=1e-8)
    np.testing.assert_allclose(m.den[0][0][:4], [1.0, -2.82, 2.643, -0.8228], atol=1e-8)


@pytest.mark.parametrize("where", ["input", "reference"])
def test_closed_loop_sweep_recovers_the_plant_for_every_seed(where):
    """Noisy closed-loop data (gyro noise fed back, torque disturbance), 10 seeds: the delay exactly, the
    response within 2 % from 30 rad/s up and 12 % around plant (6.5)'s lightly damped mode (8.5 rad/s),
    a stable model."""
    w = np.array([3.0, 10.0, 30.0, 60.0, 120.0, 200.0])
    for seed in range(10):
        G, chirp, exp = sweep_experiment(seed, where)
        m = frf.sweep_model(chirp, exp.u, exp.y_inner, TS)
        error = np.abs(m(np.exp(1j * w * TS)) - G(np.exp(1j * w * TS))) / np.abs(G(np.exp(1j * w * TS)))
        assert m.nk == 6, seed
        assert np.max(error[:2]) < 0.12 and np.max(error[2:]) < 0.02, (seed, error)
        assert np.max(np.abs(control.poles(m))) < 1.0


def test_no_excited_band_is_refused():
    with pytest.raises(NotIdentifiableError, match="a sweep model needs 8"):
        frf.closed_loop_frequency_response(np.zeros(4000), np.ones(4000), np.ones(4000), TS)
