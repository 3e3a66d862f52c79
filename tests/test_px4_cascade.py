"""The PX4 cascade policy on records alone (no lake, no store): families, instrument rule, gate, units."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import simulate

from tuning import px4, px4_cascade
from tuning.px4_cascade import CascadeOptions, LoopReference

TS = 0.004
PLANT = px4.thesis_pitch_plant(TS)
THESIS = CascadeOptions(
    inner=LoopReference(56.0, 0.33, delay=0.02), outer=LoopReference(45.0, 0.52, delay=0.02, pole=45.0)
)


def _testbed(seed: int = 0, hold: int = 3, noise: float = 0.005) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = 0.05 * np.repeat(rng.choice([-1.0, 1.0], 15000 // hold + 1), hold)[:15000]
    q = simulate(PLANT, u)
    theta = np.cumsum(q) * TS  # the ZOH integral of the true rate
    return {"u": u, "y_inner": q + noise * rng.standard_normal(u.size), "y_outer": theta}


def test_the_thesis_models_are_certified_and_only_px4s_range_stops_them():
    run = px4_cascade.tune("pitch-attitude", "open-loop", _testbed(), TS, {"IMU_DGYRO_CUTOFF": 30.0}, "v1.14.0", THESIS)
    assert run.certificate["passed"] and run.status == "out of range"
    assert run.reason.startswith("MC_PITCH_P = 1") and "is above PX4's documented range [0, 12]" in run.reason
    assert set(run.gains) == {"MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D", "MC_PITCHRATE_K", "MC_PITCH_P"}
    assert run.gain_loops["MC_PITCHRATE_P"] == "pitch-rate" and run.gain_loops["MC_PITCH_P"] == "pitch-attitude"
    assert run.metrics["wn_inner"] == 56.0 and run.metrics["wn_outer"] == 45.0
    assert run.artefacts["instrument"] == "OE(5,5,auto)"


def test_the_rate_gains_are_written_divided_by_the_logs_k():
    params = {"IMU_DGYRO_CUTOFF": 30.0}
    plain = px4_cascade.tune("pitch-attitude", "open-loop", _testbed(), TS, params, options=THESIS)
    scaled = px4_cascade.tune("pitch-attitude", "open-loop", _testbed(), TS, {**params, "MC_PITCHRATE_K": 2.0},
                              options=THESIS)  # fmt: skip
    assert scaled.gains["MC_PITCHRATE_K"] == 2.0
    for name in ("MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D"):
        assert scaled.gains[name] == pytest.approx(plain.gains[name] / 2.0, rel=1e-6)
    assert scaled.previous["MC_PITCHRATE_K"] == 2.0 and scaled.previous["MC_PITCHRATE_P"] is None


@pytest.mark.slow
def test_the_automatic_search_stays_inside_px4s_ranges_and_records_its_steps():
    steps = []
    options = CascadeOptions(on_search_step=lambda k, n, step: steps.append((k, n, step.wn)))
    run = px4_cascade.tune("pitch-attitude", "open-loop", _testbed(), TS, {"IMU_DGYRO_CUTOFF": 30.0}, options=options)
    assert run.status == "recommended", run.reason
    trace = run.artefacts["bandwidth_search"]
    assert [s[2] for s in steps] == [s["wn"] for s in trace] and steps[0][:2] == (1, steps[0][1])
    passed = max(s["wn"] for s in trace if s["passed"])
    # AUTO_FRACTION of the fastest certified ω_n, less 10 % per step while the loop lacks 40°/6 dB (at most 6)
    picks = [px4_cascade.AUTO_FRACTION * passed * 0.9**k for k in range(7)]
    assert min(abs(run.metrics["wn_inner"] - p) for p in picks) < 1e-6 * passed
    assert run.metrics["wn_outer"] == pytest.approx(px4_cascade.AUTO_OUTER_RATIO * run.metrics["wn_inner"])


@pytest.mark.parametrize(
    ("loop", "kind", "options", "message"),
    [
        ("z-position", "open-loop", THESIS, "z-position: the vertical pair"),
        ("x-position", "closed-loop-input", THESIS, "only open-loop position experiments"),
        ("pitch-attitude", "open-loop", CascadeOptions(instrument="closed-loop", inner=THESIS.inner,
                                                       outer=THESIS.outer), "is for closed-loop data"),
        ("pitch-attitude", "closed-loop-input", CascadeOptions(instrument="oe", inner=THESIS.inner,
                                                               outer=THESIS.outer), "biased by the fed-back noise"),
        ("pitch-attitude", "closed-loop-input", THESIS, "lacks the rate gains in force"),
    ],
)  # fmt: skip
def test_what_cannot_be_tuned_is_a_failed_result_with_the_reason(loop, kind, options, message):
    run = px4_cascade.tune(loop, kind, _testbed(), TS, {"IMU_DGYRO_CUTOFF": 30.0}, options=options)
    assert run.status == "failed" and message in run.reason and not run.gains


def test_input_excitation_names_the_signals_it_lacks():
    with pytest.raises(px4_cascade.MissingSignalsError) as info:
        px4_cascade.input_excitation(_testbed(), "pitch", {}, TS)
    assert info.value.signals == ("r_inner", "y_inner_dot") and "rate setpoint and rate derivative" in str(info.value)


def test_the_flown_d_filter_is_the_family_tuned():
    """A cutoff at or above Nyquist is PX4's filter off: the family is the unfiltered one, as PX4 flies it."""
    off = px4_cascade.tune("pitch-attitude", "open-loop", _testbed(), TS, {"IMU_DGYRO_CUTOFF": 200.0}, options=THESIS)
    on = px4_cascade.tune("pitch-attitude", "open-loop", _testbed(), TS, {"IMU_DGYRO_CUTOFF": 30.0}, options=THESIS)
    assert off.gains["MC_PITCHRATE_D"] != pytest.approx(on.gains["MC_PITCHRATE_D"], rel=0.05)
    assert px4.d_term_cutoff({"IMU_DGYRO_CUTOFF": 200.0}, TS) is None
