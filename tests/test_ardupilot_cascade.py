"""ArduPilot's side of the cascade policy: the ideal AC_PID recovered, SYSTEMID sweeps tuned seed after seed."""

import control
import numpy as np
import pytest
from conftest import SWEEP_FLOWN as FLOWN
from conftest import sweep_experiment

from tuning import ardupilot, ardupilot_cascade, controllers, px4, reference, validate, vrft
from tuning.cascade_policy import CascadeOptions, LoopReference

TS = 0.004


def test_vrft_recovers_an_ideal_ac_pid_exactly():
    """The ideal controller in the class: M is plant (6.5) closed by a known AC_PID (filters included), and
    noise-free open-loop data give back its P, I, D to 1e-6."""
    G = px4.thesis_pitch_plant(TS)
    family = ardupilot.rate_family("pitch", {"ATC_RAT_PIT_FLTE": 10.0}, TS)
    theta = np.array([0.04, 0.3, 0.0015])
    M = validate.closed_loop(G, family, theta)
    u = 0.05 * np.repeat(np.random.default_rng(0).choice([-1.0, 1.0], 3000), 3)
    y = control.forced_response(G, U=u).outputs
    result = vrft.tune(u, y, M, family, certify=False)
    np.testing.assert_allclose(result.theta, theta, rtol=1e-6)


def _sweep_record(seed: int, where: str, amplitude: float):
    G, chirp, exp = sweep_experiment(seed, where, amplitude)
    signals = {"u": exp.u, "y_inner": exp.y_inner, "y_outer": exp.y_outer, "r_inner": exp.r_inner}
    signals["input_excitation" if where == "input" else "excitation"] = chirp
    return G, signals


@pytest.mark.slow
def test_mixer_sweeps_are_recommended_for_every_seed_and_fly_the_true_plant():
    """SID_AXIS 11 on plant (6.5), 10 seeds of gyro noise and torque disturbance: every run recommended, the gains
    within 8 % of each other, and the tuned cascade stable on the true plant with ≥ 40° phase margin."""
    tuned = []
    for seed in range(10):
        G, signals = _sweep_record(seed, "input", 0.05)
        run = ardupilot_cascade.tune("pitch-attitude", "closed-loop-input", signals, TS, FLOWN)
        assert run.status == "recommended", (seed, run.reason)
        assert "sweep FRF fit" in run.method
        tuned.append([run.gains[k] for k in ("ATC_RAT_PIT_P", "ATC_RAT_PIT_I", "ATC_RAT_PIT_D", "ATC_ANG_PIT_P")])
        family = ardupilot.rate_family("pitch", FLOWN, TS)
        p, i, d, a = tuned[-1]
        figures = validate.loop_figures(G, family, [p, i, d])
        _, To = validate.cascade_closed_loop(G, px4.integrator(TS), family, [p, i, d], controllers.proportional(), [a])
        assert figures.stable and figures.phase_margin > 40, (seed, figures)
        assert validate.is_stable(To)
    spread = np.ptp(tuned, axis=0) / np.mean(tuned, axis=0)
    assert np.all(spread < 0.08), spread


def test_rate_target_sweep_with_given_references():
    """SID_AXIS 8 (the chirp on the rate target, in rad/s) with the spec's reference models: certified, and
    the rate loop on the true plant close to M (J_MR within a factor 2 of the model-based class optimum)."""
    G, signals = _sweep_record(1, "reference", 0.5)
    options = CascadeOptions(inner=LoopReference(30.0, 0.6), outer=LoopReference(15.0, 0.7))
    run = ardupilot_cascade.tune("pitch-attitude", "closed-loop-reference", signals, TS, FLOWN, options=options)
    assert run.status == "recommended", run.reason
    family = ardupilot.rate_family("pitch", FLOWN, TS)
    theta = [run.gains[k] for k in ("ATC_RAT_PIT_P", "ATC_RAT_PIT_I", "ATC_RAT_PIT_D")]
    delay = round(run.artefacts["reference_models"]["inner"]["delay_s"] / TS)
    M = reference.second_order(30.0, 0.6, TS, delay=delay)
    cost = validate.model_matching_cost(validate.closed_loop(G, family, theta), M)
    from tuning import refine

    best = refine.model_matching(G, family, theta, M)
    assert cost <= 2.0 * best.cost + 1e-12, (cost, best.cost)


def test_a_mixer_record_without_its_injection_fails_naming_it():
    _, signals = _sweep_record(2, "input", 0.05)
    del signals["input_excitation"]
    run = ardupilot_cascade.tune("pitch-attitude", "closed-loop-input", signals, TS, FLOWN)
    assert run.status == "failed"
    assert "SYSTEMID injection (SIDD.Targ)" in run.reason


def test_a_record_off_the_main_loop_is_refused():
    """SCHED_LOOP_RATE 400 but the record at 250 Hz (RATE logged at another rate): AC_PID's filters would be wrong."""
    _, signals = _sweep_record(4, "input", 0.05)
    run = ardupilot_cascade.tune("pitch-attitude", "closed-loop-input", signals, TS, {**FLOWN, "SCHED_LOOP_RATE": 400})
    assert run.status == "failed"
    assert "not the main loop's 2.50 ms (SCHED_LOOP_RATE 400 Hz): log RATE and ATT every loop" in run.reason


def test_position_pairs_are_refused():
    _, signals = _sweep_record(3, "input", 0.05)
    run = ardupilot_cascade.tune("x-position", "open-loop", signals, TS, FLOWN)
    assert run.status == "failed" and "ArduPilot's position loops are not tuned yet" in run.reason


@pytest.mark.parametrize("law", [ardupilot_cascade.ARDUPILOT_LAW])
def test_the_law_maps_gains_to_atc_names(law):
    from tuning.loops import loop_pair

    family, theta = law.flown(loop_pair("roll-attitude"), {"ATC_RAT_RLL_P": 0.1}, TS, "")
    assert family.kind == "ac_pid" and theta == [0.1, 0.135, 0.0036]
    assert law.violations({"ATC_ANG_RLL_P": 13.0}, "")[0].range.autopilot == "ArduPilot"
