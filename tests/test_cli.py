"""The ddtune console script as users meet it: the installed entry point, its commands, JSON, exit codes."""

import json
import subprocess

import pytest
from conftest import DDTUNE, RUN_KEYS, ddtune, shared_data

from flows import cli


def test_version_flag(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"ddtune {cli.version()}"


def test_lists_commands(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for name in ("ingest", "tune", "gains", "sql", "export", "demo", "store"):
        assert f"  {name} " in out


def test_json_listing(capsys):
    assert cli.main(["--json", "commands"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["available"]["demo"].startswith("simulate a small fleet") and "report" in data["available"]


def test_planned_command_exits_2_with_a_message(capsys, monkeypatch):
    import flows.arguments

    for module in (cli, flows.arguments):
        monkeypatch.setattr(module, "PLANNED_COMMANDS", {"fly": "fly the aircraft itself"})
    assert cli.main(["fly"]) == 2
    assert "not available yet" in capsys.readouterr().err


def test_console_script_is_installed():
    out = subprocess.run([str(DDTUNE), "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("ddtune ")


def _ddtune(*args, env_home):
    return ddtune(*args, home=env_home)


@pytest.mark.slow
def test_store_commands_end_to_end(tmp_path):
    from datetime import UTC, datetime

    from conftest import run_record

    from store import open_engine
    from store.export import parse_qgc
    from store.writes import GainRecord, LogRecord, record_log, record_run

    up = _ddtune("store", "upgrade", "--json", env_home=tmp_path)
    assert up.returncode == 0 and json.loads(up.stdout)["after"] == "0006"
    engine = open_engine(f"sqlite:///{tmp_path / 'store.db'}")
    record_log(engine, LogRecord("a" * 64, "AC-1", datetime(2026, 1, 1, tzinfo=UTC), aircraft_name="Alpha"))
    run = record_run(engine, run_record("a" * 64, (GainRecord("pitch-rate", "MC_PITCHRATE_P", 0.09, 0.15),)))
    engine.dispose()
    gains = _ddtune("gains", "--aircraft", "Alpha", "--json", env_home=tmp_path)
    assert gains.returncode == 0 and json.loads(gains.stdout)[0]["value"] == 0.09
    csv = _ddtune("gains", "--format", "csv", env_home=tmp_path)
    assert csv.stdout.splitlines()[0] == "time,aircraft,configuration,loop,parameter,value,run,status"
    out = tmp_path / "g.parquet"
    assert (
        _ddtune("gains", "--format", "parquet", "--out", str(out), env_home=tmp_path).returncode == 0 and out.exists()
    )
    sql = _ddtune("sql", "SELECT count(*) AS n FROM gain", "--json", env_home=tmp_path)
    assert json.loads(sql.stdout) == [{"n": 1}]
    refused = _ddtune("sql", "DELETE FROM gain", env_home=tmp_path)
    assert refused.returncode == 2 and "only SELECT" in refused.stderr
    params = tmp_path / "tuned.params"
    assert _ddtune("export", str(run), "--format", "qgc", "--out", str(params), env_home=tmp_path).returncode == 0
    assert parse_qgc(params.read_text()) == {"MC_PITCHRATE_P": pytest.approx(0.09, rel=1e-7)}
    bad = _ddtune("gains", "--aircraft", "Alfa", env_home=tmp_path)
    assert bad.returncode == 2 and "close matches: Alpha" in bad.stderr
    since = _ddtune("gains", "--since", "yesterday", "--json", env_home=tmp_path)
    assert since.returncode == 2 and "YYYY-MM-DD" in json.loads(since.stdout)["error"]


@pytest.mark.slow
def test_ingest_command(tmp_path):
    data = shared_data("ulog")
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a log at all")
    ok = _ddtune("ingest", str(data / "auterion_v1.9_esc_status_log.ulg"), str(bad), "--json", env_home=tmp_path)
    assert ok.returncode == 1
    report = json.loads(ok.stdout)
    assert (
        report["ingested"][0]["aircraft_id"].startswith("uuid-") and "not a ULog file" in report["failed"][0]["reason"]
    )
    again = _ddtune("ingest", str(data / "auterion_v1.9_esc_status_log.ulg"), "--json", env_home=tmp_path)
    assert again.returncode == 0 and json.loads(again.stdout)["ingested"][0]["already_ingested"] is True
    sitl = _ddtune("ingest", str(data / "auterion_v1.8_sitl_6ba1abc7.ulg"), env_home=tmp_path)
    assert sitl.returncode == 1 and "--aircraft" in sitl.stderr
    named = _ddtune("ingest", str(data / "auterion_v1.8_sitl_6ba1abc7.ulg"), "--aircraft", "sitl-1", env_home=tmp_path)
    assert named.returncode == 0 and "aircraft sitl-1" in named.stdout
    rows = _ddtune("sql", "SELECT count(*) AS n FROM log", "--json", env_home=tmp_path)
    assert json.loads(rows.stdout) == [{"n": 2}]
    lake_rows = _ddtune("sql", "SELECT count(DISTINCT log_id) AS n FROM attitude", "--json", env_home=tmp_path)
    assert json.loads(lake_rows.stdout) == [{"n": 2}]
    quarantined = _ddtune("sql", "SELECT count(*) AS n FROM quarantine", "--json", env_home=tmp_path)
    assert json.loads(quarantined.stdout) == [{"n": 2}]  # the bad file, and the SITL log before it had an id


@pytest.mark.slow
def test_ingest_command_takes_bags(tmp_path):
    bag = shared_data("mcap") / "evo_nav2_turtlebot.mcap"
    anonymous = _ddtune("ingest", str(bag), env_home=tmp_path)
    assert anonymous.returncode == 1 and "--aircraft" in anonymous.stderr
    named = _ddtune("ingest", str(bag), "--aircraft", "turtlebot", "--json", env_home=tmp_path)
    assert named.returncode == 0 and json.loads(named.stdout)["ingested"][0]["groups"] == ["mocap_pose"]
    rows = _ddtune("sql", "SELECT count(*) AS n FROM mocap_pose WHERE source = '/odom'", "--json", env_home=tmp_path)
    assert json.loads(rows.stdout) == [{"n": 2639}]


@pytest.mark.slow
def test_simulate_then_ingest_with_pairing(tmp_path):
    sim = _ddtune(
        "simulate", "position-open-loop", "--out", str(tmp_path / "sim"), "--duration", "8", "--json", env_home=tmp_path
    )
    assert sim.returncode == 0, sim.stderr
    written = json.loads(sim.stdout)
    assert written["mocap_offset_s"] == pytest.approx(0.0373)
    paired = _ddtune("ingest", written["mcap"], "--pair-with", written["ulog"], "--json", env_home=tmp_path)
    assert paired.returncode == 0, paired.stderr
    report = json.loads(paired.stdout)["ingested"][0]
    assert report["aircraft_id"].startswith("uuid-")  # taken from the flight log it was paired with
    assert abs(report["paired"]["offset_s"] - 0.0373) < 1e-3
    flight_id = report["paired"]["flight_log_id"]
    rows = _ddtune(
        "sql", f"SELECT count(*) AS n FROM mocap_pose WHERE log_id = '{flight_id}'", "--json", env_home=tmp_path
    )
    assert json.loads(rows.stdout)[0]["n"] > 900  # the aligned poses live with the flight log
    up = _ddtune("ingest", written["mcap"], "--pair-with", flight_id, "--up", "y", env_home=tmp_path)
    assert up.returncode == 1 and "--up applies to CSV takes" in up.stderr
    unknown = _ddtune("ingest", written["mcap"], "--pair-with", "0123456789abcdef", env_home=tmp_path)
    assert unknown.returncode == 2 and "no log '0123456789abcdef' in the lake" in unknown.stderr


@pytest.mark.slow
def test_simulate_usage_errors(tmp_path):
    assert _ddtune("simulate", "no-such-scenario", "--out", str(tmp_path), env_home=tmp_path).returncode == 2
    bad = _ddtune("simulate", "inflight-torque", "--out", str(tmp_path), "--duration", "-1", env_home=tmp_path)
    assert bad.returncode == 2 and "must be > 0" in bad.stderr


def test_ingest_reads_a_vicon_take_z_up_unless_told(tmp_path):
    import numpy as np
    from test_ingest_vicon import MARKERS, _nexus

    src = _nexus(tmp_path / "take.csv", np.zeros(10))
    done = _ddtune(
        "ingest", str(src), "--aircraft", "quad-1", "--json", "--lake", str(tmp_path / "lake"), env_home=tmp_path
    )
    assert done.returncode == 0, done.stderr
    rows = _ddtune(
        "sql", "SELECT min(z) AS z FROM mocap_pose", "--json", "--lake", str(tmp_path / "lake"), env_home=tmp_path
    )
    # Nexus labs are Z-up: the take's height 0.5 m (+ the constellation's) is NED z = −(0.5 + c_z)
    assert json.loads(rows.stdout)[0]["z"] == pytest.approx(-(0.5 + 0.09 + MARKERS.mean(axis=0)[2]), abs=1e-6)


@pytest.mark.slow
def test_tune_json_carries_the_documented_keys_and_export_refuses_what_is_not_recommended(tmp_path):
    """simulate → ddtune tune (ingests, finds the experiment, tunes, stores) → ddtune export, all through the CLI."""
    sim = _ddtune("simulate", "inflight-torque", "--out", str(tmp_path / "sim"), "--duration", "30", env_home=tmp_path)
    assert sim.returncode == 0, sim.stderr
    out = _ddtune("tune", str(tmp_path / "sim" / "inflight-torque.ulg"), "--json", env_home=tmp_path)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert set(result) == {"runs", "failed"} and result["failed"] == []
    (run,) = result["runs"]
    keys = RUN_KEYS
    assert keys <= set(run) and (run["loop"], run["kind"], run["status"]) == (
        "pitch-attitude",
        "closed-loop-input",
        "recommended",
    )
    assert run["previous"]["MC_PITCHRATE_P"] == pytest.approx(0.06)
    params = tmp_path / "tuned.params"
    done = _ddtune("export", str(run["run_id"]), "--out", str(params), env_home=tmp_path)
    assert done.returncode == 0 and "MC_PITCHRATE_P" in params.read_text()
    bad_vehicle = _ddtune("export", str(run["run_id"]), "--vehicle-id", "300", env_home=tmp_path)
    assert bad_vehicle.returncode == 2 and "1 to 255" in bad_vehicle.stderr


def test_usage_errors_exit_2_naming_the_argument(tmp_path):
    missing = _ddtune("tune", env_home=tmp_path)
    assert missing.returncode == 2 and "LOG" in missing.stderr
    unknown = _ddtune("tune", "x.ulg", "--specc", "y.toml", env_home=tmp_path)
    assert unknown.returncode == 2 and "--specc" in unknown.stderr
    nothing = _ddtune("tune", str(tmp_path / "missing.ulg"), "--json", env_home=tmp_path)
    assert nothing.returncode == 1 and "no such file" in json.loads(nothing.stdout)["failed"][0]["reason"]
    empty = tmp_path / "empty"
    empty.mkdir()
    none = _ddtune("ingest", str(empty), env_home=tmp_path)
    assert none.returncode == 1 and "no logs" in none.stderr


@pytest.mark.slow
def test_a_bad_spec_names_its_key_path(tmp_path):
    sim = _ddtune("simulate", "testbed-open-loop", "--out", str(tmp_path), "--duration", "6", env_home=tmp_path)
    assert sim.returncode == 0
    (tmp_path / "ddtune.toml").write_text('[[experiment]]\nloop = "pitch-attitude"\nwindow = [5, 1]\n')
    out = _ddtune("tune", str(tmp_path / "testbed-open-loop.ulg"), "--json", env_home=tmp_path)
    assert out.returncode == 1
    assert "experiment[0].window: must be [start, end]" in json.loads(out.stdout)["failed"][0]["reason"]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("sql", "SELECT nope FROM log"), "Binder Error"),
        (("sql", "SELECT * FROM no_such_table"), "Catalog Error"),
        (("sql", "SELEC 1"), "syntax error"),
        (("sql", "SELECT * FROM read_csv('/etc/passwd')"), "Permission Error"),
        (("simulate", "inflight-torque", "--out", "/etc/passwd"), "exists and is not a folder"),
        (("simulate", "inflight-torque", "--out", "sim", "--seed", "-1"), "--seed -1: must be a whole number >= 0"),
        (("--store", "notaurl", "gains"), "'notaurl' is not a store URL"),
        (("--store", "bogus://x", "gains"), "'bogus://x' is not a store URL"),
        (("--store", "sqlite:////nonexistent/dir/store.db", "gains"), "/nonexistent/dir does not exist"),
        (("gains", "--status", "bogus"), "unknown status 'bogus'"),
    ],
    ids=[
        "binder",
        "catalog",
        "syntax",
        "permission",
        "out-file",
        "seed",
        "not-a-url",
        "no-driver",
        "no-folder",
        "status",
    ],
)
@pytest.mark.slow
def test_errors_are_one_line_never_a_traceback(tmp_path, args, expected):
    out = _ddtune(*args, env_home=tmp_path)
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert expected.lower() in out.stderr.lower() and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    as_json = _ddtune(*args, "--json", env_home=tmp_path)
    assert expected.lower() in json.loads(as_json.stdout)["error"].lower()


def test_a_missing_postgres_database_is_a_message(tmp_path):
    from conftest import POSTGRES_URL

    url = POSTGRES_URL.rsplit("/", 1)[0] + "/ddtune_no_such_database"
    out = _ddtune("--store", url, "gains", env_home=tmp_path)
    if "Connection refused" in out.stderr:
        pytest.skip("no PostgreSQL server here")
    assert out.returncode == 2 and "cannot open the store" in out.stderr and "Traceback" not in out.stderr


def test_an_empty_gains_query_says_so(tmp_path):
    out = _ddtune("gains", env_home=tmp_path)
    assert out.returncode == 0 and out.stdout == "" and "Empty DataFrame" not in out.stdout
    assert out.stderr.strip() == (
        "no gains match (filters: --status recommended); `ddtune runs` lists every run and why it ended so"
    )
    unknown = _ddtune("gains", "--aircraft", "Alpha", env_home=tmp_path)
    assert unknown.returncode == 2 and "the store has 0 aircraft" in unknown.stderr  # not "aircrafts"


@pytest.mark.slow
def test_a_closed_pipe_ends_quietly(tmp_path):
    sim = _ddtune("simulate", "testbed-open-loop", "--out", str(tmp_path / "s"), "--duration", "2", env_home=tmp_path)
    assert sim.returncode == 0
    assert _ddtune("ingest", str(tmp_path / "s"), env_home=tmp_path).returncode == 0
    import os

    env = {**os.environ, "DDTUNE_HOME": str(tmp_path)}
    done = subprocess.run(
        f"'{DDTUNE}' sql 'SELECT * FROM angular_velocity' | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
        env=env,
    )
    assert len(done.stdout) == 10  # the query had thousands of rows to print
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


@pytest.mark.slow
def test_a_simulated_folder_ingests_in_one_command(tmp_path):
    """ddtune simulate writes a flight and its bag; ingesting the folder pairs the bag with the flight by name."""
    sim = _ddtune(
        "simulate", "position-open-loop", "--out", str(tmp_path / "sim"), "--duration", "8", env_home=tmp_path
    )
    assert sim.returncode == 0
    out = _ddtune("ingest", str(tmp_path / "sim"), "--json", env_home=tmp_path)
    assert out.returncode == 0, out.stderr
    done = json.loads(out.stdout)["ingested"]
    assert [d["format"] for d in done] == ["ulog", "mcap"]
    assert done[1]["paired"]["flight_log_id"] == done[0]["log_id"] and done[1]["aircraft_id"] == done[0]["aircraft_id"]


def test_the_text_line_says_what_is_damaged_and_what_was_guessed(tmp_path):
    log = shared_data("ulog") / "pyulog_sample.ulg"  # no time_ref_utc or GPS time; logger dropouts
    out = _ddtune("ingest", str(log), "--aircraft", "sample", env_home=tmp_path)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert "start time guessed from the file's modification time" in line
    assert "damaged: 4 dropouts" in line and line.count(str(log)) == 1


def test_an_unexpected_error_is_one_line_and_its_trace_is_kept(tmp_path, monkeypatch, capsys):
    def boom(args, settings):
        raise RuntimeError("a bug")

    monkeypatch.setitem(cli._COMMANDS, "gains", boom)
    assert cli.main(["gains", "--home", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("ddtune gains: unexpected RuntimeError: a bug; the full trace is in ") and "\n" not in err
    (trace,) = (tmp_path / "logs").glob("error-*.txt")
    assert "Traceback" in trace.read_text() and "a bug" in trace.read_text()


@pytest.mark.parametrize(
    ("flag", "expected"), [((), "fast"), (("--decoder", "fast"), "fast"), (("--decoder", "pyulog"), "pyulog")]
)
def test_ingest_says_which_reader_read_each_log(tmp_path, flag, expected):
    from simulate.ulog_writer import Topic, write_ulog

    baro = Topic(
        "sensor_baro",
        [("uint64_t", "timestamp"), ("float", "pressure")],
        {"timestamp": [1000, 2000], "pressure": [1013.25, 1013.0]},
    )
    log = write_ulog(tmp_path / "small.ulg", [baro])  # small: auto reads it with the fast path all the same
    out = _ddtune("ingest", str(log), "--aircraft", "x", "--json", *flag, env_home=tmp_path / "home")
    assert out.returncode == 0, out.stderr
    assert [d["decoder"] for d in json.loads(out.stdout)["ingested"]] == [expected]


def test_a_lake_in_object_storage_is_reached_only_by_the_commands_that_use_it(tmp_path, capsys):
    """A bucket that is not there: refused in one line where the lake is read or written, not for store queries."""
    import uuid

    from flows.cli import main

    lake = f"memory://missing-{uuid.uuid4().hex}/lake"
    home = ["--home", str(tmp_path / "home"), "--lake", lake]
    assert main(["gains", "--json", *home]) == 0
    assert main(["runs", "--json", *home]) == 0
    capsys.readouterr()
    assert main(["sql", "SELECT 1 AS one", *home]) == 2
    bucket = lake.split("/")[2]
    assert capsys.readouterr().err.strip() == (
        f"ddtune sql: --lake {lake}: no such bucket '{bucket}', or not one the credentials in use can see"
    )
