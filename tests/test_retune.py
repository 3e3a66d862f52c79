"""`ddtune retune` through the installed command: only logs after the watermark, drift flagged per configuration."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from datetime import UTC, datetime
from pathlib import Path

import pytest
import sqlalchemy as sa
from conftest import DDTUNE, consistent, ddtune, home_store

from simulate.logs import write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

AIRCRAFT = "uuid-" + "c3" * 12


@pytest.fixture(scope="module")
def days(tmp_path_factory) -> Path:
    """One aircraft's input-excited flights on three days; on the third it carries a camera (a new configuration)."""
    root = tmp_path_factory.mktemp("days")
    for day, seed in ((1, 31), (2, 32), (3, 33)):
        start = datetime(2026, 6, day, 12, tzinfo=UTC)
        options = {"seed": seed, "duration": 30.0, "sys_uuid": "c3" * 12, "start_utc": start}
        write_scenario("inflight-torque", root / f"day{day}", **options)
    (root / "day3" / "ddtune.toml").write_text('[aircraft]\nattributes = { payload = "camera" }\n')
    return root


def _retune(home: Path, *options: str) -> tuple[int, dict]:
    out = ddtune("retune", "--json", *options, home=home)
    assert "Traceback" not in out.stderr, out.stderr
    return out.returncode, json.loads(out.stdout)


def test_each_retune_tunes_only_what_arrived_and_flags_drift_within_one_configuration(days, tmp_path):
    home, incoming = tmp_path / "home", tmp_path / "incoming"
    home.mkdir()
    (home / "ddtune.toml").write_text(f'[retune]\nsource = "{incoming}"\n')  # where the fleet's logs arrive
    incoming.mkdir()
    shutil.copytree(days / "day1", incoming / "day1")
    rc, first = _retune(home)
    assert rc == 0 and len(first["runs"]) == 1 and first["drift"] == []  # nothing earlier to compare with
    assert first["watermarks"] == {AIRCRAFT: "2026-06-01T12:00:00+00:00"}

    shutil.copytree(days / "day2", incoming / "day2")
    (incoming / "day2" / "ddtune.toml").write_text("[drift]\nthreshold = 0.1\n")  # the spec's, no option given
    rc, second = _retune(home)
    assert rc == 0 and [r["log_id"] for r in second["runs"]] != [first["runs"][0]["log_id"]]
    assert len(second["runs"]) == 1 and second["watermarks"] == {AIRCRAFT: "2026-06-02T12:00:00+00:00"}
    assert second["left"] == [
        {"log_id": first["runs"][0]["log_id"], "aircraft": AIRCRAFT,
         "reason": "not newer than the watermark 2026-06-01T12:00:00+00:00"}
    ]  # fmt: skip
    before, after = first["runs"][0]["gains"], second["runs"][0]["gains"]
    moved = {p: (after[p] - before[p]) / abs(before[p]) for p in after}
    assert {d["parameter"] for d in second["drift"]} == {p for p, c in moved.items() if abs(c) > 0.1} != set()
    for d in second["drift"]:
        assert d["previous_run"] == first["runs"][0]["run_id"] and d["change"] == pytest.approx(moved[d["parameter"]])
    engine = home_store(home)
    with engine.connect() as conn:  # every compared gain's relative change is a metric of the new run
        query = sa.text("SELECT name, value FROM metric WHERE run_id = :r AND name LIKE 'drift_%'")
        stored = dict(conn.execute(query, {"r": second["runs"][0]["run_id"]}).all())
    engine.dispose()
    assert stored == pytest.approx({f"drift_{p}": c for p, c in moved.items()})

    shutil.copytree(days / "day3", incoming / "day3")
    rc, third = _retune(home, "--drift-threshold", "0.0001")
    assert rc == 0 and len(third["runs"]) == 1 and third["drift"] == []  # a new configuration: a new baseline
    rc, again = _retune(home)
    assert rc == 0 and again["runs"] == [] and len(again["left"]) == 3 and again["watermarks"] == third["watermarks"]
    assert consistent(home) == {"logs": 3, "dataset": 3, "tuning_run": 3}


def test_retune_without_a_source_or_with_bad_options_says_what_to_give(tmp_path):
    home = tmp_path / "home"
    out = ddtune("retune", home=home)
    assert out.returncode == 2 and "--from DIR, or [retune] source in" in out.stderr and "Traceback" not in out.stderr
    for options, message in (
        (("--from", str(tmp_path / "none")), "none: not a folder"),
        (("--from", str(tmp_path), "--drift-threshold", "0"), "--drift-threshold 0: must be > 0"),
        (("--from", str(tmp_path), "--since", "June"), "June"),
    ):
        out = ddtune("retune", *options, home=home)
        assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr


def _start(home: Path, *options: str) -> subprocess.Popen:
    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    return subprocess.Popen(
        [str(DDTUNE), "retune", "--json", *options], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )


def _finish(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0 and "Traceback" not in err, err[-2000:]
    return json.loads(out)


def test_two_retunes_of_one_aircraft_run_one_after_the_other(days, tmp_path):
    home, incoming = tmp_path / "home", tmp_path / "incoming"
    for day in ("day1", "day2"):
        shutil.copytree(days / day, incoming / day)
    ddtune("ingest", incoming, home=home)  # both start from the same lake: only the tuning could interleave
    first, second = (_start(home, "--from", str(incoming)) for _ in range(2))
    results = [_finish(first), _finish(second)]
    # the one that waited read the watermark the other moved: it tunes nothing again
    assert sorted(len(r["runs"]) for r in results) == [0, 2]
    waited = next(r for r in results if not r["runs"])
    assert [x["reason"] for x in waited["left"]] == ["not newer than the watermark 2026-06-02T12:00:00+00:00"] * 2
    assert consistent(home) == {"logs": 2, "dataset": 2, "tuning_run": 2}


def test_retunes_of_two_aircraft_both_tune(days, tmp_path):
    home, incoming = tmp_path / "home", tmp_path / "incoming"
    shutil.copytree(days / "day1", incoming / "day1")
    other = {"seed": 41, "duration": 30.0, "sys_uuid": "d4" * 12, "start_utc": datetime(2026, 6, 1, 13, tzinfo=UTC)}
    write_scenario("inflight-torque", incoming / "other", **other)
    ddtune("ingest", incoming, home=home)
    procs = [_start(home, "--from", str(incoming), "--aircraft", a) for a in (AIRCRAFT, "uuid-" + "d4" * 12)]
    results = [_finish(p) for p in procs]
    assert [len(r["runs"]) for r in results] == [1, 1]
    engine = home_store(home)
    with engine.connect() as conn:
        marks = dict(conn.execute(sa.text("SELECT aircraft_id, last_log_start_utc FROM watermark")).all())
    engine.dispose()
    assert sorted(marks) == [AIRCRAFT, "uuid-" + "d4" * 12]  # each retune moved its own aircraft's
