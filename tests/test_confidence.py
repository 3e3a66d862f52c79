"""Per-frequency confidence bounds of a gain estimated through an exogenous signal."""

import numpy as np
import pytest
from scipy import signal

from tuning import _lti, confidence


def _closed_loop_record(seed: int, n: int = 15000):
    """x drives u through a filter, noise enters u and out: out = 0.5·u + noise (a known Δ = 0.5)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    u = signal.lfilter([0.3], [1, -0.7], x) + 0.3 * rng.standard_normal(n)
    out = 0.5 * u + 0.4 * rng.standard_normal(n)
    return x, u, out


def test_the_gain_is_welchs_ratio_bin_for_bin():
    x, u, out = _closed_loop_record(0)
    est = confidence.gain_estimate(x - x.mean(), out, u - u.mean(), 0.004, 512)
    assert np.allclose(est.gain, _lti.spectral_gain(x, out, u, 0.004, 512), rtol=1e-10)
    assert est.averages == (15000 - 512) // 256 + 1


@pytest.mark.parametrize("nperseg", [512, 3750])
def test_the_bound_covers_the_true_gain_at_its_level(nperseg):
    """Over 40 seeds the 95 % radius holds |Δ̂ − Δ| at ≥ 95 % of the bins (7 and 57 averages alike),
    and is not vacuous: the 50 % radius holds it at well under all of them."""
    covered, covered_half, total = 0, 0, 0
    for seed in range(40):
        x, u, out = _closed_loop_record(seed)
        est = confidence.gain_estimate(x, out, u, 0.004, nperseg)
        inner = slice(1, -1)
        err = np.abs(est.gain[inner] - 0.5)
        covered += int(np.sum(err <= est.radius(0.05)[inner]))
        covered_half += int(np.sum(err <= est.radius(0.5)[inner]))
        total += err.size
    assert covered / total >= 0.95
    assert covered_half / total < 0.9


def test_bounds_and_errors():
    e = confidence.GainEstimate(np.array([1.0, 2.0]), np.array([0.2, 0.9]), np.array([0.1, 0.05]), 7)
    assert e.dof == 6.0
    assert np.all(e.lower(0.05) <= e.gain) and np.all(e.upper(0.05) >= e.gain)
    # F⁻¹(0.95; 2, 6) = 5.143; a bound below zero is clipped to it
    assert e.lower(0.05)[1] == pytest.approx(0.9 - 0.05 * np.sqrt(5.143), rel=1e-3) and e.lower(0.05)[0] == 0.0
    with pytest.raises(ValueError, match="alpha must be in"):
        e.radius(1.5)
    with pytest.raises(ValueError, match="fewer than two segments"):
        confidence.gain_estimate(np.ones(100), np.ones(100), np.ones(100), 0.01, 512)
    with pytest.raises(ValueError, match="one length"):
        confidence.gain_estimate(np.ones(100), np.ones(99), np.ones(100), 0.01, 16)
