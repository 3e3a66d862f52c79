"""Tuning on data as real logs carry it: simulated PX4 logs written as ULog, ingested, extracted, tuned.

The flights are the simulator's (plant (6.5), PX4's rate law with D on the 30 Hz-filtered
derivative, an estimator's attitude: the integral of the measured rate, weakly corrected), so the
class optimum is known; every path goes simulate → ULog → lake → dataset → tuning.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import optimize

from ingest import ingest_ulog
from ingest.datasets import DatasetError, LakeLog, detect_windows, extract
from simulate.flight import SCENARIOS, simulate_flight
from simulate.logs import write_flight_ulog, write_scenario
from tuning import cascade, controllers, px4, reference, validate, vrft

TS = 0.004
PLANT = px4.thesis_pitch_plant(TS)
MI = reference.second_order(56.0, 0.33, TS, delay=5)  # thesis (6.2)
MO = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)  # thesis (6.3)
WO = reference.butterworth(9, 200.0, TS)
INNER = controllers.px4_rate(TS, d_filter=30.0)  # what the simulator (and PX4) flies: IMU_DGYRO_CUTOFF 30 Hz
OUTER = controllers.proportional()


def _gains(g: dict[str, float]) -> px4.RateGains:
    return px4.RateGains.from_parameters("pitch", g)


def _excitation(data) -> np.ndarray:
    s = data.signals
    gains = _gains(data.gains_in_force)
    return px4.reconstruct_excitation(
        s["u"], s["r_inner"], s["y_inner"], s["y_inner_dot"], gains, data.sample_time, integral0="zero-mean"
    )


def _costs(theta_i, kp_o) -> tuple[float, float]:
    Ti, To = validate.cascade_closed_loop(PLANT, px4.integrator(TS), INNER, theta_i, OUTER, [kp_o])
    if not (validate.is_stable(Ti) and validate.is_stable(To)):
        return np.inf, np.inf
    return validate.model_matching_cost(Ti, MI), validate.model_matching_cost(To, MO, WO)


def _class_optimum_ratios(theta_i, kp_o) -> tuple[float, float]:
    """J/J_best of both loops: the inner against the best PX4 (D-filtered) gains, the outer for these inner gains."""
    scale = np.abs(np.asarray(theta_i, float))
    best_i = optimize.minimize(
        lambda x: _costs(x * scale, kp_o)[0], np.ones(3), method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-12}
    ).fun
    best_o = optimize.minimize_scalar(lambda k: _costs(theta_i, k)[1], bounds=(0.3 * kp_o, 3 * kp_o), method="bounded")
    ji, jo = _costs(theta_i, kp_o)
    return ji / best_i, jo / min(best_o.fun, jo)


@pytest.fixture(scope="module")
def inflight(tmp_path_factory):
    """A 60 s in-flight log: hover, PRBS on the pitch torque, estimator attitude; its dataset found unaided."""
    root = tmp_path_factory.mktemp("inflight")
    logs = write_scenario("inflight-torque", root / "sim", duration=60.0, seed=0)
    res = ingest_ulog(logs.ulog, root / "lake")
    return extract(LakeLog(root / "lake", res.log_id), "pitch-attitude", "closed-loop-input", sample_time=TS)


@pytest.mark.slow
def test_estimator_attitude_flight_tunes_the_cascade_through_the_log(inflight):
    """Point 1 of the real-log issue: the joint PBSID model used to be rank-deficient on this attitude."""
    data = inflight
    assert data.window == pytest.approx((2.0, 62.0), abs=1e-9)
    s = data.signals
    cd = ((INNER, [0.06, 0.08, 0.0015]), (OUTER, [data.gains_in_force["MC_PITCH_P"]]))
    res = cascade.tune(
        s["u"],
        s["y_inner"],
        s["y_outer"],
        MI,
        MO,
        inner=INNER,
        outer=OUTER,
        Wo=WO,
        instrument=vrft.ClosedLoop(_excitation(data), cd, where="input", delay=5),
    )
    assert res.inner.certificate.status == "pass", res.inner.certificate.reason
    assert res.outer.certificate.status == "pass", res.outer.certificate.reason
    ratio_i, ratio_o = _class_optimum_ratios(res.inner.theta, res.outer.theta[0])
    assert ratio_i <= 1.15 and ratio_o <= 1.10, (res.inner.gains, res.outer.gains, ratio_i, ratio_o)


def test_the_d_filtered_family_tunes_from_the_same_flight(inflight):
    """Point 5: PX4's own family (D on the 30 Hz filtered derivative) tunes, stable and certified."""
    s = inflight.signals
    ubar = _excitation(inflight)
    res = vrft.tune(s["u"], s["y_inner"], MI, INNER, instrument=vrft.ClosedLoop(ubar, (INNER, [0.06, 0.08, 0.0015])))
    assert res.gains["ki"] > 0 and res.certificate.status == "pass", (res.gains, res.certificate.reason)
    assert validate.is_stable(validate.closed_loop(PLANT, INNER, res.theta))


def test_d_filtered_class_optimum_is_recovered_from_closed_loop_data():
    """Ideal controller in the class, with PX4's D filter, from data recorded in closed loop (exact, then noisy)."""
    from tuning import simulation

    theta = [0.07, 0.15, 0.0014]
    M = validate.closed_loop(PLANT, INNER, theta)
    rng = np.random.default_rng(7)
    ubar = 0.03 * np.repeat(rng.choice([-1.0, 1.0], 3000), 5)
    cd = (INNER, [0.06, 0.08, 0.0015])
    clean = simulation.closed_loop_experiment(PLANT, cd, ubar)
    exact = vrft.tune(clean.u, clean.y_inner, M, INNER, certify=False)
    np.testing.assert_allclose(exact.theta, theta, rtol=1e-7)
    noisy = simulation.closed_loop_experiment(PLANT, cd, ubar, noise_inner=0.01 * rng.standard_normal(ubar.size))
    iv = vrft.tune(noisy.u, noisy.y_inner, M, INNER, instrument=vrft.ClosedLoop(ubar, cd, delay=5), certify=False)
    np.testing.assert_allclose(iv.theta, theta, rtol=0.05)


def test_a_log_that_is_all_experiment_finds_its_window(tmp_path):
    """A test bed that starts logging with the PRBS and stops with it: every piece is rich."""
    flight = simulate_flight("testbed-open-loop", duration=20.0, lead=0.0, seed=2)
    res = ingest_ulog(write_flight_ulog(flight, tmp_path / "bed.ulg"), tmp_path / "lake")
    data = extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", "open-loop", sample_time=TS)
    last = flight.t[-1]
    assert data.window == pytest.approx((0.5, last - 0.5), abs=1e-9)
    assert any("reaches the log's start and end" in r for r in data.detection), data.detection


def _whole_log(tmp_path, scenario, **options):
    flight = simulate_flight(scenario, **options)
    res = ingest_ulog(write_flight_ulog(flight, tmp_path / "f.ulg"), tmp_path / "lake")
    log = LakeLog(tmp_path / "lake", res.log_id)
    whole = extract(log, "pitch-attitude", "closed-loop-input", window=(0.0, float(flight.t[-1])), sample_time=TS)
    return flight, log, whole


def test_an_in_flight_log_that_is_all_experiment_is_judged_on_its_excitation(tmp_path):
    """The closed-loop torque is busy everywhere; ū = τ − C_d(…) says where the excitation was."""
    flight, log, whole = _whole_log(tmp_path, "inflight-torque", duration=16.0, lead=0.0, seed=5)
    with pytest.raises(DatasetError, match="pass the reconstructed excitation"):
        detect_windows(log, "pitch-attitude", "closed-loop-input")
    found = detect_windows(log, "pitch-attitude", "closed-loop-input", excitation=(whole.t, _excitation(whole)))
    assert [(w.start, w.end) for w in found] == [pytest.approx((0.5, flight.t[-1] - 0.5), abs=1e-9)]
    data = extract(log, "pitch-attitude", "closed-loop-input", excitation=(whole.t, _excitation(whole)))
    assert data.detection[1].startswith("the given excitation rich")


def test_a_hover_only_log_has_no_window_even_judged_on_its_excitation(tmp_path):
    quiet = replace(SCENARIOS["inflight-torque"], amplitude=0.0)
    _, log, whole = _whole_log(tmp_path, quiet, duration=12.0, seed=5)
    ubar = _excitation(whole)
    assert np.std(ubar) < 1e-5  # an unexcited hover: ū is the reconstruction's float32 residual
    with pytest.raises(DatasetError, match=r"no closed-loop-input experiment found .*floor 0.001"):
        detect_windows(log, "pitch-attitude", "closed-loop-input", excitation=(whole.t, ubar))


def test_closed_loop_datasets_carry_the_logged_rate_derivative(inflight):
    s = inflight.signals
    assert "y_inner_dot" in s and np.std(s["y_inner_dot"]) > 0
    # it is the derivative the D term used: ū from it equals the simulated PRBS (to float32 logging)
    assert np.corrcoef(_excitation(inflight), s["u"])[0, 1] > 0.5


@pytest.mark.slow
def test_position_cascade_through_a_log_is_certified(tmp_path):
    """Thesis 6.3: PRBS pitch setpoint, velocity PID + position P. The velocity loop's plant integrates;
    it is certified on pitch → acceleration (the log's ax) with the integrator moved into the controller."""
    logs = write_scenario("position-open-loop", tmp_path / "sim", seed=0)
    res = ingest_ulog(logs.ulog, tmp_path / "lake")
    data = extract(LakeLog(tmp_path / "lake", res.log_id), "x-position", "closed-loop-input", window=(2.0, 22.0))
    s = data.signals
    Mi = reference.second_order(1.3, 0.7, TS, delay=5, zero=1.8)  # thesis table 6.9
    Mo = reference.second_order(1.1, 0.6, TS, delay=5)
    kwargs = dict(inner=controllers.px4_rate(TS), outer=OUTER, Wo=reference.butterworth(9, 80.0, TS))
    plain = cascade.tune(s["u"], s["y_inner"], s["y_outer"], Mi, Mo, inner_plant_integrates=True, **kwargs)
    assert (plain.inner.certificate.status, plain.outer.certificate.status) == ("uncertified", "uncertified")
    res = cascade.tune(
        s["u"],
        s["y_inner"],
        s["y_outer"],
        Mi,
        Mo,
        inner_plant_integrates=True,
        inner_output_rate=s["y_inner_dot"],
        **kwargs,
    )
    assert res.inner.certificate.status == "pass", res.inner.certificate.reason
    assert res.outer.certificate.status == "pass", res.outer.certificate.reason
    np.testing.assert_allclose(res.inner.theta, plain.inner.theta)  # the certificate adds no numerics
    # pitch radians per m/s, negative (θ_sp ≈ −a_x/g): PX4's MPC_XY_VEL_*_ACC come out positive
    params = px4.parameters("x-velocity", res.inner.gains, version="v1.15", units="pitch")
    assert all(v > 0 for v in params.values()), params
