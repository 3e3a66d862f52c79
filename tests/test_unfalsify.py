"""Controller unfalsification: ρ ↔ PID, Q by the thesis's rule, δ = 0 stabilising, the δ-halving search."""

import itertools

import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import controllers, px4, reference, unfalsify, validate, vrft
from tuning.exceptions import FalsifiedError

TS = 0.004
PLANT = px4.thesis_pitch_plant()
PID = controllers.pid(TS)


@pytest.fixture(scope="module")
def data():
    u = prbs(15000, 5, 0.05, 0)
    return u, simulate(PLANT, u) + 0.005 * np.random.default_rng(1).standard_normal(u.size)


def _reference(wn):
    return reference.second_order(wn, 0.6, TS, delay=5, zero=100.0)  # thesis table 6.2, SISO PID inner


@pytest.mark.parametrize("gains", [(0.0628, 0.3303, 0.0017), (0.02936, 0.1763, 0.0010), (1.0, -2.0, 0.5)])
def test_rho_round_trip(gains):
    rho = unfalsify.rho_from_pid(*gains, TS)
    assert unfalsify.pid_from_rho(rho, TS) == pytest.approx(gains, rel=1e-9)  # ki comes back through Ts²
    # ρ are N̄'s coefficients over D* = Ts·z·(z − 1): the PID itself
    (num, den), _ = PID.paths(gains)
    np.testing.assert_allclose(num / den[0] * TS, rho, rtol=1e-12, atol=1e-18)


def test_q_follows_the_rule(data):
    u, y = data
    Q = unfalsify.build_q(u, y, _reference(56.0))
    assert float(Q.dcgain()) == pytest.approx(1.0 / float(PLANT.dcgain()), rel=0.02)  # Q(1) = 1/P̂(1)
    assert validate.is_stable(Q)
    z = np.exp(1j * np.array([5.0, 30.0]) * TS)
    np.testing.assert_allclose(np.abs(Q(z) * PLANT(z)), np.abs(_reference(56.0)(z)), rtol=0.05)  # Q·P ≈ M


def test_delta_zero_is_stabilising(data):
    u, y = data
    M = _reference(80.0)
    res = unfalsify.tune(u, y, M, unfalsify.build_q(u, y, M))
    delta0, gains0, norm0 = res.trace[0]
    assert delta0 == 0.0 and norm0 < 0.95
    assert validate.is_stable(validate.closed_loop(PLANT, PID, gains0))


def test_delta_halving_brings_the_norm_below_the_threshold(data):
    """ω_n = 90 rad/s with Q built for it: δ = 1 fails; halving δ lowers the norm until it passes."""
    u, y = data
    M = _reference(90.0)
    res = unfalsify.tune(u, y, M, unfalsify.build_q(u, y, M))
    norms = [n for d, _, n in res.trace[1:]]
    assert norms[0] >= 0.95 and norms[-1] < 0.95 and len(norms) > 4
    assert all(b <= a + 1e-3 for a, b in itertools.pairwise(norms))  # it falls as δ decreases
    assert res.delta < 1.0 and res.norm == norms[-1]
    assert res.certificate.passed and res.status == "comparison only"  # D on the error: PX4 cannot fly it
    assert validate.is_stable(validate.closed_loop(PLANT, PID, res.theta))


@pytest.mark.slow
def test_thesis_demonstration_where_vrft_destabilises(data):
    """Thesis figures 6.9–6.11 on model (6.5), output noise σ = 0.005 rad/s, VRFT with the OE(5,5) instrument.

    VRFT's first destabilising inner bandwidth (5 rad/s steps) lies near 100 rad/s — not the
    65 rad/s of the real aircraft. There, and far beyond it, the unfalsified controller (Q built
    once for the achievable 56 rad/s model, as the thesis kept its Q) is stable, and at 130 rad/s
    the estimated norm falls below 0.95 only as δ is halved.
    """
    u, y = data
    first_unstable = None
    for wn in range(60, 160, 5):
        theta = vrft.tune(
            u,
            y,
            _reference(float(wn)),
            PID,
            W=reference.butterworth(9, 500.0, TS),
            instrument=vrft.OE(5, 5),
            certify=False,
        ).theta
        if not validate.is_stable(validate.closed_loop(PLANT, PID, theta)):
            first_unstable = wn
            break
    assert first_unstable is not None and 90 <= first_unstable <= 105
    Q = unfalsify.build_q(u, y, _reference(56.0))
    for wn in (first_unstable, 130.0):
        res = unfalsify.tune(u, y, _reference(float(wn)), Q)
        assert res.certificate.passed
        assert validate.is_stable(validate.closed_loop(PLANT, PID, res.theta))
    norms = [n for _, _, n in res.trace[1:]]
    assert norms[0] > 0.95 > norms[-1] and res.delta < 1.0


def test_unachievable_model_fails_even_at_delta_zero(data):
    u, y = data
    M = _reference(120.0)
    with pytest.raises(FalsifiedError, match="even δ = 0"):
        unfalsify.tune(u, y, M, unfalsify.build_q(u, y, M))
