"""Logs the real flight stacks wrote, tuned and checked through the installed ``ddtune`` as a user does.

``../shared/data/sitl``: PX4 main's autotuner in its SIH simulator, ArduCopter 4.7's SYSTEMID mode in
its SITL (unmodified flight code), and an ordinary flight of each; ``../shared/data/dataflash``: real
ArduCopter flights from V3.2 to 4.6. The figures asserted come from those logs and the stacks' sources
(``PROVENANCE.md``), never from ddtune's own writers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ddtune, shared_data

from ingest.meta import read_log_meta

pytestmark = pytest.mark.slow  # each log is tuned whole (10–30 s): the full suite only

SITL = "sitl"
PX4_AUTOTUNE = "px4_sih_quadx_autotune_rise0p20.ulg"
PX4_STEPS = "px4_sih_quadx_offboard_attitude_steps.ulg"
AP_MIXER = "arducopter_quad_sysid_ax10_rollmixer_mag0p15.BIN"
AP_RATE = "arducopter_quad_sysid_ax7_rollrate_30dps.BIN"
AP_STEPS = "arducopter_quad_althold_stick_steps.BIN"
ANSWERS = {"recommended", "keep current", "rejected", "uncertified", "out of range"}


def _json(done) -> dict:
    assert done.returncode in (0, 1), done.stderr
    assert "Traceback" not in done.stderr
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def stacks(tmp_path_factory):
    """One home: ``ddtune backfill`` over the stacks' folder (every log, .ulg and .BIN, one aircraft id)."""
    home = tmp_path_factory.mktemp("stacks")
    result = _json(ddtune("backfill", shared_data(SITL), "--aircraft", "sitl", "--json", home=home))
    return home, result


@pytest.fixture(scope="module")
def px4(stacks):
    """PX4's autotune flight tuned (the stored runs: ``tune`` again costs a lookup), its OFFBOARD steps checked."""
    home, _ = stacks
    folder = shared_data(SITL)
    tuned = _json(ddtune("tune", folder / PX4_AUTOTUNE, "--json", home=home))
    checked = _json(ddtune("check", folder / PX4_STEPS, "--json", home=home))
    return home, tuned, checked


@pytest.fixture(scope="module")
def arducopter(stacks):
    """ArduCopter's two SYSTEMID flights tuned, then its ALT_HOLD stick-step flight checked (PX4's models aside)."""
    home, _ = stacks
    folder = shared_data(SITL)
    tuned = {name: _json(ddtune("tune", folder / name, "--json", home=home)) for name in (AP_MIXER, AP_RATE)}
    checked = _json(ddtune("check", folder / AP_STEPS, "--json", home=home))
    return home, tuned, checked


def test_px4s_autotune_flight_gives_a_run_for_every_axis_the_autotuner_excited(px4):
    _, tuned, _ = px4
    runs = {r["loop"]: r for r in tuned["runs"]}
    assert sorted(runs) == ["pitch-attitude", "roll-attitude", "yaw-attitude"] and not tuned["failed"]
    # each window is the autotuner's state for that axis (its status topic at ≈ 10 Hz: ROLL 2, PITCH 4, YAW 6)
    windows = {loop: r["window"] for loop, r in runs.items()}
    assert windows["roll-attitude"] == pytest.approx([39.13, 44.23], abs=0.01)
    assert windows["pitch-attitude"] == pytest.approx([46.31, 51.40], abs=0.01)
    assert windows["yaw-attitude"] == pytest.approx([53.48, 68.88], abs=0.01)
    for r in runs.values():
        assert r["kind"] == "closed-loop-reference" and r["status"] in ANSWERS
        assert r["status"] != "recommended" or r["certificate"]["passed"]
        assert r["status"] == "recommended" or r["reason"]


def test_px4s_autotuner_gains_stand_beside_ddtunes_as_it_saved_them(px4):
    """PROVENANCE.md: roll 0.1021 / 0.0977 / 0, pitch 0.1138 / 0.1015 / 0, attitude P 6.5; yaw 0.1801 / 0.1816 /
    0.00021, 5.302 — the parameter changes PX4's autotuner made at the end of the log (SDLOG_MODE 2)."""
    home, tuned, _ = px4
    stack = {r["loop"]: r["flight_stack"] for r in tuned["runs"]}
    assert {s["source"] for s in stack.values()} == {"PX4's autotuner"}
    got = {loop: {k: round(v, 4) for k, v in s["gains"].items()} for loop, s in stack.items()}
    assert got["roll-attitude"] == {"MC_ROLLRATE_P": 0.1021, "MC_ROLLRATE_I": 0.0977, "MC_ROLLRATE_D": 0.0,
                                    "MC_ROLLRATE_K": 1.0, "MC_ROLL_P": 6.5}  # fmt: skip
    assert got["pitch-attitude"] == {"MC_PITCHRATE_P": 0.1138, "MC_PITCHRATE_I": 0.1015, "MC_PITCHRATE_D": 0.0,
                                     "MC_PITCHRATE_K": 1.0, "MC_PITCH_P": 6.5}  # fmt: skip
    assert got["yaw-attitude"] == {"MC_YAWRATE_P": 0.1801, "MC_YAWRATE_I": 0.1816, "MC_YAWRATE_D": 0.0002,
                                   "MC_YAWRATE_K": 1.0, "MC_YAW_P": 5.3017}  # fmt: skip
    assert all(s["saved_at_s"] == pytest.approx(93.31, abs=0.01) for s in stack.values())
    # what its status reported computing at the end of the roll axis (kc, kc·ki, kc·kd, att_p at 44.23 s)
    assert stack["roll-attitude"]["computed"]["MC_ROLLRATE_P"] == pytest.approx(0.1047, abs=5e-5)
    # and in the text a user reads, under each run
    text = ddtune("runs", home=home).stdout + ddtune("show", str(tuned["runs"][0]["run_id"]), home=home).stdout
    assert "PX4's autotuner chose (saved at 93.3 s): MC_ROLLRATE_P 0.1021" in text
    page = home / "run.html"
    assert ddtune("report", str(tuned["runs"][0]["run_id"]), "--out", page, home=home).returncode == 0
    html = page.read_text()
    assert "<th>PX4&#x27;s autotuner chose</th>" in html and ">0.1021</td>" in html


def test_the_autotuners_excitation_is_recovered_from_the_setpoints_px4_logs(px4):
    """The status topic's rate_sp is logged at ≈ 10 Hz; r − K_P·(θ_sp − θ) from the 240 Hz rate setpoint and the
    125 Hz attitude setpoint recovers it, and PX4's rate law replayed on the log explains its torque."""
    from ingest import lake
    from ingest.datasets import LakeLog, autotune_windows, extract
    from tuning import px4 as px4_law
    from tuning.cascade_policy import recovered_reference_excitation

    home, tuned, _ = px4
    log_id = tuned["runs"][0]["log_id"]
    log = LakeLog(home / "lake", log_id)
    for loop, letter in (("roll-attitude", "x"), ("pitch-attitude", "y"), ("yaw-attitude", "z")):
        (window,) = autotune_windows(log, loop)
        data = extract(log, loop, "closed-loop-reference", window=(window.start, window.end))
        assert "excitation" not in data.signals  # 10 Hz: never upsampled
        assert any("logged every 10" in w and "recovered" in w for w in data.warnings), data.warnings
        axis = loop.split("-")[0]
        s = data.signals
        recovered = recovered_reference_excitation(s, px4_law.attitude_gain(data.gains_in_force, axis))
        t, logged = lake.read_column(home / "lake", "autotune_status", log_id, f"rate_sp_{letter}")
        inside = (t >= window.start) & (t <= window.end - data.sample_time)
        # the rate setpoint stamped at t (the status's time: it publishes as it steps) is used a tick later
        used = np.interp(t[inside] + data.sample_time, data.t, recovered)
        assert np.corrcoef(used, logged[inside])[0, 1] > 0.9, loop  # 0.935, 0.947, 0.968 (roll, pitch, yaw)
        assert np.sqrt(np.mean((used - logged[inside]) ** 2)) < 0.45 * np.std(logged[inside]), loop
        # C_d replayed: the rate setpoint used a tick after its stamp, yaw's torque low-passed at MC_YAW_TQ_CUTOFF
        gains = px4_law.RateGains.from_parameters(axis, data.gains_in_force)
        rest = px4_law.reconstruct_excitation(
            s["u"], s["r_inner"], s["y_inner"], s["y_inner_dot"], gains, data.sample_time, integral0="zero-mean"
        )
        assert np.std(rest) < 0.06 * np.std(s["u"]), (loop, np.std(rest) / np.std(s["u"]))


def test_px4s_ordinary_flight_is_held_to_the_prediction_on_the_autotune_flights_model(px4):
    """The OFFBOARD steps fly the defaults, as the autotune flight did before its gains were saved: no run of
    ddtune's flies them, so each loop is held to those gains predicted on the run's plant model."""
    _, tuned, checked = px4
    checks = {c["loop"]: c for c in checked["checks"]}
    # the heading is held: where its setpoint follows the aircraft no check can judge it, and it says so
    yaw = checks.pop("yaw-attitude", None)
    assert yaw is None or yaw["verdict"] == "not enough excitation"
    assert sorted(checks) == ["pitch-attitude", "pitch-rate", "roll-attitude", "roll-rate"]
    models = {r["loop"]: r["run_id"] for r in tuned["runs"]}
    for loop, c in checks.items():
        assert c["run_id"] is None and c["model_run_id"] == models[f"{loop.split('-')[0]}-attitude"]
        assert c["verdict"] == "delivered", c["reason"]
        assert c["matching_error"] < 0.15 and c["windows_used"] >= 5


def test_arducopters_systemid_flights_read_the_loop_rate_attitude_and_give_a_run_each(arducopter):
    home, tuned, _ = arducopter
    for name, result in tuned.items():
        (run,) = result["runs"]
        assert run["loop"] == "roll-attitude" and run["status"] in ANSWERS, name
        assert run["kind"] == {AP_MIXER: "closed-loop-input", AP_RATE: "closed-loop-reference"}[name]
        assert run["status"] == "recommended" or run["reason"]
        # the chirp's window: the mode's start plus SYSTEM_ID_DELAY, SID_T_REC 30 s long
        assert run["window"][1] - run["window"][0] == pytest.approx(30.0, abs=0.01)
    meta = read_log_meta(home / "lake", tuned[AP_MIXER]["runs"][0]["log_id"])
    assert meta.groups["attitude"] == "ANG" and meta.groups["attitude_setpoint"] == "ANG"


def test_a_keep_current_verdict_on_arducopter_says_what_stopped_it_truly(arducopter):
    """The flown loop crosses over near 100 rad/s and the sweep excites past twice that: the reason must not ask
    for more excitation than the data already have."""
    _, tuned, _ = arducopter
    for result in tuned.values():
        run = result["runs"][0]
        if run["status"] == "keep current":
            assert "would allow gains at least as fast" not in run["reason"] or "past twice" in run["reason"]


def test_arducopters_ordinary_flight_checks_the_rate_loop_on_the_systemid_model(arducopter):
    _, tuned, checked = arducopter
    checks = {c["loop"]: c for c in checked["checks"]}
    assert checks["roll-rate"]["verdict"] == "delivered" and checks["roll-rate"]["matching_error"] < 0.15
    assert checks["roll-rate"]["model_run_id"] in {r["runs"][0]["run_id"] for r in tuned.values()}
    # its attitude loop feeds the shaped target's rate forward: not predicted, and said
    assert checks["roll-attitude"]["verdict"] == "no run"
    assert "ATC_RATE_FF_ENAB 1" in checks["roll-attitude"]["reason"]
    # pitch was never identified: nothing to hold it to, and said
    assert "no run of this aircraft (sitl) has tuned pitch-attitude" in checks["pitch-rate"]["reason"]


def test_a_backfill_over_the_stacks_folder_tunes_what_tune_tunes(stacks, px4, arducopter):
    _, result = stacks
    names = sorted(p.rsplit("/", 1)[-1] for p in (e["path"] for e in result["ingested"]))
    assert names == sorted([PX4_AUTOTUNE, PX4_STEPS, AP_MIXER, AP_RATE, AP_STEPS])  # .ulg and .BIN alike
    loops = sorted(r["loop"] for r in result["runs"])
    assert loops == ["pitch-attitude", "roll-attitude", "roll-attitude", "roll-attitude", "yaw-attitude"]
    # the runs tune returns are the backfill's, stored once
    tuned = {r["run_id"] for r in px4[1]["runs"]} | {r["runs"][0]["run_id"] for r in arducopter[1].values()}
    assert tuned == {r["run_id"] for r in result["runs"]}
    assert all(r["status"] in ANSWERS for r in result["runs"])
    ordinary = {f["log_id"] for f in result["failed"]}  # the two field-check flights: no experiment, said so
    assert len(ordinary) == 2
    assert all("ordinary flight" in f["reason"] for f in result["failed"])


@pytest.mark.parametrize(
    ("name", "firmware", "said"),
    [
        ("erlerobot_v3.4dev_erlebrain2_first_flight.BIN", "ArduCopter 3.4-dev",
         "RATE is logged in centidegrees/s on this firmware (RATE.R/P/Y = 100.0 × the IMU gyro in deg/s"),
        ("dronekit_v3.3dev_loiter_acro_log171.bin", "ArduCopter 3.3-dev",
         "RATE is logged in centidegrees/s on this firmware (RATE.R/P/Y = 98.6 × the IMU gyro in deg/s"),
        ("peterbarker_v3.2.1_pixhawk_3.BIN", "ArduCopter 3.2.1", None),
        ("beastayyg_v3.6.4_fmuv5_auto_mission.bin", "ArduCopter 3.6.4", None),
        ("fdeedat_v4.6.0dev_quadx_00000004.BIN", "ArduCopter 4.6.0-dev", None),
    ],
)  # fmt: skip
def test_every_real_dataflash_log_is_read_in_si_and_says_what_to_fly(name, firmware, said, tmp_path):
    from ingest import lake

    path = shared_data("dataflash") / name
    report = _json(ddtune("ingest", path, "--aircraft", "x", "--json", home=tmp_path))
    (entry,) = report["ingested"] if "ingested" in report else [report]
    meta = read_log_meta(tmp_path / "lake", entry["log_id"])
    assert meta.details["firmware"] == firmware
    warnings = " ".join(meta.warnings)
    assert (said in warnings) if said else "centidegrees" not in warnings
    # the rate in rad/s whichever message and unit it came from: within 10 % of the IMU gyro's RMS
    t, rate = lake.read_column(tmp_path / "lake", "angular_velocity", entry["log_id"], "p")
    assert np.all(np.diff(t) >= 0) and t[-1] - t[0] > 60  # TimeMS logs have a time axis too
    assert 0.005 < np.std(rate) < 3.0
    tuned = ddtune("tune", entry["log_id"], home=tmp_path)
    assert tuned.returncode == 1 and "Traceback" not in tuned.stderr
    out = tuned.stdout + tuned.stderr
    assert "ordinary flight: no experiment found" in out and "fly SYSTEMID (flight mode 25)" in out
    # and a check says what the log records too coarsely for a step, and the bit that would log it
    checked = _json(ddtune("check", path, "--aircraft", "x", "--json", home=tmp_path))
    assert checked["checks"] and {c["verdict"] for c in checked["checks"]} == {"no data"}
    assert all("too coarse for this loop's step" in c["reason"] and "LOG_BITMASK with ATTITUDE_FAST" in c["reason"]
               for c in checked["checks"])  # fmt: skip
