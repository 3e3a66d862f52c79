"""tuning.field: a loop's step response from ordinary flight, and the verdict against its reference model."""

from __future__ import annotations

import control
import numpy as np
import pytest

from tuning import reference
from tuning.exceptions import TuningInputError
from tuning.field import check_against_reference, estimate_step_response, response_metrics

TS = 0.004
M = reference.second_order(40.0, 0.6, TS, delay=2)  # a rate loop's reference model, two samples of delay


def _pilot(seed: int, seconds: float = 60.0) -> np.ndarray:
    """Stick-like rate setpoints [rad/s]: held values changing every 0.05–0.4 s, smoothed by a 15 Hz filter."""
    rng = np.random.default_rng(seed)
    values, n = [], round(seconds / TS)
    while sum(len(v) for v in values) < n:
        values.append(np.full(rng.integers(12, 100), rng.normal(0, 0.8)))
    raw = np.concatenate(values)[:n]
    smooth = control.c2d(control.tf([2 * np.pi * 15], [1, 2 * np.pi * 15]), TS)
    return control.forced_response(smooth, U=raw).outputs


def _flown(loop, r: np.ndarray, noise: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(1000 + seed)
    return control.forced_response(loop, U=r).outputs + rng.normal(0, noise, r.size)


def test_the_ideal_loop_is_recovered_and_delivered():
    r = _pilot(0)
    est = estimate_step_response(r, _flown(M, r, 0.0, 0), TS, regularisation=0.0)
    wanted = control.step_response(M, T=est.t).outputs
    # exact but for M's impulse response beyond the 0.5 s estimated (≈ 1e-5 of the step)
    assert np.max(np.abs(est.mean - wanted)) < 1e-4 and np.max(est.spread) < 1e-4
    check = check_against_reference(est, M)
    assert check.verdict == "delivered" and check.matching_error < 1e-4


@pytest.mark.parametrize("seed", range(10))
def test_a_noisy_flight_of_the_loop_tuned_for_is_delivered_on_every_seed(seed):
    r = _pilot(seed)
    est = estimate_step_response(r, _flown(M, r, 0.1, seed), TS)  # gyro noise 0.1 rad/s RMS
    check = check_against_reference(est, M)
    assert check.verdict == "delivered", check.reason
    assert check.matching_error < 0.05
    assert check.estimated.overshoot == pytest.approx(check.expected.overshoot, abs=4.0)  # percent
    assert check.estimated.rise_time == pytest.approx(check.expected.rise_time, rel=0.15)


@pytest.mark.parametrize("seed", range(10))
def test_a_loop_slower_and_less_damped_than_tuned_for_deviates_on_every_seed(seed):
    flown = reference.second_order(20.0, 0.3, TS, delay=2)  # what gains that did not deliver might fly
    r = _pilot(seed)
    check = check_against_reference(estimate_step_response(r, _flown(flown, r, 0.1, seed), TS), M)
    assert check.verdict == "deviates" and check.matching_error > 0.15
    assert check.estimated.overshoot > check.expected.overshoot + 20  # ζ 0.3 against 0.6, in percent
    assert "overshoot" in check.reason and "rise" in check.reason


def test_the_predicted_closed_loop_is_what_a_flight_is_held_to_when_given():
    flown = reference.second_order(20.0, 0.3, TS, delay=2)  # the class's best, short of M
    r = _pilot(4)
    est = estimate_step_response(r, _flown(flown, r, 0.1, 4), TS)
    check = check_against_reference(est, M, predicted=flown)
    assert check.verdict == "delivered" and check.against == "predicted closed loop"
    assert check.matching_error < 0.05 < 0.15 < check.reference_error  # far from M, as predicted


def test_a_hover_without_stick_movement_is_not_enough_excitation_and_says_what_to_fly():
    r = np.full(15000, 0.01) + np.random.default_rng(3).normal(0, 0.002, 15000)
    check = check_against_reference(estimate_step_response(r, r, TS), M)
    assert check.verdict == "not enough excitation" and check.estimated is None and check.windows_used == 0
    assert "fly ≥ 8 s of brisk stick inputs" in check.reason


def test_response_metrics_give_the_second_order_formulas():
    zeta, wn = 0.5, 30.0
    t = np.arange(500) * 0.001
    m = response_metrics(t, control.step_response(control.tf([wn**2], [1, 2 * zeta * wn, wn**2]), T=t).outputs)
    assert m.overshoot == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), abs=0.1)  # 16.3 %
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-3)
    assert m.settling_time == pytest.approx(0.18, abs=0.03)  # ≈ 3/(ζ·wn) within 5 %


def test_bad_input_names_the_argument():
    with pytest.raises(TuningInputError, match="one length"):
        estimate_step_response(np.zeros(10), np.zeros(11), TS)
    with pytest.raises(TuningInputError, match="Ts: must be > 0"):
        estimate_step_response(np.zeros(10), np.zeros(10), 0.0)
    with pytest.raises(TuningInputError, match="shorter than the window"):
        estimate_step_response(np.zeros(10), np.zeros(10), TS, window=0.5, length=0.5)
