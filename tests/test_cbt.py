"""CbT: exact recovery in the class (SISO and the PX4 structure), consistency under noise, the filter."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import cascade, cbt, controllers, px4, reference, validate, vrft
from tuning.exceptions import NonMinimumPhaseError, TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant()


@pytest.mark.parametrize(
    ("family", "theta"),
    [
        (controllers.pid(TS), [0.05146, 0.1935, 0.0012]),
        (controllers.px4_rate(TS), [0.09143, 0.2067, 0.0016]),
        (controllers.px4_rate(TS, feedforward=True, d_filter=30.0), [0.02, 0.09143, 0.2067, 0.0016]),
    ],
    ids=["siso-pid", "px4", "px4-ff-dfilter"],
)
def test_ideal_controller_in_the_class_is_recovered_exactly(family, theta):
    M = validate.closed_loop(PLANT, family, theta)
    u = prbs(15000, 5, 0.05, 0)
    res = cbt.tune(u, simulate(PLANT, u), M, family, certify=False)
    np.testing.assert_allclose(res.theta, theta, rtol=1e-7)
    assert res.cost < 1e-20 and res.method == f"CbT, l={cbt.impulse_length(M)}"


def test_consistent_under_noise_where_least_squares_vrft_is_not():
    """SISO PID in the class, output noise 5 % of y's std, three seeds, no instrument anywhere."""
    family, theta = controllers.pid(TS), np.array([0.05146, 0.1935, 0.0012])
    M = validate.closed_loop(PLANT, family, theta)
    u = prbs(15000, 5, 0.05, 0)
    y0 = simulate(PLANT, u)
    for seed in range(3):
        y = y0 + 0.05 * np.std(y0) * np.random.default_rng(seed).standard_normal(u.size)
        c = cbt.tune(u, y, M, family, certify=False).theta
        v = vrft.tune(u, y, M, family, certify=False).theta
        assert abs(c[0] / theta[0] - 1) < 0.02 and abs(c[2] / theta[2] - 1) < 0.05 and abs(c[1] / theta[1] - 1) < 0.2
        assert abs(v[0] / theta[0] - 1) > 0.2  # least squares loses a fifth of kp


def test_dividing_by_the_spectrum_weakens_the_instrument_under_noise():
    """Coloured excitation (PRBS held 5): the thesis's spectral factor stays close, the spectrum does not."""
    family, theta = controllers.pid(TS), np.array([0.05146, 0.1935, 0.0012])
    M = validate.closed_loop(PLANT, family, theta)
    u = prbs(15000, 5, 0.05, 0)
    y0 = simulate(PLANT, u)
    y = y0 + 0.05 * np.std(y0) * np.random.default_rng(0).standard_normal(u.size)
    factor = cbt.tune(u, y, M, family, certify=False).theta
    spectrum = cbt.tune(u, y, M, family, divide_by="spectrum", certify=False).theta
    assert abs(factor[1] / theta[1] - 1) < 0.2
    assert abs(spectrum[1] / theta[1] - 1) > 1.0


def test_dividing_by_the_spectrum_matches_j_mr_better_noise_free():
    """M not in the class, PRBS held 10 samples: the cost on the true plant orders the two filters."""
    family = controllers.px4_rate(TS)
    M = reference.second_order(56.0, 0.33, TS, delay=5)
    u = prbs(15000, 10, 0.05, 0)
    y = simulate(PLANT, u)

    def J(theta):
        return validate.model_matching_cost(validate.closed_loop(PLANT, family, theta), M)

    spectrum = cbt.tune(u, y, M, family, divide_by="spectrum", certify=False).theta
    factor = cbt.tune(u, y, M, family, certify=False).theta
    assert J(spectrum) < J(factor)


def test_cascade_cbt_algorithm_7():
    inner, outer = controllers.px4_rate(TS), controllers.proportional()
    Mi, Mo = validate.cascade_closed_loop(PLANT, px4.integrator(TS), inner, [0.09143, 0.2067, 0.0016], outer, [12.11])
    u = prbs(15000, 5, 0.05, 3)
    yi = simulate(PLANT, u)
    yo = simulate(px4.integrator(TS), yi)
    res = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer, method="cbt", certify=False)
    np.testing.assert_allclose(res.inner.theta, [0.09143, 0.2067, 0.0016], rtol=1e-7)
    np.testing.assert_allclose(res.outer.theta, [12.11], rtol=1e-7)
    assert res.inner.method.startswith("CbT")


def test_cascade_cbt_checks_the_minimum_phase_inner_controller():
    fam = controllers.px4_rate(TS, feedforward=True)
    theta = [-0.1, 0.09143, 0.2067, 0.0016]
    Mi, Mo = validate.cascade_closed_loop(PLANT, px4.integrator(TS), fam, theta, controllers.proportional(), [5.0])
    u = prbs(15000, 5, 0.05, 1)
    yi = simulate(PLANT, u)
    with pytest.raises(NonMinimumPhaseError, match="Relax M_i"):
        cascade.tune(
            u,
            yi,
            simulate(px4.integrator(TS), yi),
            Mi,
            Mo,
            inner=fam,
            outer=controllers.proportional(),
            method="cbt",
            certify=False,
        )


def test_errors():
    M = reference.second_order(56.0, 0.33, TS, delay=5)
    with pytest.raises(TuningInputError, match="too few samples for l"):
        cbt.tune(np.ones(200), np.ones(200), M, controllers.pid(TS))
    u = prbs(3000, 5, 0.05, 0)
    with pytest.raises(TuningInputError, match="divide_by must be"):
        cbt.tune(u, simulate(PLANT, u), M, controllers.pid(TS), divide_by="both")
    with pytest.raises(TuningInputError, match="CbT needs no instrument"):
        cascade.tune(
            u,
            u,
            u,
            M,
            M,
            inner=controllers.pid(TS),
            outer=controllers.proportional(),
            method="cbt",
            instrument=vrft.ARX(5, 5),
        )
    assert cbt.impulse_length(control.tf([1.0], [1.0, 0.0], TS)) == 2
