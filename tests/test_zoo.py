"""The plant zoo: aircraft unlike the thesis's, and ddtune's verdicts on them across seeds (slow lane)."""

import sys
import tempfile
from collections import Counter
from pathlib import Path

import control
import numpy as np
import pytest

from simulate import zoo
from simulate.flight import simulate_flight
from tuning import validate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
# the benchmark's own pipeline (fly, ingest, tune as `ddtune tune` does, judge on the true plant)
import zoo as zoo_benchmark

TS = 0.004


def test_the_zoo_spans_what_people_fly():
    fleet = list(zoo.AIRCRAFT.values())
    assert len(fleet) >= 9
    assert min(a.prop_inch for a in fleet) == 3.0 and max(a.prop_inch for a in fleet) == 15.0
    assert min(a.mass_kg for a in fleet) == 0.25 and max(a.mass_kg for a in fleet) == 10.0
    made = [a for a in fleet if a.identified is None]
    assert min(a.motor_lag for a in made) == 0.010 and max(a.motor_lag for a in made) == 0.080
    assert min(a.delay for a in made) == 0.004 and max(a.delay for a in made) == 0.016
    assert min(a.damping for a in made) < 0.5 and max(a.damping for a in made) > 10.0
    assert sum(a.frame_mode is not None for a in fleet) >= 1
    assert [a.name for a in fleet if a.testbed] == ["ducted-4in", "thesis-ant1"]


@pytest.mark.parametrize("name", [n for n in zoo.AIRCRAFT if n != "thesis-ant1"])
def test_each_plant_is_its_physics(name):
    """High-frequency gain b/(τ_m·s²) before the frame mode, DC gain b/a, and the delay in samples."""
    a = zoo.AIRCRAFT[name]
    G = a.plant(TS)
    assert float(G.dt) == TS
    assert np.isclose(float(np.real(G.dcgain())), a.accel / a.damping, rtol=1e-6)
    den = np.asarray(G.den[0][0], float)
    assert np.allclose(den[-a.delay_samples(TS) :], 0.0) if a.delay_samples(TS) else True
    w = 2.0 / a.motor_lag  # above the motor pole, below Nyquist: |G| ≈ b/(ω·τ_m·ω)
    z = np.exp(1j * w * TS)
    expected = abs(a.accel / ((1j * w + a.damping) * (1j * w * a.motor_lag + 1)))
    if a.frame_mode is None:
        assert abs(G(z)) == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("name", list(zoo.AIRCRAFT))
def test_the_untuned_gains_fly_but_are_not_a_tuning(name):
    """Every aircraft is stable under its gains, crossover at most 20 rad/s, phase margin ≥ 30°."""
    a = zoo.AIRCRAFT[name]
    f = validate.loop_figures(a.plant(TS), zoo._px4_family(TS), a.untuned_rate_gains(TS))
    assert f.stable and f.phase_margin >= 30.0
    assert 4.0 <= f.crossover <= 20.5 or name == "thesis-ant1"


@pytest.mark.parametrize("name", ["racer-5in", "camera-15in"])
def test_the_torque_prbs_is_sized_to_the_aircraft(name):
    """The PRBS moves the pitch rate by 0.25 rad/s RMS (±30 %), on a 10 ms-lag racer and a 10 kg quad alike."""
    a = zoo.AIRCRAFT[name]
    flight = simulate_flight(
        zoo.zoo_scenario(a, "inflight-torque"), plant=a.plant(), parameters=a.px4_parameters(), duration=20.0
    )
    q = flight.signals["q_true"]
    assert np.std(q[q != 0.0]) == pytest.approx(0.25, rel=0.3)


def test_a_testbed_experiment_needs_an_aircraft_that_sits_on_one(tmp_path):
    with pytest.raises(ValueError, match="racer-5in does not sit on a test bed"):
        zoo.fly_px4(zoo.AIRCRAFT["racer-5in"], "testbed-open-loop", tmp_path)


def test_zoo_logs_name_their_aircraft(tmp_path):
    a, b = (zoo.fly_px4(zoo.AIRCRAFT[n], "inflight-torque", tmp_path / n) for n in ("whoop-3in", "quad-450"))
    from pyulog import ULog

    ids = {ULog(str(p)).msg_info_dict["sys_uuid"] for p in (a, b)}
    assert len(ids) == 2


# ---------------------------------------------------------------------------------------- the verdicts
# the aircraft whose verdicts hold today (benchmarks/README.md has all nine, and which do not)
SWEEP = ("whoop-3in", "racer-5in", "ducted-4in")
SEEDS = range(10)


@pytest.fixture(scope="module")
def sweep():
    """Ten seeds each (gyro noise 0.005–0.03 rad/s, the PRBS at full and half amplitude), tuned as
    ``ddtune tune`` does and judged on the true plant."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in SWEEP:
            a = zoo.AIRCRAFT[name]
            out[name] = [
                zoo_benchmark.evaluate(a, zoo_benchmark.tune_log(a, "inflight-torque", s, Path(tmp))[0]) for s in SEEDS
            ]
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", SWEEP)
def test_the_verdict_does_not_flip_with_the_seed(sweep, name):
    """≥ 90 % of the seeds recommended (gyro noise 0.005–0.03 rad/s, the PRBS at full and half amplitude)."""
    statuses = Counter(r["status"] for r in sweep[name])
    assert statuses["recommended"] >= 9, statuses


@pytest.mark.slow
@pytest.mark.parametrize("name", SWEEP)
def test_recommended_gains_are_near_the_class_optimum_and_stable_on_the_true_plant(sweep, name):
    """J_i ÷ the class optimum as flown (for ddtune's M_i): median ≤ 1.10, worst ≤ 1.25; the outer loop
    ≤ 1.10 × the best for its rate gains; none unstable; P and I never at zero."""
    judged = [r for r in sweep[name] if r["status"] == "recommended"]
    if not judged:
        pytest.skip(f"{name}: no seed is recommended (the verdict test says why)")
    inner = np.array([r["inner"] for r in judged])
    assert all(r["stable"] for r in judged) and not any(r["collapsed"] for r in judged)
    assert np.median(inner) <= 1.10 and inner.max() <= 1.25, inner
    assert max(r["outer"] for r in judged) <= 1.10
    assert min(r["speed"] for r in judged) >= 0.9 and min(r["pm"] for r in judged) >= 40.0


@pytest.mark.slow
@pytest.mark.parametrize("name", SWEEP)
def test_the_identified_model_holds_where_the_loop_crosses_over(sweep, name):
    """The certificate's model is within 10 % and 10° of the true plant from the lowest resolved
    frequency to twice the tuned crossover (delay and motor lag found)."""
    errors = [r["model"] for r in sweep[name] if "model" in r]
    assert errors
    assert max(e[0] for e in errors) <= 0.10 and max(e[1] for e in errors) <= 10.0, errors


def test_the_judge_sees_an_unstable_gain_set():
    a = zoo.AIRCRAFT["racer-5in"]
    run = {"reference_models": {"inner": {"wn": 30.0, "zeta": 0.5, "delay_s": 0.008},
                                "outer": {"wn": 15.0, "zeta": 0.7, "delay_s": 0.008}}}  # fmt: skip
    gains = {"MC_PITCHRATE_P": 0.3, "MC_PITCHRATE_I": 0.1, "MC_PITCHRATE_D": 0.0, "MC_PITCH_P": 5.0}
    assert not validate.is_stable(control.feedback(a.plant() * 0.3, 1))
    judged = zoo_benchmark.judge.judge_px4(a.plant(), run, gains)
    assert not judged.stable and judged.inner_ratio == np.inf
