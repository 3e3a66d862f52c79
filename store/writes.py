"""Idempotent writes on natural keys, one transaction each: logs, datasets, runs with gains and metrics."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite

from .engine import retrying
from .schema import RUN_STATUSES, aircraft, configuration, dataset, gain, log, metric, quarantine, tuning_run

__all__ = [
    "ConfigurationRecord",
    "GainRecord",
    "LogRecord",
    "RunRecord",
    "record_log",
    "record_quarantine",
    "record_run",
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
    vehicle: str | None = None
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


def spec_hash(spec: Mapping[str, object]) -> str:
    """sha256 of the spec's canonical JSON (sorted keys): the run's spec identity."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


def _insert_ignore(conn: sa.Connection, table: sa.Table, values: Mapping[str, object], keys: Iterable[str]) -> None:
    dialect = conn.dialect.name
    if dialect == "postgresql":
        stmt = postgresql.insert(table).values(**values).on_conflict_do_nothing(index_elements=list(keys))
    elif dialect == "sqlite":
        stmt = sqlite.insert(table).values(**values).on_conflict_do_nothing(index_elements=list(keys))
    else:  # pragma: no cover - the store supports SQLite and PostgreSQL
        raise RuntimeError(f"unsupported database {dialect!r}: use SQLite or PostgreSQL")
    conn.execute(stmt)


def _id_of(conn: sa.Connection, table: sa.Table, where: Mapping[str, object]) -> int | str:
    row = conn.execute(sa.select(table.c.id).where(*(table.c[k] == v for k, v in where.items()))).first()
    if row is None:  # pragma: no cover - the insert above guarantees the row
        raise RuntimeError(f"row vanished from {table.name}: {dict(where)}")
    return row[0]


def _upsert_log(conn: sa.Connection, rec: LogRecord) -> int:
    _insert_ignore(conn, aircraft, {"id": rec.aircraft_id, "name": rec.aircraft_name, "created_at": _now()}, ["id"])
    if rec.aircraft_name is not None:
        conn.execute(sa.update(aircraft).where(aircraft.c.id == rec.aircraft_id).values(name=rec.aircraft_name))
    config_id = None
    if rec.configuration is not None:
        c = rec.configuration
        key = {"aircraft_id": rec.aircraft_id, "fingerprint": c.fingerprint}
        _insert_ignore(conn, configuration, {**key, "attributes": dict(c.attributes), "valid_from": c.valid_from}, key)
        config_id = _id_of(conn, configuration, key)
        # valid_from is the earliest log that flew this configuration
        conn.execute(
            sa.update(configuration)
            .where(configuration.c.id == config_id, configuration.c.valid_from > c.valid_from)
            .values(valid_from=c.valid_from)
        )
    _insert_ignore(
        conn,
        log,
        {
            "sha256": rec.sha256,
            "lake_path": rec.lake_path,
            "aircraft_id": rec.aircraft_id,
            "configuration_id": config_id,
            "px4_version": rec.px4_version,
            "vehicle": rec.vehicle,
            "start_utc": rec.start_utc,
            "start_utc_source": rec.start_utc_source,
            "quality": dict(rec.quality),
            "ingested_at": _now(),
        },
        ["sha256"],
    )
    return int(_id_of(conn, log, {"sha256": rec.sha256}))


def record_log(engine: sa.Engine, rec: LogRecord) -> int:
    """Register a log with its aircraft and configuration in one transaction; returns the log's row id.

    Writing the same sha256 again is a no-op (the first registration wins).
    """

    def work() -> int:
        with engine.begin() as conn:
            return _upsert_log(conn, rec)

    return retrying(work)


def record_run(engine: sa.Engine, run: RunRecord) -> int:
    """Store a run with its dataset, gains and metrics in one transaction; returns the run's id.

    Idempotent on (dataset, spec hash, code version): a re-run of the same spec and code returns
    the existing run and writes nothing. The log must already be registered (:func:`record_log`).
    """
    if run.status not in RUN_STATUSES:
        raise ValueError(f"status must be one of {', '.join(RUN_STATUSES)}; got {run.status!r}")

    def work() -> int:
        with engine.begin() as conn:
            row = conn.execute(sa.select(log.c.id).where(log.c.sha256 == run.log_sha256)).first()
            if row is None:
                raise LookupError(f"no log with sha256 {run.log_sha256} in the store: ingest it first")
            dkey = {
                "log_id": row[0],
                "loop": run.loop,
                "kind": run.kind,
                "window_start": float(run.window[0]),
                "window_end": float(run.window[1]),
                "sample_time": float(run.sample_time),
            }
            _insert_ignore(conn, dataset, dkey, list(dkey))
            dataset_id = _id_of(conn, dataset, dkey)
            rkey = {"dataset_id": dataset_id, "spec_hash": spec_hash(run.spec), "code_version": run.code_version}
            now = _now()
            _insert_ignore(
                conn,
                tuning_run,
                {
                    **rkey,
                    "method": run.method,
                    "spec": dict(run.spec),
                    "status": run.status,
                    "reason": run.reason,
                    "started_at": run.started_at or now,
                    "finished_at": run.finished_at or now,
                },
                list(rkey),
            )
            run_id = int(_id_of(conn, tuning_run, rkey))
            for g in run.gains:
                _insert_ignore(
                    conn,
                    gain,
                    {
                        "run_id": run_id,
                        "loop": g.loop,
                        "parameter": g.parameter,
                        "value": float(g.value),
                        "log_value": g.log_value,
                    },
                    ["run_id", "loop", "parameter"],
                )
            for name, value in run.metrics.items():
                _insert_ignore(
                    conn, metric, {"run_id": run_id, "name": name, "value": float(value)}, ["run_id", "name"]
                )
            return run_id

    return retrying(work)


def record_quarantine(engine: sa.Engine, path: str, sha256: str, error: str) -> None:
    """Remember an input that could not be processed, and why (once per sha256)."""

    def work() -> None:
        with engine.begin() as conn:
            _insert_ignore(
                conn, quarantine, {"path": path, "sha256": sha256, "error": error, "created_at": _now()}, ["sha256"]
            )

    retrying(work)
