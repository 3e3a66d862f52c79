"""Speed benchmark: bulk inserts and the four analyst queries of the results store, SQLite and PostgreSQL.

Fills a fresh store with a fleet — 1,000 aircraft × 100 retunes × 20 gains (2 million gain rows,
100,000 logs, datasets and runs; five configurations per aircraft) — with the bulk writers
(store.writes.record_logs / record_runs), then times gains_over_time (one aircraft, one
parameter), latest_recommended (one aircraft), drift (one aircraft, one parameter) and
fleet_summary (one parameter across the fleet), median of several runs, and ``ddtune sql`` on a
one-table query against one naming every table (before the sql change every query copied every
table into DuckDB, so the second is what a one-table query used to cost). The indexes that make
them fast: log(aircraft_id, start_utc), gain(parameter, run_id), and the natural-key unique
indexes dataset(log_id, …), tuning_run(dataset_id, …), gain(run_id, …) that the joins walk.

Reproduce:  python benchmarks/store_queries.py                      (full size, both back ends)
            python benchmarks/store_queries.py --scale 0.1          (a tenth of the aircraft)
            python benchmarks/store_queries.py --backend sqlite
PostgreSQL: DDTUNE_TEST_POSTGRES_URL (default postgresql+psycopg://postgres@127.0.0.1:5432/test); the
benchmark works in a schema of its own and drops it afterwards.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta

import sqlalchemy as sa

from store import open_engine
from store.queries import drift, fleet_summary, gains_over_time, latest_recommended
from store.schema import metadata
from store.sql import run_sql
from store.writes import ConfigurationRecord, GainRecord, LogRecord, RunRecord, record_logs, record_runs

RETUNES, GAINS, CONFIGS = 100, 20, 5
_EVERY_TABLE = "SELECT " + " + ".join(f"(SELECT count(*) FROM {t.name})" for t in metadata.sorted_tables)
PARAMS = [f"MC_P{k:02d}" for k in range(GAINS)]


def _fleet(n_aircraft: int):
    t0 = datetime(2025, 1, 1, tzinfo=UTC)
    logs, runs = [], []
    for a in range(n_aircraft):
        for k in range(RETUNES):
            sha = f"{a:08d}{k:08d}".ljust(64, "0")
            c = k * CONFIGS // RETUNES
            start = t0 + timedelta(days=k, hours=a % 24)
            logs.append(
                LogRecord(
                    sha,
                    f"AC{a:05d}",
                    start,
                    "time_ref_utc",
                    f"aircraft {a}",
                    ConfigurationRecord(f"cfg{a:05d}-{c}", {"payload": c, "firmware": "v1.14"}, start),
                )
            )
            gains = tuple(GainRecord("pitch-rate", p, 0.1 + 0.001 * k + 0.0001 * j, 0.15) for j, p in enumerate(PARAMS))
            runs.append(
                RunRecord(
                    sha,
                    "pitch-attitude",
                    "open-loop",
                    (5.0, 65.0),
                    0.004,
                    "vrft",
                    {"wn": 56},
                    "0.1.0",
                    "recommended",
                    gains=gains,
                )
            )
    return logs, runs


def _time(fn, repeats: int = 5) -> float:
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def bench(url: str, n_aircraft: int) -> dict:
    engine = open_engine(url)
    logs, runs = _fleet(n_aircraft)
    t = time.perf_counter()
    record_logs(engine, logs)
    record_runs(engine, runs)
    insert_s = time.perf_counter() - t
    n_gains = len(runs) * GAINS
    aircraft = f"AC{n_aircraft // 2:05d}"
    out = {
        "gain rows": n_gains,
        "insert s": insert_s,
        "gain rows/s": n_gains / insert_s,
        "gains_over_time ms": 1e3 * _time(lambda: gains_over_time(engine, aircraft=aircraft, parameter="MC_P07")),
        "latest_recommended ms": 1e3 * _time(lambda: latest_recommended(engine, aircraft=aircraft)),
        "drift ms": 1e3 * _time(lambda: drift(engine, aircraft, "MC_P07")),
        "fleet_summary ms": 1e3 * _time(lambda: fleet_summary(engine, "MC_P07"), repeats=3),
        # analyst SQL copies only the tables a query names; naming every table is what each query cost before
        "sql one table ms": 1e3 * _time(lambda: run_sql(engine, "SELECT count(*) FROM aircraft"), repeats=3),
        "sql every table ms": 1e3 * _time(lambda: run_sql(engine, _EVERY_TABLE), repeats=1),
    }
    engine.dispose()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", type=float, default=1.0, help="fraction of the 1,000 aircraft")
    parser.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both")
    args = parser.parse_args()
    n = max(1, round(1000 * args.scale))
    print(__doc__.split("\n\n")[0])
    print(f"\nfleet: {n} aircraft × {RETUNES} retunes × {GAINS} gains = {n * RETUNES * GAINS:,} gain rows\n")
    results = {}
    if args.backend in ("sqlite", "both"):
        with tempfile.TemporaryDirectory() as d:
            results["SQLite"] = bench(f"sqlite:///{d}/store.db", n)
    if args.backend in ("postgresql", "both"):
        base = os.environ.get("DDTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
        schema = f"bench_{uuid.uuid4().hex[:8]}"
        admin = sa.create_engine(base)
        with admin.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
        try:
            sep = "&" if "?" in base else "?"
            results["PostgreSQL"] = bench(f"{base}{sep}options=-csearch_path%3D{schema}", n)
        finally:
            with admin.begin() as conn:
                conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
            admin.dispose()
    keys = list(next(iter(results.values())))
    print(f"{'':<24}" + "".join(f"{name:>14}" for name in results))
    for k in keys:
        print(
            f"{k:<24}"
            + "".join(f"{r[k]:>14,.1f}" if isinstance(r[k], float) else f"{r[k]:>14,}" for r in results.values())
        )
    if len(results) == 2:
        s, p = results["SQLite"], results["PostgreSQL"]
        print(
            f"\nratios PostgreSQL / SQLite: insert rate {p['gain rows/s'] / s['gain rows/s']:.2f}, "
            + ", ".join(f"{k.split()[0]} {p[k] / s[k]:.2f}" for k in keys if k.endswith("ms"))
        )


if __name__ == "__main__":
    main()
