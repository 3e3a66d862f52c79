"""Store writes: idempotent on natural keys, one transaction, and safe under concurrent processes."""

import json
import subprocess
import sys
from datetime import UTC, datetime

import pytest
import sqlalchemy as sa
from conftest import run_record

from store import open_engine
from store.schema import tables
from store.writes import (
    ConfigurationRecord,
    GainRecord,
    LogRecord,
    record_log,
    record_quarantine,
    record_run,
)

T0 = datetime(2026, 3, 1, tzinfo=UTC)


def _count(engine, name):
    with engine.connect() as conn:
        return conn.execute(sa.select(sa.func.count()).select_from(tables[name])).scalar_one()


def _log(sha, aircraft="AC1", fingerprint="cfg-a"):
    return LogRecord(
        sha,
        aircraft,
        T0,
        "time_ref_utc",
        aircraft_name=f"name-{aircraft}",
        configuration=ConfigurationRecord(fingerprint, {"mass_kg": 1.2}, T0),
        px4_version="v1.14.0",
    )


def _run(sha, spec, status="recommended"):
    gains = (GainRecord("pitch-rate", "MC_PITCHRATE_P", 0.09, 0.15), GainRecord("pitch-rate", "MC_PITCHRATE_I", 0.2))
    return run_record(sha, gains, spec, status, metrics={"J_MR": 0.0076})


def test_idempotent_on_natural_keys(store_url):
    engine = open_engine(store_url)
    a = record_log(engine, _log("a" * 64))
    assert record_log(engine, _log("a" * 64)) == a
    r1 = record_run(engine, _run("a" * 64, {"wn": 56}))
    assert record_run(engine, _run("a" * 64, {"wn": 56})) == r1  # same dataset, spec and code: the same run
    r2 = record_run(engine, _run("a" * 64, {"wn": 60}))
    assert r2 != r1
    assert [
        _count(engine, n) for n in ("aircraft", "configuration", "log", "dataset", "tuning_run", "gain", "metric")
    ] == [1, 1, 1, 1, 2, 4, 2]
    record_quarantine(engine, "/logs/bad.ulg", "b" * 64, "not a ULog file")
    record_quarantine(engine, "/logs/bad.ulg", "b" * 64, "not a ULog file")
    assert _count(engine, "quarantine") == 1
    engine.dispose()


def test_a_failed_write_leaves_nothing_behind(store_url):
    engine = open_engine(store_url)
    with pytest.raises(LookupError, match="ingest it first"):
        record_run(engine, _run("c" * 64, {"wn": 56}))
    with pytest.raises(ValueError, match="status must be one of"):
        record_run(engine, _run("a" * 64, {"wn": 56}, status="great"))
    assert _count(engine, "dataset") == 0 and _count(engine, "tuning_run") == 0
    engine.dispose()


def test_configuration_valid_from_is_the_earliest_log(store_url):
    engine = open_engine(store_url)
    later = LogRecord(
        "d" * 64, "AC1", T0, configuration=ConfigurationRecord("cfg-a", {}, datetime(2026, 5, 1, tzinfo=UTC))
    )
    earlier = LogRecord(
        "e" * 64, "AC1", T0, configuration=ConfigurationRecord("cfg-a", {}, datetime(2026, 1, 1, tzinfo=UTC))
    )
    record_log(engine, later)
    record_log(engine, earlier)
    with engine.connect() as conn:
        valid_from = conn.execute(sa.select(tables["configuration"].c.valid_from)).scalar_one()
    assert valid_from.replace(tzinfo=UTC) == datetime(2026, 1, 1, tzinfo=UTC)
    engine.dispose()


_WORKER = """
import json, sys
from datetime import UTC, datetime
from store import open_engine
from store.writes import ConfigurationRecord, GainRecord, LogRecord, RunRecord, record_log, record_run
url, me = sys.argv[1], int(sys.argv[2])
engine = open_engine(url)
t0 = datetime(2026, 3, 1, tzinfo=UTC)
shared = "f" * 64
for sha in (shared, f"{me:064d}"):
    record_log(engine, LogRecord(sha, "AC1", t0, configuration=ConfigurationRecord("cfg", {"mass_kg": 1}, t0)))
gains = tuple(GainRecord("pitch-rate", f"P{k}", 0.1 * k) for k in range(10))
for k in range(5):  # the same five runs in every process, then five of its own
    record_run(engine, RunRecord(shared, "pitch-attitude", "open-loop", (0.0, 60.0), 0.004, "vrft", {"k": k},
                                 "0.1.0", "recommended", gains=gains))
    record_run(engine, RunRecord(f"{me:064d}", "pitch-attitude", "open-loop", (0.0, 60.0), 0.004, "vrft",
                                 {"k": k}, "0.1.0", "recommended", gains=gains))
print(json.dumps({"ok": me}))
"""


@pytest.mark.slow
def test_concurrent_processes_neither_lose_nor_duplicate(store_url):
    engine = open_engine(store_url)  # created once, before the writers start
    n = 4
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _WORKER, store_url, str(i + 1)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(n)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, err
        assert json.loads(out)["ok"] > 0
    assert _count(engine, "log") == 1 + n
    assert _count(engine, "dataset") == 1 + n
    assert _count(engine, "tuning_run") == 5 * (1 + n)
    assert _count(engine, "gain") == 10 * 5 * (1 + n)
    assert _count(engine, "aircraft") == 1 and _count(engine, "configuration") == 1
    engine.dispose()


def test_bulk_writes_match_single_writes_and_are_idempotent(store_url):
    from store.writes import record_logs, record_runs

    engine = open_engine(store_url)
    logs = [_log(f"{i:064d}", aircraft=f"AC{i % 3}", fingerprint=f"cfg-{i % 2}") for i in range(10)]
    runs = [_run(f"{i:064d}", {"wn": w}) for i in range(10) for w in (50, 56)]
    for _ in range(2):  # the second pass writes nothing
        record_logs(engine, logs, batch=4)
        record_runs(engine, runs, batch=7)
    names = ("aircraft", "configuration", "log", "dataset", "tuning_run", "gain", "metric")
    assert [_count(engine, n) for n in names] == [3, 6, 10, 10, 20, 40, 20]
    record_run(engine, _run(f"{3:064d}", {"wn": 56}))  # the single path agrees: nothing new
    assert _count(engine, "tuning_run") == 20
    with pytest.raises(LookupError, match="ingest it first"):
        record_runs(engine, [_run("9" * 64, {"wn": 1})])
    engine.dispose()


def _contents(engine):
    """Every stored row of the log-side tables, minus surrogate keys and write times."""
    out = {}
    skip = {"id", "created_at", "ingested_at", "configuration_id"}
    with engine.connect() as conn:
        for name in ("aircraft", "configuration", "log"):
            rows = conn.execute(sa.select(tables[name])).mappings().all()
            out[name] = sorted(
                json.dumps({k: str(v) for k, v in r.items() if k not in skip}, sort_keys=True) for r in rows
            )
    return out


def test_bulk_and_single_log_writes_store_the_same_rows(tmp_path):
    """record_logs and record_log share one row builder per table: renamed aircraft, valid_from moving back."""
    records = [
        LogRecord(
            "f" * 64,
            "AC1",
            T0,
            aircraft_name="Alpha",
            configuration=ConfigurationRecord("cfg-a", {"payload": "none"}, datetime(2026, 5, 1, tzinfo=UTC)),
        ),
        LogRecord(
            "1" * 64,
            "AC1",
            T0,
            aircraft_name="Alpha II",  # the aircraft renamed
            configuration=ConfigurationRecord("cfg-a", {"payload": "none"}, datetime(2026, 1, 1, tzinfo=UTC)),
        ),
        LogRecord("2" * 64, "AC2", T0, quality={"truncated": True}),
    ]
    single = open_engine(f"sqlite:///{tmp_path / 'single.db'}")
    for r in records:
        record_log(single, r)
    bulk = open_engine(f"sqlite:///{tmp_path / 'bulk.db'}")
    from store.writes import record_logs

    record_logs(bulk, records[:1])
    record_logs(bulk, records[1:])
    assert _contents(single) == _contents(bulk)
    assert any('"name": "Alpha II"' in row for row in _contents(bulk)["aircraft"])
    assert any("2026-01-01" in row for row in _contents(bulk)["configuration"])
    single.dispose()
    bulk.dispose()


def test_a_quarantined_input_is_resolved_once_it_ingests(store_url, tmp_path):
    from store.writes import resolve_quarantine

    engine = open_engine(store_url)
    record_quarantine(engine, "relative/sitl.ulg", "9" * 64, "the log has no sys_uuid")
    assert resolve_quarantine(engine, "9" * 64) is True
    assert resolve_quarantine(engine, "9" * 64) is False  # once
    with engine.connect() as conn:
        row = conn.execute(sa.select(tables["quarantine"])).mappings().one()
    assert row["resolved_at"] is not None and row["path"].startswith("/") and row["path"].endswith("relative/sitl.ulg")
    engine.dispose()


def test_bulk_writes_of_many_rows_keep_every_value_and_write_nothing_twice(store_url, monkeypatch):
    """Hundreds of rows per table: on PostgreSQL the COPY path (a staging table, then ON CONFLICT DO NOTHING)."""
    import store.writes
    from store.writes import record_logs, record_runs

    staged = []
    copy_to_stage = store.writes._copy_to_stage
    monkeypatch.setattr(store.writes, "_copy_to_stage", lambda conn, table, rows: (
        staged.append(table.name), copy_to_stage(conn, table, rows))[1])  # fmt: skip
    engine = open_engine(store_url)
    logs = [
        LogRecord(f"{i:064x}", f"AC{i % 7}", T0, "gps", configuration=ConfigurationRecord(
            f"cfg-{i % 7}-{i % 3}", {"payload": i % 3, "name": "it's \"quoted\"\ttab"}, T0), quality={"gaps": [i, 0.5]})
        for i in range(300)
    ]  # fmt: skip
    runs = [run_record(f"{i:064x}", (GainRecord("pitch-rate", "MC_PITCHRATE_P", 0.001 * i, None),), {"wn": i % 5},
                       "recommended", metrics={"J_MR": i / 7}) for i in range(300)]  # fmt: skip
    for _ in range(2):
        record_logs(engine, logs, batch=1000)
        record_runs(engine, runs, batch=1000)
    names = ("aircraft", "configuration", "log", "dataset", "tuning_run", "gain", "metric")
    assert [_count(engine, n) for n in names] == [7, 21, 300, 300, 300, 300, 300]
    moved = [LogRecord(r.sha256, r.aircraft_id, T0, "gps", configuration=ConfigurationRecord(
        "cfg-new", {"payload": 9}, T0)) for r in logs[:250]]  # fmt: skip
    record_logs(engine, moved)  # a log registered again with another configuration takes it
    with engine.connect() as conn:
        quality = conn.execute(sa.select(tables["log"].c.quality).where(tables["log"].c.sha256 == f"{299:064x}"))
        attributes = conn.execute(sa.select(tables["configuration"].c.attributes).where(
            tables["configuration"].c.fingerprint == "cfg-3-0")).scalar_one()  # fmt: skip
        follows = conn.execute(sa.text(
            "SELECT count(*) FROM log l JOIN configuration c ON l.configuration_id = c.id"
            " WHERE c.fingerprint = 'cfg-new'")).scalar_one()  # fmt: skip
        total = conn.execute(sa.text("SELECT sum(value) FROM gain")).scalar_one()
        j = conn.execute(sa.text("SELECT max(value) FROM metric WHERE name = 'J_MR'")).scalar_one()
    assert quality.scalar_one() == {"gaps": [299, 0.5]}
    assert attributes == {"payload": 0, "name": 'it\'s "quoted"\ttab'}
    assert follows == 250 and total == pytest.approx(0.001 * sum(range(300))) and j == pytest.approx(299 / 7)
    if store_url.startswith("postgresql"):  # every table with ≥ 200 new rows went through COPY
        assert set(staged) == {"log", "dataset", "tuning_run", "gain", "metric"}
    else:
        assert staged == []
    engine.dispose()


def test_field_checks_are_kept_once_per_run_log_and_loop(store_url):
    from store.queries import field_checks
    from store.writes import FieldCheckRecord, record_field_checks

    engine = open_engine(store_url)
    record_log(engine, _log("a" * 64))
    record_log(engine, _log("b" * 64))
    run = record_run(engine, _run("a" * 64, {"wn": 56}))
    first = FieldCheckRecord(run, "b" * 64, "pitch-rate", "delivered", "within 5 %", 0.05, 120, {"step": {"dt": 0.004}})
    record_field_checks(engine, [first, FieldCheckRecord(run, "b" * 64, "pitch-attitude", "deviates", "x", 0.3, 90)])
    record_field_checks(engine, [FieldCheckRecord(run, "b" * 64, "pitch-rate", "deviates", "again", 0.4, 10)])
    stored = field_checks(engine, run)
    assert [(c["loop"], c["verdict"], c["matching_error"], c["log_id"]) for c in stored] == [
        ("pitch-rate", "delivered", 0.05, "b" * 16), ("pitch-attitude", "deviates", 0.3, "b" * 16)
    ]  # fmt: skip
    assert stored[0]["metrics"] == {"step": {"dt": 0.004}} and field_checks(engine, run + 1) == []
    with pytest.raises(LookupError, match="ingest it first"):
        record_field_checks(engine, [FieldCheckRecord(run, "c" * 64, "pitch-rate", "delivered", "", None, 0)])
    engine.dispose()


@pytest.mark.slow
def test_a_store_locked_past_the_busy_timeout_fails_in_seconds_and_writes_nothing(tmp_path, monkeypatch):
    """Another process holds the SQLite store's write lock: with DDTUNE_SQLITE_BUSY_TIMEOUT=0.2 a write gives up
    after its retries (seconds, not minutes), leaves no row, and succeeds once the lock is gone."""
    import sqlite3
    import time
    from datetime import UTC, datetime

    import sqlalchemy as sa
    from conftest import sqlite_locked

    from store import open_engine
    from store.writes import LogRecord, record_log

    monkeypatch.setenv("DDTUNE_SQLITE_BUSY_TIMEOUT", "0.2")
    url = f"sqlite:///{tmp_path / 'store.db'}"
    engine = open_engine(url)
    with sqlite_locked(tmp_path / "store.db"):
        started = time.perf_counter()
        with pytest.raises(sa.exc.OperationalError, match="locked"):
            record_log(engine, LogRecord("c" * 64, "AC-9", datetime(2026, 1, 1, tzinfo=UTC), lake_path="logs/x"))
        assert time.perf_counter() - started < 20
    with sqlite3.connect(tmp_path / "store.db") as c:
        assert c.execute("SELECT count(*) FROM log").fetchone() == (0,)
    record_log(engine, LogRecord("c" * 64, "AC-9", datetime(2026, 1, 1, tzinfo=UTC), lake_path="logs/x"))
    with sqlite3.connect(tmp_path / "store.db") as c:
        assert c.execute("SELECT count(*) FROM log").fetchone() == (1,)


def test_the_busy_timeout_setting_is_checked(monkeypatch):
    from store.engine import StoreSchemaError, sqlite_busy_timeout

    monkeypatch.setenv("DDTUNE_SQLITE_BUSY_TIMEOUT", "soon")
    with pytest.raises(StoreSchemaError, match="DDTUNE_SQLITE_BUSY_TIMEOUT='soon': give seconds"):
        sqlite_busy_timeout()
    monkeypatch.setenv("DDTUNE_SQLITE_BUSY_TIMEOUT", "1.5")
    assert sqlite_busy_timeout() == 1.5
