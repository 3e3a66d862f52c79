"""What a new user meets, through the installed command: Ctrl-C, mistakes, every run listed, ordinary flights.

Each test drives ``ddtune`` as a subprocess on simulated logs written as ULogs (or the shared
real logs), as a person on a fresh clone would.
"""

from __future__ import annotations

import json
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import sqlalchemy as sa
from conftest import INTERRUPTED, consistent, ddtune, home_store, interrupt_ddtune, shared_data

from simulate.flight import SCENARIOS, simulate_flight
from simulate.logs import write_flight_ulog, write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

# the models the automatic search finds on the input-excited flight (38/19 rad/s): given, so that
# the tests that only need a tuned run do not pay for the search each time
TORQUE_EXPERIMENT = """
[[experiment]]
loop = "pitch-attitude"
[experiment.tuning]
inner.reference = { wn = 38.0, zeta = 0.5 }
outer.reference = { wn = 19.0, zeta = 0.7 }
"""


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> Path:
    """An input-excited flight (its spec beside it), an autotune-style one, an ordinary hover and a fixed-wing log."""
    root = tmp_path_factory.mktemp("flights")
    write_scenario("inflight-torque", root / "torque", seed=5, duration=30.0)
    (root / "torque" / "inflight-torque.ddtune.toml").write_text(TORQUE_EXPERIMENT)
    write_scenario("inflight-rate-setpoint", root / "steps", seed=6)
    quiet = replace(SCENARIOS["inflight-torque"], amplitude=0.0)
    write_flight_ulog(simulate_flight(quiet, duration=20.0, seed=7), root / "hover" / "hover.ulg", sys_uuid="a" * 24)
    plane = simulate_flight(quiet, duration=10.0, seed=8, parameters={"MAV_TYPE": 1, "SYS_AUTOSTART": 2100})
    write_flight_ulog(plane, root / "plane" / "plane.ulg", sys_uuid="b" * 24)
    return root


# --------------------------------------------------------------------------- never a traceback, never a hang
# importing, ingesting / finding experiments, tuning (a whole tune takes ≈ 2.6 s on a quiet machine)
@pytest.mark.parametrize("after", [0.3, 1.0, 1.6])
def test_ctrl_c_stops_tune_at_once_with_one_line_and_a_rerun_finishes(flights, tmp_path, after):
    home = tmp_path / "home"
    log = flights / "torque" / "inflight-torque.ulg"
    rc, out, err, took = interrupt_ddtune(["tune", str(log)], home, after)
    if rc == 0 or (rc == -signal.SIGINT and "recommended" in out):
        # the machine was fast enough to finish first (or the signal met the interpreter's own exit,
        # after the whole output): nothing to interrupt
        pytest.skip(f"ddtune tune finished within {after} s")
    assert rc == 130 and took < 2.0, (rc, took, err)
    assert err.strip() == f"ddtune tune: {INTERRUPTED}" and "Traceback" not in out + err
    if home.exists() and (home / "store.db").exists():
        consistent(home)
    again = ddtune("tune", log, "--json", home=home)
    assert again.returncode == 0, again.stderr
    assert [r["status"] for r in json.loads(again.stdout)["runs"]] == ["recommended"]
    assert consistent(home)["tuning_run"] == 1


def test_an_uncertified_run_prints_in_the_table(flights, tmp_path):
    spec = tmp_path / "fast.toml"
    spec.write_text(
        '[[experiment]]\nloop = "pitch-attitude"\n[experiment.tuning]\n'
        "inner.reference = { wn = 60.0, zeta = 0.3 }\nouter.reference = { wn = 50.0, zeta = 0.3 }\n"
    )
    out = ddtune("tune", flights / "steps" / "inflight-rate-setpoint.ulg", "--spec", spec, home=tmp_path / "h")
    assert out.returncode == 0 and "unexpected" not in out.stderr, out.stderr
    row = out.stdout.splitlines()[2]
    assert " uncertified " in row and row.split("uncertified")[1].split()[0] == "–"  # no margin: a dash
    assert "the data do not cover where stability is decided" in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--store", "mysql://u@localhost/fleet", "gains"), "driver (MySQLdb) is not installed"),
        (("--store", "sqlite:///{tmp}/notes.txt", "gains"), "the file is not a SQLite store"),
        (("gains", "--out", "{tmp}/missing/g.csv", "--format", "csv"), "the folder {tmp}/missing does not exist"),
        (("gains", "--out", "{tmp}", "--format", "csv"), "is a folder; give a file name"),
        (("demo", "--out", "/proc/nope"), "--out /proc/nope: cannot write there"),
        (("simulate", "inflight-torque", "--out", "{tmp}/s", "--duration", "1e9"), "--duration 1e+09: at most 3600"),
        (("export", "1", "--out", "{tmp}/no/such/x.params"), "the folder {tmp}/no/such does not exist"),
    ],
)
def test_user_mistakes_are_one_line_naming_them_with_exit_2(tmp_path, args, message):
    (tmp_path / "notes.txt").write_text("shopping list, not a database\n" * 100)
    args = [a.format(tmp=tmp_path) for a in args]
    out = ddtune(*args, home=tmp_path / "home")
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert message.format(tmp=tmp_path) in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "unexpected" not in out.stderr and "Traceback" not in out.stderr


def test_a_spec_naming_z_position_is_refused_at_its_key_path(flights, tmp_path):
    spec = tmp_path / "z.toml"
    spec.write_text('[[experiment]]\nloop = "z-position"\n')
    out = ddtune("tune", flights / "torque" / "inflight-torque.ulg", "--spec", spec, home=tmp_path / "h")
    assert out.returncode == 1 and "experiment[0].loop: 'z-position': the vertical pair" in out.stderr
    assert "x-position, y-position" in out.stderr and "'z'" not in out.stderr


# --------------------------------------------------------------------------- data that must be right
def test_spec_attributes_apply_to_a_log_already_in_the_lake(flights, tmp_path):
    home, log = tmp_path / "home", flights / "torque" / "inflight-torque.ulg"
    assert ddtune("ingest", log, home=home).returncode == 0
    spec = tmp_path / "camera.toml"
    spec.write_text('[aircraft]\nname = "Bravo"\nattributes = { payload = "camera" }\n' + TORQUE_EXPERIMENT)
    assert ddtune("ingest", log, "--json", home=home).returncode == 0
    tuned = ddtune("tune", log, "--spec", spec, "--json", home=home)
    assert tuned.returncode == 0, tuned.stderr
    engine = home_store(home)
    with engine.connect() as conn:
        rows = conn.execute(
            sa.text("SELECT c.attributes FROM log l JOIN configuration c ON c.id = l.configuration_id")
        ).all()
        configurations = conn.execute(sa.text("SELECT count(*) FROM configuration")).scalar_one()
    engine.dispose()
    assert json.loads(rows[0][0])["payload"] == "camera" and configurations == 2
    meta = json.loads(next((home / "lake" / "logs").glob("*/meta.json")).read_text())
    assert meta["configuration"]["attributes"]["payload"] == "camera"
    # the aircraft is found by its name whatever its case, and counted once with its id
    for name in ("bravo", "BRAVO"):
        assert ddtune("gains", "--aircraft", name, "--json", home=home).returncode == 0
    missing = ddtune("gains", "--aircraft", "zulu", home=home)
    assert missing.returncode == 2 and "the store has 1 aircraft" in missing.stderr


def _motive_take(path: Path) -> Path:
    settings = (
        "Format Version,1.23,Take Name,Take 1,Capture Frame Rate,120.000000,Export Frame Rate,120.000000,"
        "Rotation Type,Quaternion,Length Units,Millimeters,Coordinate Space,Global"
    )
    lines = [
        settings,
        "",
        ",,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body",
        ",,drone,drone,drone,drone,drone,drone,drone",
        ",,1,1,1,1,1,1,1",
        ",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position",
        "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z",
    ]
    lines += [f"{k},{k / 120},0,0,0,1,{1000.0 * k},0,0" for k in range(10)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_mocap_file_read_with_other_units_is_read_again(tmp_path):
    home, take = tmp_path / "home", _motive_take(tmp_path / "take.csv")
    first = ddtune("ingest", take, "--aircraft", "quad-1", "--units", "m", "--json", home=home)
    second = ddtune("ingest", take, "--aircraft", "quad-1", "--units", "mm", "--json", home=home)
    third = ddtune("ingest", take, "--aircraft", "quad-1", "--json", home=home)
    states = [json.loads(o.stdout)["ingested"][0]["already_ingested"] for o in (first, second, third)]
    assert states == [False, False, True]  # mm read again; then no option given takes what the lake has
    log_id = json.loads(second.stdout)["ingested"][0]["log_id"]
    sql = ddtune("sql", f"SELECT max(x) AS x FROM mocap_pose WHERE log_id = '{log_id}'", "--json", home=home)
    assert json.loads(sql.stdout) == [{"x": pytest.approx(9.0)}]
    formats = ddtune("sql", "SELECT format FROM log", "--json", home=home)
    assert json.loads(formats.stdout) == [{"format": "motive-csv"}]  # the column says what it holds


def test_a_channel_whose_times_go_backwards_is_named_not_a_reversed_span(tmp_path):
    from ingest import lake as lake_io
    from ingest.datasets import DatasetError, LakeLog, extract
    from ingest.meta import LogMeta, write_log_meta

    t = np.arange(0.0, 20.0, 0.004)
    back = np.concatenate([t[:2500], t[2500:] - 6.0])  # the clock steps back 6 s at 10 s
    for group, column, times in (("torque_setpoint", "tau_y", t), ("angular_velocity", "q", back),
                                 ("attitude", "pitch", t)):  # fmt: skip
        table = pa.table({"t": times, "timestamp_us": (times * 1e6).astype(np.int64), column: np.sin(times)})
        lake_io.write_table(lake_io.channel_path(tmp_path, group, "ac", "L2"), table)
    write_log_meta(
        tmp_path,
        LogMeta(log_id="L2", sha256="ab" * 32, aircraft_id="ac", format="ulog", source_path="L2.ulg"),
    )
    with pytest.raises(
        DatasetError, match=r"angular_velocity.q's times go backwards 1 times \(first at 9.996 → 4.000 s\)"
    ):
        extract(LakeLog(tmp_path, "L2"), "pitch-attitude", "open-loop", window=(2.0, 12.0), sample_time=0.004)


# --------------------------------------------------------------------------- ordinary flights
def test_an_ordinary_flight_says_so_lists_every_loop_and_what_to_fly(flights, tmp_path):
    out = ddtune("tune", flights / "hover" / "hover.ulg", "--json", home=tmp_path / "h")
    assert out.returncode == 1
    failed = json.loads(out.stdout)["failed"][0]
    assert failed["reason"].startswith("ordinary flight: no experiment found")
    assert set(failed["loops"]) == {"roll-attitude", "pitch-attitude", "yaw-attitude", "x-position", "y-position"}
    for needed in ("MC_AT_START", "SDLOG_PROFILE 25", "PRBS", "±5°"):
        assert needed in failed["reason"]
    text = ddtune("tune", flights / "hover" / "hover.ulg", home=tmp_path / "h").stderr
    lines = text.splitlines()
    assert lines[0].endswith("not tuned: ordinary flight: no experiment found (nothing in the log excites a loop pair)")
    assert [line.split(":")[0].strip() for line in lines[1:6]] == list(failed["loops"])
    assert lines[6].startswith("  to tune this aircraft, fly one experiment per loop pair")
    assert "give the window" not in text


def test_a_fixed_wing_log_is_refused_by_its_vehicle_type(flights, tmp_path):
    out = ddtune("tune", flights / "plane" / "plane.ulg", "--json", home=tmp_path / "h")
    failed = json.loads(out.stdout)["failed"][0]
    assert out.returncode == 1 and failed["reason"].startswith("not a multirotor: the log's MAV_TYPE 1 is a fixed wing")
    assert failed["loops"] == {} and "window" not in failed["reason"]


def test_an_old_log_without_the_rate_derivative_is_told_the_firmware_not_a_logging_bit(tmp_path):
    log = shared_data("ulog") / "auterion_v1.8_sitl_6ba1abc7.ulg"
    out = ddtune("tune", log, "--aircraft", "sitl-1", "--json", home=tmp_path / "h")
    failed = json.loads(out.stdout)["failed"][0]
    why = failed["loops"]["pitch-attitude"]
    assert "older firmware logs none" in why and "HIGH_RATE" not in why and "give the window" not in json.dumps(failed)


# --------------------------------------------------------------------------- seeing what happened
def test_runs_show_and_export_say_what_happened(flights, tmp_path):
    home = tmp_path / "home"
    spec = tmp_path / "fast.toml"
    spec.write_text(
        '[[experiment]]\nloop = "pitch-attitude"\n[experiment.tuning]\n'
        "inner.reference = { wn = 60.0, zeta = 0.3 }\nouter.reference = { wn = 50.0, zeta = 0.3 }\n"
    )
    steps = flights / "steps" / "inflight-rate-setpoint.ulg"
    assert ddtune("tune", steps, "--spec", spec, home=home).returncode == 0
    assert ddtune("tune", flights / "torque" / "inflight-torque.ulg", home=home).returncode == 0
    listed = json.loads(ddtune("runs", "--json", home=home).stdout)
    assert sorted(r["status"] for r in listed) == ["recommended", "uncertified"]
    assert all(r["reason"] and r["wn_inner"] for r in listed)
    table = ddtune("runs", "--status", "uncertified", home=home).stdout
    rows = [line for line in table.splitlines() if line[:4].strip().isdigit()]
    assert len(rows) == 1 and " uncertified " in rows[0] and "60/50" in rows[0]
    run_id = next(r["run"] for r in listed if r["status"] == "uncertified")
    shown = ddtune("show", run_id, home=home).stdout
    assert "certificate inner: uncertified; band " in shown and "reference inner: ω_n 60 rad/s" in shown
    document = json.loads(ddtune("show", run_id, "--json", home=home).stdout)
    assert isinstance(document["artefacts"], dict) and document["artefacts"]["certificates"]["inner"]["band"]
    refused = ddtune("export", run_id, home=home)
    assert refused.returncode == 2 and "is 'uncertified', not 'recommended'" in refused.stderr
    forced = ddtune("export", run_id, "--force", "--out", tmp_path / "f.params", home=home)
    assert forced.returncode == 0 and forced.stdout.startswith(f"wrote {tmp_path / 'f.params'}: run {run_id}, ")
    assert (
        f"# NOT RECOMMENDED: run {run_id} is 'uncertified', exported with --force"
        in (tmp_path / "f.params").read_text()
    )
    log_id = document["log_id"]
    again = ddtune("tune", log_id[:7], "--spec", spec, "--json", home=home)  # a unique prefix, as git takes
    assert again.returncode == 0 and json.loads(again.stdout)["runs"][0]["run_id"] == run_id


def test_an_unchanged_log_returns_its_stored_runs_without_tuning_again(flights, tmp_path):
    home, log = tmp_path / "home", flights / "torque" / "inflight-torque.ulg"
    first = json.loads(ddtune("tune", log, "--json", home=home).stdout)
    (survey,) = (home / "lake" / "logs").glob("*/survey-*.json")  # the experiments found once, kept
    found_at = survey.stat().st_mtime_ns
    second = json.loads(ddtune("tune", log, "--json", home=home).stdout)
    assert second == first  # the same runs, read back from the store (benchmarks/cli_startup.py times it)
    assert survey.stat().st_mtime_ns == found_at and consistent(home)["tuning_run"] == 1


# --------------------------------------------------------------------------- ddtune sql
def test_sql_refuses_extensions_names_the_statement_and_shows_empty_results(flights, tmp_path):
    home = tmp_path / "home"
    assert ddtune("ingest", flights / "torque" / "inflight-torque.ulg", home=home).returncode == 0
    scan = ddtune("sql", f"SELECT * FROM sqlite_scan('{home / 'store.db'}', 'gain')", home=home)
    assert scan.returncode == 2 and "automatically install" not in scan.stderr
    install = ddtune("sql", "INSTALL httpfs", home=home)
    assert install.returncode == 2 and "(got INSTALL)" in install.stderr
    empty = ddtune("sql", "SELECT parameter, value FROM gain", home=home)
    assert empty.returncode == 0 and empty.stdout.splitlines() == ["parameter value", "0 rows"]
    tables = json.loads(ddtune("sql", "SELECT table_name FROM information_schema.tables", "--json", home=home).stdout)
    names = {t["table_name"] for t in tables}
    assert {"gain", "tuning_run", "log", "run_artefact", "angular_velocity"} <= names
