"""Reference models reproduce the thesis's printed coefficients; weighting filters behave."""

import numpy as np
import pytest

from tuning import reference
from tuning.exceptions import TuningInputError

TS = 0.004


def _printed(sys):
    num = np.asarray(sys.num[0][0], float)
    den = np.asarray(sys.den[0][0], float)
    return num, den[: len(den) - 5]  # strip z^5 of the 5-sample delay


@pytest.mark.parametrize(
    ("args", "num", "den"),
    [
        # (6.2): ω = 56, ξ = 0.33
        (dict(wn=56.0, zeta=0.33), [0.0238, 0.02265], [1, -1.816, 0.8626]),
        # (6.3): ω = 45, ξ = 0.52, pole at 45 rad/s
        (dict(wn=45.0, zeta=0.52, pole=45.0), [0.0008861, 0.003231, 0.0007374], [1, -2.635, 2.333, -0.6927]),
        # table 6.9 inner: ω = 1.3, ξ = 0.7, zero at 1.8 rad/s
        (dict(wn=1.3, zeta=0.7, zero=1.8), [0.003755, -0.003728], [1, -1.993, 0.9927]),
        # table 6.9 outer: ω = 1.1, ξ = 0.6
        (dict(wn=1.1, zeta=0.6), [9.663e-6, 9.646e-6], [1, -1.995, 0.9947]),
    ],
)
def test_thesis_models_to_printed_digits(args, num, den):
    M = reference.second_order(Ts=TS, delay=5, **args)
    got_num, got_den = _printed(M)
    assert M.dt == TS
    assert len(np.asarray(M.den[0][0])) - 1 == len(den) - 1 + 5
    for got, want in zip(got_num, num, strict=True):
        assert float(f"{got:.4g}") == pytest.approx(want, rel=1e-9)
    for got, want in zip(got_den, den, strict=True):
        assert float(f"{got:.4g}") == pytest.approx(want, rel=1e-9)


def test_unit_dc_gain_and_the_zero_outside_the_unit_circle():
    M = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)
    assert float(M.dcgain()) == pytest.approx(1.0, abs=1e-12)
    zeros = np.roots(np.asarray(M.num[0][0]))
    assert min(zeros.real) == pytest.approx(-3.4016, abs=1e-3)


def test_butterworth_cutoff_and_dc():
    W = reference.butterworth(9, 200.0, TS)
    assert abs(W(np.exp(1j * 200.0 * TS))) == pytest.approx(2**-0.5, rel=1e-9)
    assert float(W.dcgain()) == pytest.approx(1.0, rel=1e-12)
    assert len(np.asarray(W.den[0][0])) == 10


def test_pure_delay():
    D = reference.pure_delay(3, TS)
    assert np.asarray(D.den[0][0]).tolist() == [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: reference.second_order(-1.0, 0.5, TS), "wn must be a positive"),
        (lambda: reference.second_order(10.0, 0.0, TS), "zeta must be a positive"),
        (lambda: reference.second_order(10.0, 0.5, TS, delay=1.5), "whole number of samples"),
        (lambda: reference.second_order(10.0, 0.5, TS, pole=-3.0), "pole is a frequency"),
        (lambda: reference.second_order(10.0, 0.5, 0.0), "Ts must be a positive"),
        (lambda: reference.butterworth(9, 900.0, TS), r"must lie in \(0, 785.398"),
        (lambda: reference.butterworth(0, 100.0, TS), "order must be a whole number"),
    ],
)
def test_bad_arguments_are_named(call, message):
    with pytest.raises(TuningInputError, match=message):
        call()


def test_search_bandwidth_finds_a_certified_and_stable_limit():
    import numpy as np
    from conftest import prbs, simulate

    from tuning import certify, controllers, px4, validate, vrft

    plant, fam = px4.thesis_pitch_plant(), controllers.px4_rate(TS)
    u = prbs(15000, 5, 0.05, 0)
    y = simulate(plant, u) + 0.03 * np.random.default_rng(0).standard_normal(u.size)
    model = certify.plant_model(u, y, TS)  # identified once, reused by every step

    def tune(wn):
        M = reference.second_order(wn, 0.33, TS, delay=5)
        return vrft.tune(u, y, M, fam, instrument=vrft.OE(5, 5), plant_model=model)

    search = reference.search_bandwidth(tune, bounds=(20.0, 400.0))
    assert 20.0 < search.wn < 400.0
    assert search.result.certificate.passed
    assert validate.is_stable(validate.closed_loop(plant, fam, search.result.theta))
    tried = sorted(step.wn for step in search.trace)
    assert tried[0] == 20.0 and tried[-1] == 400.0
    above = [s for s in search.trace if s.wn > search.wn]
    assert above and not any(s.passed for s in above)
    assert min(s.wn for s in above) / search.wn <= 1.02


def test_search_bandwidth_bounds():
    with pytest.raises(TuningInputError, match="bounds must be"):
        reference.search_bandwidth(lambda wn: None, bounds=(50.0, 10.0))
