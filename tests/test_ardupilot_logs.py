"""ArduCopter SYSTEMID logs through the installed command: simulate → tune → store → export .parm, and what fails."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest
from conftest import DDTUNE, ddtune
from pymavlink import mavparm

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

BOARD = "0a1b2c3d4e5f60718293a4b5"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """A home with an ArduCopter's mixer and rate-target SYSTEMID flights tuned, and the simulated folder."""
    root = tmp_path_factory.mktemp("ardupilot")
    for n, scenario in enumerate(("systemid-mixer", "systemid-rate", "arducopter-hover")):
        out = ddtune("simulate", scenario, "--out", root / "logs", "--seed", 20 + n, "--duration", 40,
                     "--sys-uuid", BOARD, home=root / "home")  # fmt: skip
        assert out.returncode == 0, out.stderr
    out = ddtune("tune", root / "logs", "--json", home=root / "home")
    assert "Traceback" not in out.stderr, out.stderr
    return root, out.returncode, json.loads(out.stdout)


def test_systemid_flights_are_tuned_and_recommended(fleet):
    _, code, result = fleet
    runs = {r["kind"]: r for r in result["runs"]}
    assert set(runs) == {"closed-loop-input", "closed-loop-reference"}
    for run in runs.values():
        assert run["status"] == "recommended", run["reason"]
        assert run["aircraft"] == f"ap-{BOARD}" and run["loop"] == "pitch-attitude"
        assert set(run["gains"]) == {"ATC_RAT_PIT_P", "ATC_RAT_PIT_I", "ATC_RAT_PIT_D", "ATC_ANG_PIT_P"}
        assert run["previous"]["ATC_RAT_PIT_P"] == 0.05 and run["certificate"]["passed"]
        assert "sweep FRF fit" in run["method"]
    # the two experiments of one aircraft agree on its gains
    a, b = (runs[k]["gains"] for k in ("closed-loop-input", "closed-loop-reference"))
    assert all(abs(a[k] - b[k]) / abs(a[k]) < 0.1 for k in a), (a, b)
    assert code == 1  # the hover is listed among the failed


def test_a_log_without_systemid_names_what_to_fly(fleet):
    _, _, result = fleet
    (hover,) = [f for f in result["failed"] if f["path"].endswith("arducopter-hover.bin")]
    assert hover["reason"].startswith("ordinary flight: no experiment found")
    for words in ("SYSTEMID (flight mode 25)", "SID_AXIS 11", "SID_MAGNITUDE 0.05–0.1", "SID_F_START_HZ 0.2"):
        assert words in hover["reason"]
    assert hover["loops"]["pitch-attitude"] == "no SYSTEMID flight on this axis"


def test_export_parm_round_trips_through_pymavlink(fleet, tmp_path):
    root, _, result = fleet
    run = next(r for r in result["runs"] if r["kind"] == "closed-loop-input")
    target = tmp_path / "tuned.parm"
    out = ddtune("export", run["run_id"], "--out", target, home=root / "home")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"wrote {target}: run {run['run_id']}, 4 parameters (ardupilot)")
    loaded = mavparm.MAVParmDict()
    loaded.load(str(target), use_excludes=False)
    assert {k: round(v, 6) for k, v in loaded.items()} == {k: round(v, 6) for k, v in run["gains"].items()}
    refused = ddtune("export", run["run_id"], "--format", "qgc", home=root / "home")
    assert refused.returncode != 0 and "export it as ardupilot (.parm), not qgc" in refused.stderr


def test_the_parm_flies_in_the_simulator(fleet, tmp_path):
    """The exported file flown again as the same aircraft: its gains are the ones in force in the new log."""
    root, _, result = fleet
    run = next(r for r in result["runs"] if r["kind"] == "closed-loop-input")
    target = tmp_path / "t.parm"
    ddtune("export", run["run_id"], "--out", target, home=root / "home")
    out = ddtune("simulate", "systemid-mixer", "--out", tmp_path, "--params", target, "--seed", 30, "--duration",
                 40, "--sys-uuid", BOARD, "--json", home=root / "home")  # fmt: skip
    assert out.returncode == 0, out.stderr
    again = json.loads(ddtune("tune", json.loads(out.stdout)["dataflash"], "--json", home=root / "home").stdout)
    (second,) = again["runs"]
    assert second["previous"] == pytest.approx(run["gains"], rel=1e-6)


def test_gains_filter_by_autopilot(fleet):
    root, _, _ = fleet
    mine = json.loads(ddtune("gains", "--autopilot", "ardupilot", "--json", home=root / "home").stdout)
    assert mine and {g["parameter"][:4] for g in mine} == {"ATC_"}
    assert json.loads(ddtune("gains", "--autopilot", "px4", "--json", home=root / "home").stdout) == []


@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b"\x00" * 500, "not a DataFlash log"),
        (b"\xa3\x95\x80" + bytes(86), "no message could be read besides format definitions"),
    ],
)
def test_bad_bin_files_are_one_line(tmp_path, content, words):
    path = tmp_path / "bad.bin"
    path.write_bytes(content)
    out = ddtune("ingest", path, home=tmp_path / "home")
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert words in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_a_truncated_bin_is_ingested_and_flagged(fleet, tmp_path):
    root, _, _ = fleet
    data = (root / "logs" / "systemid-mixer.bin").read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: int(len(data) * 0.7) + 3])
    out = ddtune("ingest", cut, "--json", home=tmp_path / "home")
    (report,) = json.loads(out.stdout)["ingested"]
    assert report["format"] == "dataflash" and report["quality"]["truncated"]


def test_logs_without_a_board_id_need_an_aircraft(tmp_path):
    from simulate.dataflash_writer import DataFlashWriter, MessageType

    w = DataFlashWriter()
    w.define(MessageType("MSG", "QZ", ("TimeUS", "Message")))
    w.add("MSG", [1], [b"ArduCopter V4.5.7"])
    path = tmp_path / "anon.bin"
    w.save(path)
    env = {**os.environ, "DDTUNE_HOME": str(tmp_path / "home")}
    out = subprocess.run([str(DDTUNE), "ingest", str(path)], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 1 and "give the aircraft an id with --aircraft" in out.stderr
    named = ddtune("ingest", path, "--aircraft", "copter-7", "--json", home=tmp_path / "home")
    assert json.loads(named.stdout)["ingested"][0]["aircraft_id"] == "copter-7"


@pytest.mark.parametrize("layout", ["4.7", "4.4"])
def test_every_systemid_run_of_a_log_is_its_own_experiment_in_either_attitude_layout(layout, tmp_path):
    """Three SYSTEMID engagements in one flight give three runs; 4.7 logs the loop-rate attitude as ANG (ATT at
    10 Hz), 4.4 as ATT every loop: both tune."""
    from simulate.arducopter import write_systemid_log

    log, truth = write_systemid_log("systemid-mixer", tmp_path / "logs", seed=31, runs=3, layout=layout,
                                    parameters={"SID_T_REC": 30.0}, board_id=BOARD)  # fmt: skip
    windows = json.loads(truth.read_text())["excitation_windows"]
    out = ddtune("tune", log, "--json", home=tmp_path / "home")
    assert "Traceback" not in out.stderr, out.stderr
    runs = json.loads(out.stdout)["runs"]
    assert np.allclose([r["window"] for r in runs], windows, atol=0.01)
    assert all(r["status"] == "recommended" and r["certificate"]["passed"] for r in runs), [r["reason"] for r in runs]
    from ingest.meta import read_log_meta

    meta = read_log_meta(tmp_path / "home" / "lake", runs[0]["log_id"])
    assert meta.groups["attitude"] == {"4.7": "ANG", "4.4": "ATT"}[layout]
