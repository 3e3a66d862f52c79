"""`ddtune retune` through the installed command: only logs after the watermark, drift flagged per configuration."""

from __future__ import annotations

import json
import shutil
from datetime import UTC, datetime
from pathlib import Path

import pytest
import sqlalchemy as sa
from conftest import consistent, ddtune, home_store

from simulate.logs import write_scenario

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
