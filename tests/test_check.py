"""`ddtune check` through the installed command: ordinary flights held to what their gains were tuned for."""

from __future__ import annotations

import json
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import pytest
import sqlalchemy as sa
from conftest import ddtune, home_store, shared_data

from simulate.flight import SCENARIOS, simulate_flight
from simulate.logs import write_flight_ulog, write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

UUID = "d4" * 12


def _day(day: int) -> datetime:
    return datetime(2026, 6, day, 12, tzinfo=UTC)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> tuple[Path, Path, dict]:
    """(home, folder, the recommended run) of an aircraft tuned from an input-excited flight."""
    root = tmp_path_factory.mktemp("check")
    home = root / "home"
    write_scenario("inflight-torque", root / "tune", seed=51, duration=30.0, sys_uuid=UUID, start_utc=_day(1))
    out = ddtune("tune", root / "tune" / "inflight-torque.ulg", "--json", home=home)
    run = json.loads(out.stdout)["runs"][0]
    assert run["status"] == "recommended"
    return home, root, run


def _check(home: Path, log: Path, *options: str) -> tuple[int, dict]:
    out = ddtune("check", log, "--json", *options, home=home)
    assert "Traceback" not in out.stderr, out.stderr
    return out.returncode, json.loads(out.stdout)


def test_a_pilot_flight_of_the_tuned_gains_delivers_what_the_tuning_predicted(tuned):
    home, root, run = tuned
    write_scenario("pilot-pitch", root / "pilot", seed=52, sys_uuid=UUID, start_utc=_day(2), parameters=run["gains"])
    rc, result = _check(home, root / "pilot" / "pilot-pitch.ulg")
    by_loop = {c["loop"]: c for c in result["checks"]}
    assert rc == 0 and sorted(by_loop) == ["pitch-attitude", "pitch-rate"]  # roll and yaw never moved
    for c in by_loop.values():
        assert c["run_id"] == run["run_id"] and c["verdict"] == "delivered", c["reason"]
        assert c["against"] == "predicted closed loop" and c["matching_error"] < 0.1
        assert c["windows_used"] >= 100
    engine = home_store(home)
    with engine.connect() as conn:
        stored = conn.execute(sa.text("SELECT run_id, loop, verdict FROM field_check ORDER BY loop")).all()
    engine.dispose()
    assert [tuple(r) for r in stored] == [(run["run_id"], "pitch-attitude", "delivered"),
                                          (run["run_id"], "pitch-rate", "delivered")]  # fmt: skip
    rc, again = _check(home, root / "pilot" / "pilot-pitch.ulg")  # checked again: the same, nothing new stored
    assert [c["verdict"] for c in again["checks"]] == [c["verdict"] for c in result["checks"]]
    text = ddtune("check", root / "pilot" / "pilot-pitch.ulg", home=home)
    assert text.stdout.splitlines()[0].split() == ["log", "loop", "run", "verdict", "error", "rise", "overshoot"]
    for args in ((str(run["run_id"]),), ("--fleet",)):  # both reports plot the checks
        page = root / "page.html"
        assert ddtune("report", *args, "--out", page, home=home).returncode == 0
        html = page.read_text()
        assert "delivered" in html and ("Field checks" in html or "field checks of its recommended gains" in html)


def test_a_flight_of_other_gains_is_held_to_their_prediction_and_a_hover_is_not_enough_excitation(tuned):
    """The defaults flown: no run tuned them, so they are held to their prediction on the run's plant model."""
    home, root, run = tuned
    write_scenario("pilot-pitch", root / "old", seed=53, sys_uuid=UUID, start_utc=_day(3))  # the defaults flown
    rc, result = _check(home, root / "old" / "pilot-pitch.ulg")
    assert rc == 0 and {c["verdict"] for c in result["checks"]} == {"delivered"}, result["checks"]
    assert all(c["run_id"] is None and c["model_run_id"] == run["run_id"] for c in result["checks"])
    assert all("the gains in force (no run of ddtune's) predicted on the plant model of run" in c["reason"]
               for c in result["checks"])  # fmt: skip
    hover = replace(SCENARIOS["pilot-pitch"], amplitude=0.0)  # the stick never moves
    flight = simulate_flight(hover, duration=20.0, seed=54, parameters=run["gains"])
    log = write_flight_ulog(flight, root / "hover" / "hover.ulg", sys_uuid=UUID, start_utc=_day(4))
    rc, result = _check(home, log)
    assert rc == 0 and [(c["loop"], c["verdict"]) for c in result["checks"]] == [
        ("pitch-rate", "not enough excitation"), ("pitch-attitude", "not enough excitation")
    ]  # fmt: skip
    assert all(c["run_id"] == run["run_id"] for c in result["checks"])
    assert "fly ≥ 8 s of brisk stick inputs" in result["checks"][0]["reason"]


def test_a_log_at_the_default_logging_rates_says_it_is_too_coarse_for_the_rate_loop(tuned):
    home, root, run = tuned
    write_scenario("pilot-pitch", root / "coarse", seed=55, sys_uuid=UUID, start_utc=_day(5), parameters=run["gains"],
                   profile="default")  # fmt: skip
    rc, result = _check(home, root / "coarse" / "pilot-pitch.ulg")
    by_loop = {c["loop"]: c for c in result["checks"]}
    assert rc == 0 and by_loop["pitch-rate"]["verdict"] == "no data", by_loop
    assert "too coarse for this loop's step" in by_loop["pitch-rate"]["reason"]
    assert "SDLOG_PROFILE HIGH_RATE" in by_loop["pitch-rate"]["reason"]


def test_a_file_that_is_no_log_is_one_line(tmp_path):
    (tmp_path / "junk.ulg").write_bytes(b"nothing")
    out = ddtune("check", tmp_path / "junk.ulg", home=tmp_path / "home")
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "junk.ulg: not" in out.stderr and "not a ULog file" in out.stderr


def test_simulate_flies_a_params_file_as_the_same_aircraft_and_says_what_is_wrong_with_one(tmp_path):
    params = tmp_path / "tuned.params"
    params.write_text("# Onboard parameters\n1\t1\tMC_PITCHRATE_P\t0.0452\t9\n1\t1\tMC_PITCH_P\t8.2\t9\n")
    out = ddtune("simulate", "pilot-pitch", "--out", tmp_path / "f", "--duration", "5", "--params", params,
                 "--sys-uuid", UUID, "--json", home=tmp_path / "home")  # fmt: skip
    truth = json.loads((tmp_path / "f" / "pilot-pitch.truth.json").read_text())
    assert out.returncode == 0 and truth["parameters"]["MC_PITCH_P"] == pytest.approx(8.2)
    assert truth["parameters"]["MC_PITCHRATE_P"] == pytest.approx(0.0452)
    from pyulog import ULog

    assert ULog(json.loads(out.stdout)["ulog"]).msg_info_dict["sys_uuid"] == UUID
    params.write_text("MC_PITCH_P 8.2\n")
    for args, message in ((("--params", params), "line 1: expected 5 TAB-separated fields"),
                          (("--sys-uuid", "zz"), "--sys-uuid zz: give 24 hex digits")):  # fmt: skip
        bad = ddtune("simulate", "pilot-pitch", "--out", tmp_path / "g", *args, home=tmp_path / "home")
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


def test_a_real_log_at_default_rates_is_too_coarse_to_check_and_an_unnamed_one_says_to_name_it(tmp_path):
    log = shared_data("ulog") / "yuneec_v1.8_parameterchange.ulg"  # no sys_uuid: an old log
    out = ddtune("check", log, home=tmp_path / "home")
    assert out.returncode == 1 and "give the aircraft an id with --aircraft" in out.stderr, out.stderr
    rc, result = _check(tmp_path / "home", log, "--aircraft", "yuneec")
    assert rc == 0 and result["failed"] == [] and result["checks"]
    assert {c["verdict"] for c in result["checks"]} == {"no data"}
    assert all(c["run_id"] is None for c in result["checks"])
    assert all("too coarse for this loop's step" in c["reason"] for c in result["checks"])  # its rates at ≈ 50 Hz
