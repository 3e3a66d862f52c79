"""Model-matching refinement: recovery in the class, the class optimum from a noisy-data model, bounds, errors."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import certify, controllers, px4, reference, refine, validate
from tuning.exceptions import TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant(TS)
FLOWN = controllers.px4_rate(TS, d_filter=30.0)
MI = reference.second_order(56.0, 0.33, TS, delay=5)
VRFT_GAINS = [0.06931, 0.17269, 0.00148]  # what cascade VRFT (OE(5,5)) gives on the test bed, before refinement


def _true_cost(theta) -> float:
    return validate.model_matching_cost(validate.closed_loop(PLANT, FLOWN, theta), MI)


def test_an_ideal_controller_in_the_class_is_recovered_exactly():
    """M made by the flown family itself: from 30 % off, the refinement returns θ° and J_MR = 0."""
    theta0 = [0.065, 0.2, 0.0014]
    M = validate.closed_loop(PLANT, FLOWN, theta0)
    found = refine.model_matching(PLANT, FLOWN, [0.08, 0.2, 0.001], M, fixed=("ki",))
    np.testing.assert_allclose(found.theta, theta0, rtol=1e-4)
    assert found.improved and found.cost < 1e-10 < found.cost_start


def test_on_a_noisy_data_model_it_reaches_the_class_optimum_as_flown():
    """OE(5,5) from 60 s of noisy test-bed data (a record that starts mid-response): VRFT's inner gains
    cost 1.16 × the class optimum as flown on the true plant; refined with ki kept, 1.05 ×, and with ki
    free, 1.00 × (J* = 0.027542 at kp 0.06501, ki 0.02126, kd 0.001424: benchmarks/class_optimum.py)."""
    rng = np.random.default_rng(7)
    u = prbs(15125, 3, 0.05, 7)
    y = simulate(PLANT, u) + 0.01 * rng.standard_normal(u.size)
    model = certify.plant_model(u[125:], y[125:], TS)
    best = 0.027542
    assert 1.1 < _true_cost(VRFT_GAINS) / best < 1.25
    kept = refine.model_matching(model, FLOWN, VRFT_GAINS, MI, lower=[1e-9, 0, 0], fixed=("ki",))
    assert kept.theta[1] == VRFT_GAINS[1] and _true_cost(kept.theta) / best < 1.06
    free = refine.model_matching(model, FLOWN, VRFT_GAINS, MI, lower=[1e-9, 0, 0])
    assert _true_cost(free.theta) / best < 1.005
    assert validate.is_stable(validate.closed_loop(PLANT, FLOWN, free.theta))


def test_bounds_hold_and_a_start_that_is_already_best_is_kept():
    found = refine.model_matching(PLANT, FLOWN, VRFT_GAINS, MI, lower=[1e-9, 0.0, 0.0], upper=[0.066, None, None])
    assert found.theta[0] <= 0.066
    P = control.tf([0.5], [1, -0.9], 1.0)
    fam = controllers.pid(1.0, "pi")
    M = validate.closed_loop(P, fam, [0.6, 0.2])
    again = refine.model_matching(P, fam, [0.6, 0.2], M)
    assert not again.improved and list(again.theta) == [0.6, 0.2]


def test_errors_name_the_argument():
    with pytest.raises(TuningInputError, match="theta_start must have 3 values"):
        refine.model_matching(PLANT, FLOWN, [0.1, 0.2], MI)
    with pytest.raises(TuningInputError, match=r"fixed names \['kx'\]"):
        refine.model_matching(PLANT, FLOWN, VRFT_GAINS, MI, fixed=("kx",))
