"""Instruments: the closed-loop instrument of thesis (4.4)/(4.5) against LS and the open-loop ARX one."""

import numpy as np
import pytest
from conftest import prbs

from tuning import cascade, controllers, px4, simulation, validate, vrft
from tuning.exceptions import TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant()
G = px4.integrator(TS)
FAMILY = controllers.px4_rate(TS)
C_D = (FAMILY, [0.06, 0.1, 0.001])  # the manual gains of thesis table 6.6 fly the experiment
OUTER_D = (controllers.proportional(), [8.0])
THETA = np.array([0.09143, 0.2067, 0.0016])
M = validate.closed_loop(PLANT, FAMILY, THETA)  # the ideal controller is in the class
N = 15000


def _experiment(where, seed, noise=0.05, cascade_loop=False):
    rng = np.random.default_rng(seed)
    ub = prbs(N, 5, 0.05 if where == "input" else 0.5, seed)
    extra = dict(outer_plant=G, outer=OUTER_D, noise_outer=0.002 * rng.standard_normal(N)) if cascade_loop else {}
    exp = simulation.closed_loop_experiment(
        PLANT,
        C_D,
        ub,
        where=where,
        noise_inner=noise * rng.standard_normal(N),
        input_disturbance=0.005 * rng.standard_normal(N),
        **extra,
    )
    return ub, exp


@pytest.mark.parametrize("where", ["input", "reference"])
def test_noise_free_closed_loop_data_recover_the_ideal_controller_exactly(where):
    ub = prbs(N, 5, 0.05 if where == "input" else 0.5, 0)
    rng_free = simulation.closed_loop_experiment(PLANT, C_D, ub, where=where)  # no noise, no disturbance
    ls = vrft.tune(rng_free.u, rng_free.y_inner, M, FAMILY)
    np.testing.assert_allclose(ls.theta, THETA, rtol=1e-7)
    iv = vrft.tune(
        rng_free.u, rng_free.y_inner, M, FAMILY, instrument=vrft.ClosedLoop(ub, C_D, plant_model=PLANT, where=where)
    )
    np.testing.assert_allclose(iv.theta, THETA, rtol=1e-7)


@pytest.fixture(scope="module", params=["input", "reference"])
def noisy_runs(request):
    """Three seeds of noisy closed-loop data (rate SNR ≈ 10, plus an input disturbance)."""
    where = request.param
    runs = []
    for seed in range(3):
        ub, exp = _experiment(where, seed)
        runs.append(
            {
                "ls": vrft.tune(exp.u, exp.y_inner, M, FAMILY).theta,
                "arx": vrft.tune(exp.u, exp.y_inner, M, FAMILY, instrument=vrft.ARX(5, 5)).theta,
                "closed": vrft.tune(
                    exp.u, exp.y_inner, M, FAMILY, instrument=vrft.ClosedLoop(ub, C_D, where=where, delay=5)
                ).theta,
            }
        )
    return where, runs


@pytest.mark.slow
def test_least_squares_and_open_loop_arx_instrument_are_biased_in_closed_loop(noisy_runs):
    _, runs = noisy_runs
    for run in runs:
        assert abs(run["ls"][1] / THETA[1] - 1) > 0.2  # ki off by more than 20 %
        assert abs(run["arx"][1] / THETA[1] - 1) > 0.2  # ζ from the closed-loop u correlates with ν
        assert run["ls"][0] < 0.975 * THETA[0]


def test_closed_loop_instrument_is_not(noisy_runs):
    """Tolerance: kp and kd within 2 %, ki within 10 % on every seed."""
    _, runs = noisy_runs
    for run in runs:
        rel = np.abs(run["closed"] / THETA - 1)
        assert rel[0] < 0.02 and rel[2] < 0.02 and rel[1] < 0.10


def test_open_form_needs_no_controller():
    ub, exp = _experiment("input", 1)
    theta = vrft.tune(exp.u, exp.y_inner, M, FAMILY, instrument=vrft.ClosedLoop(ub, None, form="open", delay=5)).theta
    rel = np.abs(theta / THETA - 1)
    assert rel[0] < 0.02 and rel[2] < 0.02 and rel[1] < 0.10


@pytest.mark.parametrize("where", ["input", "reference"])
def test_closed_loop_cascade(where):
    """Both loops closed during the experiment; one instrument serves both, driven by ū only."""
    theta_o = np.array([12.11])
    Mi, Mo = validate.cascade_closed_loop(PLANT, G, FAMILY, THETA, controllers.proportional(), theta_o)
    ub, exp = _experiment(where, 2, cascade_loop=True)
    inst = vrft.ClosedLoop(ub, (C_D, OUTER_D), where=where, delay=5)
    res = cascade.tune(
        exp.u, exp.y_inner, exp.y_outer, Mi, Mo, inner=FAMILY, outer=controllers.proportional(), instrument=inst
    )
    assert abs(res.outer.gains["kp"] / 12.11 - 1) < 0.01
    assert np.all(np.abs(res.inner.theta[[0, 2]] / THETA[[0, 2]] - 1) < 0.03)
    ls = cascade.tune(exp.u, exp.y_inner, exp.y_outer, Mi, Mo, inner=FAMILY, outer=controllers.proportional())
    assert abs(ls.outer.gains["kp"] / 12.11 - 1) > 0.05
    assert res.inner.method.startswith("closed-loop (closed form")


class TestErrors:
    def test_open_form_at_the_reference(self):
        with pytest.raises(TuningInputError, match="use form='closed'"):
            vrft.ClosedLoop(np.ones(10), C_D, where="reference", form="open")

    def test_closed_form_needs_the_controller(self):
        with pytest.raises(TuningInputError, match="needs the stabilising controller"):
            vrft.ClosedLoop(np.ones(10))

    def test_bad_controller_shape(self):
        inst = vrft.ClosedLoop(np.ones(3000), (1.0, 2.0), plant_model=PLANT)
        with pytest.raises(TuningInputError, match="stabilising_controller is"):
            inst.output(np.ones(3000), np.ones(3000), TS)

    def test_cascade_controller_in_a_single_loop(self):
        inst = vrft.ClosedLoop(np.ones(3000), (C_D, OUTER_D), plant_model=PLANT)
        with pytest.raises(TuningInputError, match=r"tune it with cascade\.tune"):
            inst.output(np.ones(3000), np.ones(3000), TS)

    def test_controller_that_does_not_stabilise_the_model(self):
        ub, exp = _experiment("input", 0)
        inst = vrft.ClosedLoop(ub, (FAMILY, [-0.5, 0.1, 0.0]), plant_model=PLANT)
        with pytest.raises(TuningInputError, match="does not stabilise"):
            vrft.tune(exp.u, exp.y_inner, M, FAMILY, instrument=inst)
