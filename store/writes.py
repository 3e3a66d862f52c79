"""Idempotent writes on natural keys, one transaction each: logs, datasets, runs with gains and metrics."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime

import sqlalchemy as sa

from .engine import retrying
from .schema import (
    RUN_STATUSES,
    aircraft,
    configuration,
    dataset,
    field_check,
    gain,
    log,
    metric,
    quarantine,
    run_artefact,
    tuning_run,
    watermark,
)

__all__ = [
    "ConfigurationRecord",
    "FieldCheckRecord",
    "GainRecord",
    "LogRecord",
    "RunRecord",
    "canonical_digest",
    "record_field_checks",
    "record_log",
    "record_logs",
    "record_quarantine",
    "record_retune",
    "record_run",
    "record_runs",
    "refresh_statistics",
    "resolve_quarantine",
    "spec_hash",
]


def _now() -> datetime:
    return datetime.now(UTC)


@dataclass(frozen=True)
class ConfigurationRecord:
    """An aircraft configuration: its fingerprint (computed by ingest), attributes, and when it began."""

    fingerprint: str
    attributes: Mapping[str, object]
    valid_from: datetime


@dataclass(frozen=True)
class LogRecord:
    """A log as ingest registers it; ``sha256`` is its identity forever."""

    sha256: str
    aircraft_id: str
    start_utc: datetime | None = None
    start_utc_source: str | None = None
    aircraft_name: str | None = None
    configuration: ConfigurationRecord | None = None
    lake_path: str | None = None
    px4_version: str | None = None
    format: str | None = None  # the file format: ulog, mcap, motive-csv, vicon-csv
    quality: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class GainRecord:
    """A tuned PX4 parameter, and the value the log flew with (None when unknown)."""

    loop: str
    parameter: str
    value: float
    log_value: float | None = None


@dataclass(frozen=True)
class RunRecord:
    """One tuning run of one dataset; identity (dataset, spec hash, code version)."""

    log_sha256: str
    loop: str
    kind: str
    window: tuple[float, float]
    sample_time: float
    method: str
    spec: Mapping[str, object]
    code_version: str
    status: str
    reason: str | None = None
    gains: tuple[GainRecord, ...] = ()
    metrics: Mapping[str, float] = field(default_factory=dict)
    started_at: datetime | None = None
    finished_at: datetime | None = None
    artefacts: Mapping[str, object] | None = None  # JSON: warnings, certificates, models, search trace


def canonical_digest(value: object) -> str:
    """sha256 of ``value``'s canonical JSON (sorted keys, anything else as its text): ddtune's one digest."""
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def spec_hash(spec: Mapping[str, object]) -> str:
    """The run's spec identity: the :func:`canonical_digest` of the spec."""
    return canonical_digest(spec)


def _insert(conn: sa.Connection):
    """The connection's dialect's INSERT (with ON CONFLICT), imported on use: importing the
    PostgreSQL dialect (asyncio with it) cost every SQLite command ≈ 35 ms of start-up."""
    dialect = conn.dialect.name
    if dialect == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    elif dialect == "sqlite":
        from sqlalchemy.dialects.sqlite import insert
    else:  # pragma: no cover - the store supports SQLite and PostgreSQL
        raise RuntimeError(f"unsupported database {dialect!r}: use SQLite or PostgreSQL")
    return insert


def _insert_ignore(conn: sa.Connection, table: sa.Table, values: Mapping[str, object], keys: Iterable[str]) -> None:
    conn.execute(_insert(conn)(table).values(**values).on_conflict_do_nothing(index_elements=list(keys)))


def _id_of(conn: sa.Connection, table: sa.Table, where: Mapping[str, object]) -> int | str:
    row = conn.execute(sa.select(table.c.id).where(*(table.c[k] == v for k, v in where.items()))).first()
    if row is None:  # pragma: no cover - the insert above guarantees the row
        raise RuntimeError(f"row vanished from {table.name}: {dict(where)}")
    return row[0]


def _aircraft_row(rec: LogRecord, now: datetime) -> dict:
    return {"id": rec.aircraft_id, "name": rec.aircraft_name, "created_at": now}


def _configuration_row(rec: LogRecord) -> dict:
    c = rec.configuration
    assert c is not None
    return {
        "aircraft_id": rec.aircraft_id,
        "fingerprint": c.fingerprint,
        "attributes": dict(c.attributes),
        "valid_from": c.valid_from,
    }


def _log_row(rec: LogRecord, configuration_id: int | None, now: datetime) -> dict:
    return {
        "sha256": rec.sha256,
        "log_id": rec.sha256[:16],
        "lake_path": rec.lake_path,
        "aircraft_id": rec.aircraft_id,
        "configuration_id": configuration_id,
        "px4_version": rec.px4_version,
        "format": rec.format,
        "start_utc": rec.start_utc,
        "start_utc_source": rec.start_utc_source,
        "quality": dict(rec.quality),
        "ingested_at": now,
    }


def _name_aircraft(conn: sa.Connection, records: Iterable[LogRecord]) -> None:
    """A given name replaces the stored one (names may change; the id never does)."""
    for aid, name in {r.aircraft_id: r.aircraft_name for r in records if r.aircraft_name is not None}.items():
        conn.execute(sa.update(aircraft).where(aircraft.c.id == aid).values(name=name))


def _earliest_valid_from(conn: sa.Connection, records: Iterable[LogRecord]) -> None:
    """valid_from is the earliest log that flew the configuration, whatever order logs arrive in."""
    earliest: dict[tuple[str, str], datetime] = {}
    for r in records:
        if r.configuration is not None:
            key = (r.aircraft_id, r.configuration.fingerprint)
            earliest[key] = min(earliest.get(key, r.configuration.valid_from), r.configuration.valid_from)
    for (aid, fp), when in earliest.items():
        conn.execute(
            sa.update(configuration)
            .where(configuration.c.aircraft_id == aid, configuration.c.fingerprint == fp)
            .where(configuration.c.valid_from > when)
            .values(valid_from=when)
        )


def _upsert_log(conn: sa.Connection, rec: LogRecord) -> int:
    now = _now()
    _insert_ignore(conn, aircraft, _aircraft_row(rec, now), ["id"])
    _name_aircraft(conn, [rec])
    config_id = None
    if rec.configuration is not None:
        key = {"aircraft_id": rec.aircraft_id, "fingerprint": rec.configuration.fingerprint}
        _insert_ignore(conn, configuration, _configuration_row(rec), key)
        config_id = _id_of(conn, configuration, key)
        _earliest_valid_from(conn, [rec])
    _insert_ignore(conn, log, _log_row(rec, config_id, now), ["sha256"])
    _follow_configuration(conn, [(rec.sha256, config_id)])
    return int(_id_of(conn, log, {"sha256": rec.sha256}))


def _follow_configuration(conn: sa.Connection, pairs: Iterable[tuple[str, int | None]]) -> None:
    """A log registered again with another configuration takes it (its attributes were given later).

    Everything else about a log is fixed by its bytes; the configuration is what the user says
    the aircraft carried, and the latest word wins.
    """
    pairs = [(sha, config_id) for sha, config_id in pairs if config_id is not None]
    if _copies(conn, pairs):  # one UPDATE … FROM the staged pairs
        stage, _ = _copy_to_stage(conn, log, [{"sha256": s, "configuration_id": c} for s, c in pairs])
        conn.exec_driver_sql(
            f"UPDATE log SET configuration_id = s.configuration_id FROM {stage} s WHERE log.sha256 = s.sha256"
            " AND log.configuration_id IS DISTINCT FROM s.configuration_id"
        )
        return
    by_configuration: dict[int, list[str]] = {}
    for sha, config_id in pairs:
        if config_id is not None:
            by_configuration.setdefault(config_id, []).append(sha)
    for config_id, shas in by_configuration.items():  # one statement per configuration, not per log
        for start in range(0, len(shas), 500):  # bounded IN lists
            conn.execute(
                sa.update(log)
                .where(
                    log.c.sha256.in_(shas[start : start + 500]),
                    sa.or_(log.c.configuration_id.is_(None), log.c.configuration_id != config_id),
                )
                .values(configuration_id=config_id)
            )


def record_log(engine: sa.Engine, rec: LogRecord) -> int:
    """Register a log with its aircraft and configuration in one transaction; returns the log's row id.

    Writing the same sha256 again changes nothing but the configuration, when it differs (the
    attributes were given after the first ingest).
    """

    def work() -> int:
        with engine.begin() as conn:
            return _upsert_log(conn, rec)

    return retrying(work)


def record_run(engine: sa.Engine, run: RunRecord) -> int:
    """Store a run with its dataset, gains and metrics in one transaction; returns the run's id.

    Idempotent on (dataset, spec hash, code version): a re-run of the same spec and code returns
    the existing run and writes nothing. The log must already be registered (:func:`record_log`).
    The same rows as :func:`record_runs` writes, by the same code.
    """
    _check_statuses([run])

    def work() -> int:
        with engine.begin() as conn:
            return _write_runs(conn, [run])[0]

    return retrying(work)


# Below this many rows a PostgreSQL COPY's staging table costs more than it saves (a run's gains: ≈ 20 rows).
_COPY_FROM = 200
_staged = iter(range(1 << 62))  # staging tables' names, unique within a session


def _insert_many(conn: sa.Connection, table: sa.Table, rows: list[dict], keys: list[str]) -> None:
    """INSERT … ON CONFLICT DO NOTHING of ``rows``; on PostgreSQL, many rows go through COPY and a staging table."""
    if not rows:
        return
    if _copies(conn, rows):
        _copy_insert_ignore(conn, table, rows, keys)
        return
    conn.execute(_insert(conn)(table).on_conflict_do_nothing(index_elements=keys), rows)


def _copy_insert_ignore(conn: sa.Connection, table: sa.Table, rows: list[dict], keys: list[str]) -> None:
    """COPY ``rows`` into a staging table, then INSERT … SELECT … ON CONFLICT DO NOTHING.

    insertmanyvalues sends the rows as bound parameters of many-row INSERTs; COPY streams them in
    PostgreSQL's own format (``benchmarks/store_queries.py``: the bulk writers ≈ 3× faster with it).
    """
    stage, names = _copy_to_stage(conn, table, rows)
    conflict = ", ".join(f'"{k}"' for k in keys)
    conn.exec_driver_sql(
        f'INSERT INTO "{table.name}" ({names}) SELECT {names} FROM {stage} ON CONFLICT ({conflict}) DO NOTHING'
    )


def _copy_to_stage(conn: sa.Connection, table: sa.Table, rows: list[dict]) -> tuple[str, str]:
    """(a temporary table dropped at commit holding ``rows`` in ``table``'s column types, its column list)."""
    columns = list(rows[0])
    json_columns = {c for c in columns if isinstance(table.c[c].type, sa.JSON)}
    stage = f"ddtune_stage_{next(_staged)}"
    names = ", ".join(f'"{c}"' for c in columns)  # column names come from the schema, never from data
    conn.exec_driver_sql(
        f'CREATE TEMPORARY TABLE {stage} ON COMMIT DROP AS SELECT {names} FROM "{table.name}" WITH NO DATA'
    )
    cursor = conn.connection.driver_connection.cursor()
    with cursor.copy(f"COPY {stage} ({names}) FROM STDIN") as copy:
        for row in rows:
            copy.write_row([json.dumps(row[c]) if c in json_columns else row[c] for c in columns])
    return stage, names


def _copies(conn: sa.Connection, rows: list) -> bool:
    """Whether ``rows`` go to PostgreSQL through COPY (many of them, on psycopg)."""
    return conn.dialect.name == "postgresql" and conn.dialect.driver == "psycopg" and len(rows) >= _COPY_FROM


def record_logs(engine: sa.Engine, records: list[LogRecord], batch: int = 2000) -> None:
    """Bulk :func:`record_log`: one transaction per ``batch`` logs, the same rows and rules (for backfills)."""
    for start in range(0, len(records), batch):
        chunk = records[start : start + batch]

        def work(chunk=chunk) -> None:
            with engine.begin() as conn:
                now = _now()
                _insert_many(
                    conn, aircraft, [_aircraft_row(r, now) for r in {r.aircraft_id: r for r in chunk}.values()], ["id"]
                )
                _name_aircraft(conn, chunk)
                configs = {
                    (r.aircraft_id, r.configuration.fingerprint): r for r in chunk if r.configuration is not None
                }
                rows = [_configuration_row(r) for r in configs.values()]
                _insert_many(conn, configuration, rows, ["aircraft_id", "fingerprint"])
                _earliest_valid_from(conn, chunk)
                ids = {}
                if configs:
                    aircraft_ids = sorted({a for a, _ in configs})
                    for cid, a, f in conn.execute(
                        sa.select(configuration.c.id, configuration.c.aircraft_id, configuration.c.fingerprint).where(
                            configuration.c.aircraft_id.in_(aircraft_ids)
                        )
                    ):
                        ids[(a, f)] = cid
                rows = [
                    _log_row(r, ids.get((r.aircraft_id, r.configuration.fingerprint)) if r.configuration else None, now)
                    for r in chunk
                ]
                _insert_many(conn, log, rows, ["sha256"])
                _follow_configuration(conn, [(row["sha256"], row["configuration_id"]) for row in rows])

        retrying(work)


def record_runs(engine: sa.Engine, runs: list[RunRecord], batch: int = 1000) -> None:
    """Bulk :func:`record_run`: one transaction per ``batch`` runs, same rows and idempotency (for backfills)."""
    _check_statuses(runs)
    for start in range(0, len(runs), batch):
        chunk = runs[start : start + batch]

        def work(chunk=chunk) -> None:
            with engine.begin() as conn:
                _write_runs(conn, chunk)

        retrying(work)
    refresh_statistics(engine)


def _check_statuses(runs: list[RunRecord]) -> None:
    for run in runs:
        if run.status not in RUN_STATUSES:
            raise ValueError(f"status must be one of {', '.join(RUN_STATUSES)}; got {run.status!r}")


def _log_ids(conn: sa.Connection, shas: Iterable[str]) -> dict[str, int]:
    """{sha256: the log's row id} for logs the store has; LookupError naming the first it does not."""
    wanted = sorted(set(shas))
    ids = dict(conn.execute(sa.select(log.c.sha256, log.c.id).where(log.c.sha256.in_(wanted))).all())
    missing = [s for s in wanted if s not in ids]
    if missing:
        raise LookupError(f"no log with sha256 {missing[0]} in the store: ingest it first")
    return ids


def _write_runs(conn: sa.Connection, chunk: list[RunRecord]) -> list[int]:
    """Datasets, runs, gains, metrics and artefacts of ``chunk`` in the open transaction; the runs' ids."""
    log_ids = _log_ids(conn, {r.log_sha256 for r in chunk})

    def dkey(r: RunRecord) -> tuple:
        return (log_ids[r.log_sha256], r.loop, r.kind, float(r.window[0]), float(r.window[1]), float(r.sample_time))

    names = ["log_id", "loop", "kind", "window_start", "window_end", "sample_time"]
    _insert_many(conn, dataset, [dict(zip(names, k, strict=True)) for k in {dkey(r) for r in chunk}], names)
    dataset_ids = {
        tuple(row[1:]): row[0]
        for row in conn.execute(
            sa.select(dataset.c.id, *(dataset.c[n] for n in names)).where(
                dataset.c.log_id.in_(sorted(set(log_ids.values())))
            )
        )
    }
    now = _now()
    method_width = tuning_run.c.method.type.length  # the column's width, known here only
    rows, keys = [], []
    for r in chunk:
        key = (dataset_ids[dkey(r)], spec_hash(r.spec), r.code_version)
        keys.append(key)
        rows.append(
            {
                "dataset_id": key[0],
                "spec_hash": key[1],
                "code_version": key[2],
                "method": r.method[:method_width],
                "spec": dict(r.spec),
                "status": r.status,
                "reason": r.reason,
                "started_at": r.started_at or now,
                "finished_at": r.finished_at or now,
            }
        )
    _insert_many(conn, tuning_run, rows, ["dataset_id", "spec_hash", "code_version"])
    run_ids = {
        (d, h, v): i
        for i, d, h, v in conn.execute(
            sa.select(
                tuning_run.c.id, tuning_run.c.dataset_id, tuning_run.c.spec_hash, tuning_run.c.code_version
            ).where(tuning_run.c.dataset_id.in_(sorted({k[0] for k in keys})))
        )
    }
    gains_rows, metric_rows, artefact_rows = [], [], []
    for r, key in zip(chunk, keys, strict=True):
        rid = run_ids[key]
        gains_rows += [
            {"run_id": rid, "loop": g.loop, "parameter": g.parameter, "value": float(g.value), "log_value": g.log_value}
            for g in r.gains
        ]
        metric_rows += [{"run_id": rid, "name": n, "value": float(v)} for n, v in r.metrics.items()]
        if r.artefacts is not None:
            artefact_rows.append({"run_id": rid, "document": dict(r.artefacts)})
    _insert_many(conn, gain, gains_rows, ["run_id", "loop", "parameter"])
    _insert_many(conn, metric, metric_rows, ["run_id", "name"])
    _insert_many(conn, run_artefact, artefact_rows, ["run_id"])
    return [int(run_ids[k]) for k in keys]


def refresh_statistics(engine: sa.Engine) -> None:
    """ANALYZE, so that the query planner starts the analysts' joins from the selective index.

    Run after bulk loads (``record_runs`` does): on a fresh 2-million-gain SQLite store it halves
    the latency of the per-aircraft queries.
    """
    with engine.connect() as conn:
        conn.exec_driver_sql("ANALYZE")
        conn.commit()


def record_quarantine(engine: sa.Engine, path: str, sha256: str, error: str) -> None:
    """Remember an input that could not be processed, and why (once per sha256; the path made absolute)."""

    def work() -> None:
        with engine.begin() as conn:
            row = {"path": os.path.abspath(path), "sha256": sha256, "error": error, "created_at": _now()}
            _insert_ignore(conn, quarantine, row, ["sha256"])

    retrying(work)


def resolve_quarantine(engine: sa.Engine, sha256: str) -> bool:
    """Mark a quarantined input resolved (kept, with the time) once the same bytes ingest; True if one was."""

    def work() -> bool:
        with engine.begin() as conn:
            done = conn.execute(
                sa.update(quarantine)
                .where(quarantine.c.sha256 == sha256, quarantine.c.resolved_at.is_(None))
                .values(resolved_at=_now())
            )
            return bool(done.rowcount)

    return retrying(work)


@dataclass(frozen=True)
class FieldCheckRecord:
    """A field check of a run on a later flight (the log by its sha256), one loop."""

    run_id: int
    log_sha256: str
    loop: str
    verdict: str
    reason: str
    matching_error: float | None
    windows_used: int
    metrics: Mapping[str, object] = field(default_factory=dict)


def record_field_checks(engine: sa.Engine, checks: list[FieldCheckRecord]) -> None:
    """Store field checks, one transaction; a (run, log, loop) checked before keeps its first result."""
    if not checks:
        return

    def work() -> None:
        now = _now()
        with engine.begin() as conn:
            ids = _log_ids(conn, {c.log_sha256 for c in checks})
            rows = [
                {
                    "run_id": c.run_id,
                    "log_id": ids[c.log_sha256],
                    "loop": c.loop,
                    "verdict": c.verdict,
                    "reason": c.reason,
                    "matching_error": c.matching_error,
                    "windows_used": c.windows_used,
                    "metrics": dict(c.metrics),
                    "checked_at": now,
                }
                for c in checks
            ]
            _insert_many(conn, field_check, rows, ["run_id", "log_id", "loop"])

    retrying(work)


def record_retune(
    engine: sa.Engine, watermarks: Mapping[str, datetime], run_metrics: Mapping[int, Mapping[str, float]]
) -> None:
    """A retune's closing write, one transaction: each aircraft's watermark and the runs' drift metrics.

    A watermark only moves forward (a retune of older logs leaves it); a metric already stored
    for a run is kept (a re-run writes nothing new).
    """

    def work() -> None:
        now = _now()
        with engine.begin() as conn:
            for run_id, metrics in run_metrics.items():
                for name, value in metrics.items():
                    _insert_ignore(conn, metric, {"run_id": run_id, "name": name, "value": value}, ["run_id", "name"])
            for aircraft_id, last in watermarks.items():
                row = {"aircraft_id": aircraft_id, "last_log_start_utc": last, "updated_at": now}
                stmt = _insert(conn)(watermark).values(**row)
                new, old = stmt.excluded.last_log_start_utc, watermark.c.last_log_start_utc
                forward = sa.case((new > old, new), else_=old)
                conn.execute(
                    stmt.on_conflict_do_update(
                        index_elements=["aircraft_id"], set_={"last_log_start_utc": forward, "updated_at": now}
                    )
                )

    retrying(work)
