"""Sweep identification: the excitation's cross-spectral ratio, fitted in the frequency domain, in closed loop."""

import control
import numpy as np
import pytest

from tuning import ardupilot, controllers, frf, px4, simulation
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


def _sweep_experiment(seed: int, where: str):
    G = px4.thesis_pitch_plant(TS)
    params = {"ATC_RAT_PIT_P": 0.05, "ATC_RAT_PIT_I": 0.1, "ATC_RAT_PIT_D": 0.001}
    flown = (ardupilot.rate_family("pitch", params, TS), [0.05, 0.1, 0.001])
    t = np.arange(17500) * TS
    amplitude = 0.05 if where == "input" else 0.5
    chirp, _ = ardupilot.systemid_waveform(t, amplitude, 0.2, 40.0, 5.0, 70.0, 2.0)
    rng = np.random.default_rng(seed)
    exp = simulation.closed_loop_experiment(
        G, flown, chirp, where=where, outer_plant=px4.integrator(TS) * G, outer=(controllers.proportional(), [4.5]),
        outer_input="u", noise_inner=0.003 * rng.standard_normal(t.size),
        input_disturbance=0.005 * rng.standard_normal(t.size),
    )  # fmt: skip
    return G, chirp, exp


@pytest.mark.parametrize("where", ["input", "reference"])
def test_closed_loop_sweep_recovers_the_plant_for_every_seed(where):
    """Noisy closed-loop data (gyro noise fed back, torque disturbance), 10 seeds: the delay exactly, the
    response within 2 % from 30 rad/s up and 12 % around plant (6.5)'s lightly damped mode (8.5 rad/s),
    a stable model."""
    w = np.array([3.0, 10.0, 30.0, 60.0, 120.0, 200.0])
    for seed in range(10):
        G, chirp, exp = _sweep_experiment(seed, where)
        m = frf.sweep_model(chirp, exp.u, exp.y_inner, TS)
        error = np.abs(m(np.exp(1j * w * TS)) - G(np.exp(1j * w * TS))) / np.abs(G(np.exp(1j * w * TS)))
        assert m.nk == 6, seed
        assert np.max(error[:2]) < 0.12 and np.max(error[2:]) < 0.02, (seed, error)
        assert np.max(np.abs(control.poles(m))) < 1.0


def test_no_excited_band_is_refused():
    with pytest.raises(NotIdentifiableError, match="a sweep model needs 8"):
        frf.closed_loop_frequency_response(np.zeros(4000), np.ones(4000), np.ones(4000), TS)
