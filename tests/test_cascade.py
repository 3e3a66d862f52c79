"""Cascade VRFT (thesis Algorithm 2): exact recovery, r̄_i, instruments and the minimum-phase check."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import cascade, controllers, px4, reference, validate, vrft
from tuning.exceptions import NonMinimumPhaseError, TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant()
INTEGRATOR = px4.integrator(TS)


def _experiment(n=15000, seed=3):
    u = prbs(n, 5, 0.05, seed)
    yi = simulate(PLANT, u)
    return u, yi, simulate(INTEGRATOR, yi)


@pytest.mark.parametrize(
    ("inner", "theta_inner"),
    [
        (controllers.px4_rate(TS), [0.09143, 0.2067, 0.0016]),
        (controllers.px4_rate(TS, feedforward=True, d_filter=30.0), [0.01, 0.09143, 0.2067, 0.0016]),
        (controllers.pid(TS), [0.05146, 0.1935, 0.0012]),
    ],
    ids=["px4", "px4-ff-dfilter", "siso-pid"],
)
def test_two_loop_cascade_recovers_both_loops_exactly(inner, theta_inner):
    outer, theta_outer = controllers.proportional(), [12.11]
    Mi, Mo = validate.cascade_closed_loop(PLANT, INTEGRATOR, inner, theta_inner, outer, theta_outer)
    assert validate.is_stable(Mi) and validate.is_stable(Mo)
    u, yi, yo = _experiment()
    res = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer)
    np.testing.assert_allclose(res.inner.theta, theta_inner, rtol=1e-7)
    np.testing.assert_allclose(res.outer.theta, theta_outer, rtol=1e-7)
    assert res.inner_reference.shape == u.shape


def test_inner_reference_is_the_setpoint_that_produced_the_data():
    """Run the MISO loop in closed loop from a setpoint r; r̄_i rebuilt from (u, y) equals r."""
    fam = controllers.px4_rate(TS, feedforward=True, d_filter=30.0)
    theta = [0.02, 0.09143, 0.2067, 0.0016]
    (Nr, Dc), (Ny, _) = fam.paths(theta)
    Np, Dp = np.asarray(PLANT.num[0][0]), np.asarray(PLANT.den[0][0])
    char = np.polyadd(np.polymul(Dp, Dc), np.polymul(Np, Ny))
    r = prbs(4000, 25, 0.3, 4)
    u = simulate(control.tf(np.polymul(Nr, Dp), char, TS), r)
    y = simulate(control.tf(np.polymul(Nr, Np), char, TS), r)
    np.testing.assert_allclose(cascade.inner_reference(u, y, fam, theta), r, atol=1e-9)


def test_non_minimum_phase_inner_controller_is_refused_with_advice():
    fam = controllers.px4_rate(TS, feedforward=True)
    theta = [-0.1, 0.09143, 0.2067, 0.0016]  # kff + kp < 0: C_r has a zero at z ≈ 1.096
    outer = controllers.proportional()
    Mi, Mo = validate.cascade_closed_loop(PLANT, INTEGRATOR, fam, theta, outer, [5.0])
    u, yi, yo = _experiment(5000)
    with pytest.raises(NonMinimumPhaseError, match=r"not minimum phase.*Relax M_i.*step 7") as info:
        cascade.tune(u, yi, yo, Mi, Mo, inner=fam, outer=outer)
    assert max(abs(z) for z in info.value.zeros) == pytest.approx(1 + 0.2067 * TS / 0.00857, rel=1e-9)


def test_strictly_proper_inner_reference_path_is_refused():
    with pytest.raises(TuningInputError, match="strictly proper"):
        cascade.inner_reference(np.ones(10), np.ones(10), controllers.pid(TS, "i"), [0.2])


def test_single_signal_instrument_must_be_a_pair():
    u, yi, yo = _experiment(3000)
    Mi = reference.second_order(56.0, 0.33, TS, delay=5)
    Mo = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)
    with pytest.raises(TuningInputError, match="give a pair"):
        cascade.tune(
            u,
            yi,
            yo,
            Mi,
            Mo,
            inner=controllers.px4_rate(TS),
            outer=controllers.proportional(),
            instrument=vrft.Repeated(yi),
        )


@pytest.fixture(scope="module")
def noisy_cascade():
    inner, outer = controllers.px4_rate(TS), controllers.proportional()
    theta_i, theta_o = np.array([0.09143, 0.2067, 0.0016]), np.array([12.11])
    Mi, Mo = validate.cascade_closed_loop(PLANT, INTEGRATOR, inner, theta_i, outer, theta_o)
    runs = []
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        u, yi0, yo0 = _experiment(15000, seed)
        yi = yi0 + 0.05 * np.std(yi0) * rng.standard_normal(u.size)
        yo = yo0 + 0.002 * rng.standard_normal(u.size)  # 0.11° angle noise
        ls = vrft.tune(u, yi, Mi, inner)  # plain LS: so biased that its C_i is not even minimum phase
        iv = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer, instrument=vrft.ARX(5, 5))
        runs.append((ls, iv))
    return theta_i, theta_o, runs


@pytest.mark.slow
def test_cascade_arx_instrument_removes_the_bias_in_both_loops(noisy_cascade):
    theta_i, theta_o, runs = noisy_cascade
    for ls, iv in runs:
        assert ls.gains["kp"] < 0.75 * theta_i[0]
        assert abs(iv.inner.gains["kp"] / theta_i[0] - 1) < 0.05
        assert abs(iv.inner.gains["kd"] / theta_i[2] - 1) < 0.05
        assert abs(iv.outer.gains["kp"] / theta_o[0] - 1) < 0.05
        assert iv.outer.method.startswith("ARX(5,5")


@pytest.mark.parametrize(
    ("instrument", "outer_method"),
    [
        (vrft.OE(5, 5), "OE(5,5,auto) + Ts/(z − 1)"),  # one model, integrated: y_o = Ts/(z − 1)·y_i in the data
        ((vrft.OE(5, 5), vrft.OE(5, 5, None, 1)), "OE(5,5,auto, 1 integrator(s))"),  # a fit of its own
    ],
    ids=["single", "pair"],
)
def test_oe_instrument_serves_the_outer_loop_through_the_integrator(instrument, outer_method):
    inner, outer = controllers.px4_rate(TS), controllers.proportional()
    Mi, Mo = validate.cascade_closed_loop(PLANT, INTEGRATOR, inner, [0.09143, 0.2067, 0.0016], outer, [12.11])
    u, yi0, yo0 = _experiment(15000, 8)
    rng = np.random.default_rng(8)
    yi = yi0 + 0.05 * np.std(yi0) * rng.standard_normal(u.size)
    yo = yo0 + 0.002 * rng.standard_normal(u.size)
    res = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer, instrument=instrument)
    assert res.inner.method == "OE(5,5,auto)"
    assert res.outer.method == outer_method
    np.testing.assert_allclose(res.inner.theta[[0, 2]], [0.09143, 0.0016], rtol=0.03)
    assert res.outer.gains["kp"] == pytest.approx(12.11, rel=0.03)


def test_noise_free_data_tune_with_an_over_parametrised_oe_instrument():
    """OE(5,5) on noise-free outer data (plant (6.5)'s 3 poles, then the integrator): collinear, so its
    orders come down with a warning; the ideal controllers are recovered in both loops."""
    inner, outer = controllers.px4_rate(TS), controllers.proportional()
    Mi, Mo = validate.cascade_closed_loop(PLANT, INTEGRATOR, inner, [0.09143, 0.2067, 0.0016], outer, [12.11])
    u, yi, yo = _experiment(15000, 9)
    res = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer, instrument=(vrft.OE(5, 5), vrft.OE(5, 5, None, 1)))
    np.testing.assert_allclose(res.inner.theta, [0.09143, 0.2067, 0.0016], rtol=1e-6)
    np.testing.assert_allclose(res.outer.theta, [12.11], rtol=1e-6)
    assert any("fitted with (3, 3)" in w for w in res.outer.warnings), res.outer.warnings
    assert res.inner.certificate.status == "pass", res.inner.certificate.reason
