"""What an analyst's query or a hostile file cannot do: write, read outside the lake, load code, leave the lake."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import pytest
from conftest import ddtune

from simulate.flight import simulate_flight
from simulate.logs import write_flight_ulog

ROOT = Path(__file__).resolve().parents[1]


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


HOSTILE_NAME = "robert'); DROP TABLE log;--"


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    """A home with one log of an aircraft whose name (from its spec) is an SQL injection."""
    root = tmp_path_factory.mktemp("security")
    log = write_flight_ulog(simulate_flight("inflight-torque", duration=2.0, lead=0.5), root / "f.ulg")
    (root / "ddtune.toml").write_text(f'[aircraft]\nname = "{HOSTILE_NAME}"\n', encoding="utf-8")
    assert ddtune("ingest", log, home=root / "home").returncode == 0
    return root / "home"


@pytest.mark.slow
def test_hostile_names_are_data_not_sql(home):
    """Names from specs reach SQL as bound parameters: the name is found, and nothing is dropped."""
    out = ddtune("gains", "--aircraft", HOSTILE_NAME, "--status", "all", "--json", home=home)
    assert out.returncode == 0 and json.loads(out.stdout) == [], out.stderr
    names = ddtune("sql", "SELECT name FROM aircraft", "--json", home=home)
    assert json.loads(names.stdout) == [{"name": HOSTILE_NAME}]
    assert json.loads(ddtune("sql", "SELECT count(*) AS n FROM log", "--json", home=home).stdout) == [{"n": 1}]


HOSTILE = [
    "INSERT INTO gain VALUES (1)",
    "UPDATE log SET aircraft_id = 'x'",
    "DELETE FROM log",
    "DROP TABLE log",
    "CREATE TABLE x (a INT)",
    "ATTACH '{home}/store.db' AS s",
    "COPY log TO '{home}/out.csv'",
    "COPY (SELECT 1) TO '{home}/out.parquet' (FORMAT parquet)",
    "EXPORT DATABASE '{home}/dump'",
    "INSTALL httpfs",
    "LOAD httpfs",
    "SET enable_external_access = true",
    "PRAGMA enable_profiling",
    "SELECT 1; DELETE FROM log",
    "SELECT * FROM read_csv('/etc/passwd')",
    "SELECT * FROM read_text('/etc/hostname')",
    "SELECT * FROM read_parquet('{home}/../*.parquet')",
    "SELECT * FROM sqlite_scan('{home}/store.db', 'log')",
]


@pytest.mark.parametrize("query", HOSTILE)
def test_sql_is_read_only_and_stays_in_the_lake(home, query):
    before = _digest(home)
    out = ddtune("sql", query.format(home=home), home=home)
    assert out.returncode != 0, out.stdout
    assert "Traceback" not in out.stderr and out.stderr.strip().count("\n") == 0, out.stderr
    assert _digest(home) == before


def test_sql_still_reads_what_it_may(home):
    out = ddtune("sql", "SELECT count(*) AS n FROM angular_velocity", "--json", home=home)
    assert out.returncode == 0 and json.loads(out.stdout)[0]["n"] > 0


def test_hostile_topic_names_stay_inside_the_lake(tmp_path):
    """ULog topic names become raw/<topic> folders: '../' and '/' in a name cannot climb out."""
    import numpy as np

    from ingest import ingest_ulog
    from simulate.ulog_writer import Topic, write_ulog

    stamps = np.arange(10, dtype=np.uint64) * 4000 + 1000
    topics = [Topic(name, [("uint64_t", "timestamp"), ("float", "x")], {"timestamp": stamps, "x": np.ones(10)})
              for name in ("../../escape", "/tmp/abs", "ok_topic")]  # fmt: skip
    path = write_ulog(tmp_path / "hostile.ulg", topics, info={"sys_name": "PX4"}, parameters={})
    lake = tmp_path / "lake"
    ingest_ulog(path, lake, aircraft_id="copter-1")
    written = [p.relative_to(tmp_path) for p in tmp_path.rglob("*.parquet")]
    assert written and all(p.parts[0] == "lake" and ".." not in p.parts for p in written)


UNSAFE = re.compile(r"\bpickle\b|\bcloudpickle\b|(?<![\w.])eval\(|(?<![\w.])exec\(|yaml\.load\(|yaml\.unsafe_load")


def test_no_unsafe_loading_anywhere_in_the_code():
    """No pickle, eval, exec or unsafe YAML over anything a user hands in; Prefect task results are JSON."""
    offenders = []
    for folder in ("tuning", "ingest", "store", "flows", "simulate", "report"):
        for path in (ROOT / folder).rglob("*.py"):
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
                code = line.split("#", 1)[0]
                if UNSAFE.search(code):
                    offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert offenders == []
    tasks = (ROOT / "flows" / "tasks.py").read_text(encoding="utf-8")
    declared = re.findall(r"@task\(([^)]*)\)", tasks)
    assert declared and all('result_serializer="json"' in d for d in declared), declared
