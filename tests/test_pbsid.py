"""PBSID (identify.pbsid): closed-loop consistency where ARX is biased, MIMO, delay, order choice, errors."""

import numpy as np
import pytest
from conftest import prbs
from scipy import signal

from tuning import controllers, identify, px4, simulation
from tuning.exceptions import NotIdentifiableError, TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant()
TRUE_POLES = np.sort_complex(np.roots([1, -2.82, 2.643, -0.8228]))
MANUAL = (controllers.px4_rate(TS), [0.06, 0.1, 0.001])  # thesis table 6.6, manual tuning


def _closed_loop_data(seed, noise=0.02):
    rng = np.random.default_rng(seed)
    n = 15000
    exp = simulation.closed_loop_experiment(
        PLANT, MANUAL, prbs(n, 5, 0.05, seed), noise_inner=noise * rng.standard_normal(n)
    )
    return exp.u, exp.y_inner


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_delayed_siso_poles_where_arx_is_biased(seed):
    """Plant (6.5) under the manual PX4 gains, white measurement noise fed back by C_d."""
    u, y = _closed_loop_data(seed)
    m = identify.pbsid(u, y, 3, past=40, delay=5, Ts=TS)
    pbsid_poles = np.sort_complex(np.linalg.eigvals(m.A))
    assert np.max(np.abs(pbsid_poles - TRUE_POLES)) < 2e-3
    arx = identify.arx(u, y, 3, 3, 6)
    arx_poles = np.sort_complex(np.roots(np.asarray(arx.den[0][0])[:4]))
    assert np.max(np.abs(arx_poles - TRUE_POLES)) > 0.05


def test_model_objects_carry_the_delay():
    u, y = _closed_loop_data(0)
    m = identify.pbsid(u, y, 3, past=40, delay=5, Ts=TS)
    tf = m.tf()
    assert tf.dt == TS and m.order == 3 and m.delay == 5
    z = np.exp(1j * np.linspace(10.0, 200.0, 20) * TS)  # the band the loop is tuned in
    np.testing.assert_allclose(tf(z), PLANT(z), rtol=0.03)
    sim = m.simulate(u)[:, 0]
    assert sim[:5].tolist() == [0.0] * 5  # nothing comes out before the delay
    fit = 1 - np.linalg.norm(y - sim) / np.linalg.norm(y - y.mean())
    assert fit > 0.9


def test_order_from_the_singular_values():
    u, y = _closed_loop_data(0, noise=0.005)
    m = identify.pbsid(u, y, None, past=40, delay=5)
    assert m.order == 3
    assert identify.choose_order(m.singular_values) == 3


def test_mimo_closed_loop():
    """Two inputs, two outputs, three states, static output feedback on noisy measurements."""
    A = np.array([[0.9, 0.2, 0.0], [-0.2, 0.9, 0.0], [0.0, 0.0, 0.7]])
    B = np.array([[1.0, 0.0], [0.0, 0.5], [0.5, 1.0]])
    C = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    F = np.array([[0.2, 0.0], [0.0, 0.3]])
    rng = np.random.default_rng(3)
    n = 8000
    r, e = rng.standard_normal((n, 2)), 0.1 * rng.standard_normal((n, 2))
    x, u, y = np.zeros(3), np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        y[k] = C @ x + e[k]
        u[k] = r[k] - F @ y[k]
        x = A @ x + B @ u[k]
    m = identify.pbsid(u, y, 3, past=20)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(m.A)), np.sort_complex(np.linalg.eigvals(A)), atol=0.01
    )
    assert m.B.shape == (3, 2) and m.C.shape == (2, 3) and m.K.shape == (3, 2)
    # the same Markov parameters C·A^k·B, whatever the state basis
    for k in range(3):
        np.testing.assert_allclose(
            m.C @ np.linalg.matrix_power(m.A, k) @ m.B, C @ np.linalg.matrix_power(A, k) @ B, atol=0.03
        )


def test_open_loop_with_feedthrough():
    rng = np.random.default_rng(4)
    u = rng.standard_normal(5000)
    y = signal.lfilter([0.5, 0.3], [1, -0.6], u) + 0.01 * rng.standard_normal(5000)
    m = identify.pbsid(u, y, 1, past=15, feedthrough=True)
    assert m.D[0, 0] == pytest.approx(0.5, abs=0.01)
    assert np.linalg.eigvals(m.A)[0] == pytest.approx(0.6, abs=0.01)


class TestErrors:
    def test_lengths(self):
        with pytest.raises(TuningInputError, match="'u' has 100, 'y' has 99"):
            identify.pbsid(np.ones(100), np.ones(99), 1, past=5)

    def test_nan(self):
        y = np.ones(1000)
        y[3] = np.inf
        with pytest.raises(TuningInputError, match=r"'y' has 1 NaN/inf values \(first at sample 3\)"):
            identify.pbsid(np.ones(1000), y, 1, past=5)

    def test_too_little_data(self):
        with pytest.raises(TuningInputError, match="too little data for the windows"):
            identify.pbsid(np.ones(300), np.ones(300), 3, past=40)

    def test_order_too_large(self):
        with pytest.raises(TuningInputError, match="exceeds future"):
            identify.pbsid(np.ones(3000), np.ones(3000), 10, past=5)

    def test_constant_input_is_refused_naming_its_lags(self):
        y = signal.lfilter([0, 0.5], [1, -0.8], prbs(4000, 3, 1.0, 0))
        with pytest.raises(NotIdentifiableError, match=r"\(the input's own lags\) rank-deficient: u0\[k-10\]"):
            identify.pbsid(np.ones(4000), y, 1, past=10)


def test_noise_free_data_identify_with_a_warning():
    """y is exactly a function of its past: the output lags are collinear, truncated and said."""
    u = prbs(4000, 3, 1.0, 0)
    y = signal.lfilter([0, 0.5], [1, -0.8], u)
    m = identify.pbsid(u, y, 1, past=10)
    np.testing.assert_allclose(np.linalg.eigvals(m.A), [0.8], rtol=1e-8)
    np.testing.assert_allclose(m.simulate(u)[:, 0], y, atol=1e-8)
    assert len(m.warnings) == 1 and "collinear regressors" in m.warnings[0]


def test_an_output_integrating_another_does_not_break_the_joint_model():
    """An estimator's angle is the sum of the measured rate: its lags are collinear with the rate's."""
    rng = np.random.default_rng(3)
    u = prbs(6000, 3, 1.0, 1)
    rate = signal.lfilter([0, 0.5], [1, -0.8], u) + 0.05 * rng.standard_normal(6000)
    angle = 0.01 * np.cumsum(rate)
    m = identify.pbsid(u, np.column_stack([rate, angle]), 2, past=20)
    assert m.warnings and "collinear" in m.warnings[0]
    assert np.sort(np.abs(np.linalg.eigvals(m.A)))[-1] == pytest.approx(1.0, abs=0.01)
    assert np.abs(np.linalg.eigvals(m.A)).min() == pytest.approx(0.8, abs=0.03)

    def test_channels_along_the_wrong_axis(self):
        with pytest.raises(TuningInputError, match="samples along the first axis"):
            identify.pbsid(np.ones((2, 1000)), np.ones(1000), 1, past=5)
