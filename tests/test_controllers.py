"""Controller families: basis functions, paths over a common denominator, names, errors."""

import control
import numpy as np
import pytest

from tuning import controllers
from tuning.exceptions import TuningInputError

TS = 0.004


def _eval(poly, z):
    return np.polyval(poly[0], z) / np.polyval(poly[1], z)


def test_pid_matches_its_formula():
    fam = controllers.pid(TS)
    kp, ki, kd = 0.05, 0.19, 0.0012
    (nr, den), (ny, _) = fam.paths([kp, ki, kd])
    z = np.exp(1j * 0.7)
    want = kp + ki * TS / (z - 1) + kd * (z - 1) / (z * TS)
    assert _eval((nr, den), z) == pytest.approx(want, rel=1e-12)
    assert fam.is_siso and np.allclose(nr, ny)


def test_pid_numerator_is_the_unfalsification_rho():
    """N̄(z) = z²(kp·Ts + kd) + z(ki·Ts² − 2kd − kp·Ts) + kd over D* = Ts·z(z − 1) (thesis 6.1.3, corrected)."""
    kp, ki, kd = 0.0628, 0.3303, 0.0017
    (nr, den), _ = controllers.pid(TS).paths([kp, ki, kd])
    rho = np.array([kp * TS + kd, ki * TS**2 - 2 * kd - kp * TS, kd])
    np.testing.assert_allclose(nr * TS / den[0], rho, rtol=1e-12)
    np.testing.assert_allclose(den / den[0], [1, -1, 0], atol=1e-15)


def test_px4_rate_paths():
    fam = controllers.px4_rate(TS, feedforward=True)
    kff, kp, ki, kd = 0.02, 0.09, 0.2, 0.0016
    cr, cy = fam.paths([kff, kp, ki, kd])
    z = np.exp(1j * 1.3)
    assert _eval(cr, z) == pytest.approx(kff + kp + ki * TS / (z - 1), rel=1e-12)
    assert _eval(cy, z) == pytest.approx(kp + ki * TS / (z - 1) + kd * (z - 1) / (z * TS), rel=1e-12)
    assert not fam.is_siso


def test_px4_d_filter_is_pythons_butterworth_and_enters_only_the_y_path():
    fam = controllers.px4_rate(0.0025, d_filter=30.0)
    D = controllers.d_term_filter(30.0, 0.0025)
    z = np.exp(1j * 2 * np.pi * 30.0 * 0.0025)
    assert abs(D(z)) == pytest.approx(2**-0.5, rel=1e-9)  # −3 dB at the cutoff
    cr, cy = fam.paths([0.1, 0.2, 0.003])
    want_y = 0.1 + 0.2 * 0.0025 / (z - 1) + 0.003 * D(z) * (z - 1) / (z * 0.0025)
    assert _eval(cy, z) == pytest.approx(want_y, rel=1e-10)
    assert _eval(cr, z) == pytest.approx(0.1 + 0.2 * 0.0025 / (z - 1), rel=1e-12)


def test_px4_d_filter_as_transfer_function():
    D = controllers.d_term_filter(20.0, TS)
    a = controllers.px4_rate(TS, d_filter=D).paths([0.1, 0.2, 0.003])
    b = controllers.px4_rate(TS, d_filter=20.0).paths([0.1, 0.2, 0.003])
    np.testing.assert_allclose(a[1][0], b[1][0])


def test_controller_objects():
    siso = controllers.pid(TS).controller([0.1, 0.2, 0.003])
    assert (siso.ninputs, siso.dt) == (1, TS)
    miso = controllers.px4_rate(TS).controller([0.1, 0.2, 0.003])
    assert (miso.noutputs, miso.ninputs) == (1, 2)
    z = np.exp(1j * 0.3)
    # the y column carries the minus sign of u = C_r r − C_y y
    assert miso(z)[0, 1] == pytest.approx(-(0.1 + 0.2 * TS / (z - 1) + 0.003 * (z - 1) / (z * TS)), rel=1e-12)


def test_proportional_takes_the_sample_time_of_its_use():
    fam = controllers.proportional()
    assert fam.Ts is None and fam.controller([2.0], Ts=0.01).dt == 0.01


def test_linear_family_and_gains_round_trip():
    fam = controllers.linear([control.tf([1, 0], [1, -1], 1.0), control.tf([1], [1, -1], 1.0)])
    assert fam.gains([0.8, -0.72]) == {"theta0": 0.8, "theta1": -0.72}
    np.testing.assert_array_equal(fam.theta({"theta0": 0.8, "theta1": -0.72}), [0.8, -0.72])
    (nr, den), _ = fam.paths([0.8, -0.72])
    np.testing.assert_allclose(den, [1, -1])  # one shared denominator, not (z − 1)²
    np.testing.assert_allclose(nr, [0.8, -0.72])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: controllers.pid(TS, "pix"), "terms must be letters from 'pid'"),
        (lambda: controllers.pid(-1.0), "Ts must be a positive"),
        (lambda: controllers.linear([]), "at least one basis"),
        (
            lambda: controllers.linear([control.tf([1], [1, 0], 0.1), control.tf([1], [1, 0], 0.2)]),
            "different sample times",
        ),
        (lambda: controllers.d_term_filter(200.0, TS), r"must lie in \(0, 125\) Hz"),
        (lambda: controllers.px4_rate(TS, d_filter=controllers.d_term_filter(20.0, 0.001)), "d_filter has dt"),
        (lambda: controllers.pid(TS).gains([1.0, 2.0]), "theta has 2 entries"),
        (lambda: controllers.pid(TS).theta({"kp": 1.0}), r"gains lack \['ki', 'kd'\]"),
        (lambda: controllers.pid(TS).controller([1, 1, 1], Ts=0.01), "built for Ts=0.004"),
    ],
)
def test_errors(call, message):
    with pytest.raises(TuningInputError, match=message):
        call()


def test_px4_yaw_output_filter_is_the_whole_law_low_passed_once():
    """MC_YAW_TQ_CUTOFF: the family's output on (r, y) equals the unfiltered law's, then PX4's first-order filter."""
    from scipy import signal

    Ts, theta = 0.004, [0.2, 0.1, 0.002]
    rng = np.random.default_rng(3)
    r, y = rng.standard_normal(600), rng.standard_normal(600)

    def output(fam):
        (nr, dr), (ny, dy) = fam.paths(theta)
        return signal.lfilter(nr, dr, r) - signal.lfilter(ny, dy, y)

    filtered = controllers.px4_rate(Ts, d_filter=30.0, output_filter=2.0)
    F = controllers.first_order_lowpass(2.0, Ts)
    expected = signal.lfilter(F.num[0][0], F.den[0][0], output(controllers.px4_rate(Ts, d_filter=30.0)))
    assert np.allclose(output(filtered), expected, atol=1e-12)
    # one denominator for every term: the filter's pole appears once, not once per term
    den = filtered.paths(theta)[1][1]
    alpha = Ts / (Ts + 1 / (2 * np.pi * 2.0))
    assert sum(np.isclose(np.roots(den), 1 - alpha, atol=1e-9)) == 1
