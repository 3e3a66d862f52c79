"""The one cascade policy: records no tuning can use are refused naming why, whichever autopilot flew them."""

import control
import numpy as np
import pytest

from tuning import ardupilot_cascade, px4, px4_cascade

TS = 0.004


@pytest.fixture(scope="module")
def record():
    rng = np.random.default_rng(0)
    G = px4.thesis_pitch_plant(TS)
    u = 0.05 * np.repeat(rng.choice([-1.0, 1.0], 2000), 3)
    q = control.forced_response(G, U=u).outputs + 0.005 * rng.standard_normal(u.size)
    return {"u": u, "y_inner": q, "y_outer": np.cumsum(q) * TS}


@pytest.mark.parametrize("tune", [px4_cascade.tune, ardupilot_cascade.tune])
@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda s: {k: v[:100] for k, v in s.items()}, "the record has 100 samples (0.40 s): a tuning needs 500"),
        (lambda s: {**s, "u": np.full(s["u"].size, 0.05)}, "u is constant over the window (0.05): nothing excites"),
        (lambda s: {**s, "y_inner": np.zeros(s["u"].size)}, "y_inner is constant over the window (0)"),
        (lambda s: {**s, "u": np.sign(s["u"])}, "the torque setpoint sits at its limit (±1) in 100.0 % of the record"),
        (lambda s: {**s, "u": np.where(np.arange(s["u"].size) == 7, np.nan, s["u"])}, "1 NaN/inf samples"),
        (lambda s: {**s, "y_outer": s["y_outer"][:-3]}, "signals differ in length"),
    ],
)
def test_unusable_records_are_refused_naming_why(record, tune, edit, words):
    run = tune("pitch-attitude", "open-loop", edit(record), TS, {"IMU_DGYRO_CUTOFF": 30.0, "SCHED_LOOP_RATE": 250})
    assert run.status == "failed" and words in run.reason, run.reason


def test_a_few_samples_at_the_limit_are_a_warning():
    """1 % of the record at +1, which the plant did see: tuned, with the warning."""
    rng = np.random.default_rng(1)
    G = px4.thesis_pitch_plant(TS)
    u = 0.05 * np.repeat(rng.choice([-1.0, 1.0], 2000), 3)
    u[3000:3060] = 1.0
    q = control.forced_response(G, U=u).outputs + 0.005 * rng.standard_normal(u.size)
    run = px4_cascade.tune("pitch-attitude", "open-loop", {"u": u, "y_inner": q, "y_outer": np.cumsum(q) * TS}, TS,
                           {"IMU_DGYRO_CUTOFF": 30.0})  # fmt: skip
    assert run.status != "failed", run.reason
    assert (
        run.warnings[0] == "the torque setpoint sits at its limit (±1) in 1.0 % of the record: those samples are "
        "not what the plant saw"
    )
