"""The results store's tables (SQLAlchemy Core): aircraft, configurations, logs, datasets, runs, gains, metrics,
run artefacts, quarantine, retune watermarks, field checks."""

from __future__ import annotations

import sqlalchemy as sa

__all__ = ["RUN_STATUSES", "metadata", "tables"]

RUN_STATUSES = (
    "recommended",
    "rejected",
    "uncertified",
    "failed",
    "comparison only",
    "out of range",  # certified, but a gain lies outside PX4's documented range
    "keep current",  # certified, but not better than the gains the log flew
)

metadata = sa.MetaData()

aircraft = sa.Table(
    "aircraft",
    metadata,
    sa.Column("id", sa.String(64), primary_key=True, comment="stable id: from sys_uuid, or user-assigned"),
    sa.Column("name", sa.String(200), nullable=True, comment="user-facing name; may change"),
    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
)

configuration = sa.Table(
    "configuration",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("aircraft_id", sa.String(64), sa.ForeignKey("aircraft.id"), nullable=False),
    sa.Column("fingerprint", sa.String(64), nullable=False),
    sa.Column("attributes", sa.JSON, nullable=False),
    sa.Column("valid_from", sa.DateTime(timezone=True), nullable=False),
    sa.UniqueConstraint("aircraft_id", "fingerprint", name="uq_configuration_aircraft_fingerprint"),
)

log = sa.Table(
    "log",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("sha256", sa.String(64), nullable=False, unique=True),
    sa.Column("log_id", sa.String(16), nullable=False, comment="the lake's log id: the sha256's first 16 hex digits"),
    sa.Column("lake_path", sa.Text, nullable=True),
    sa.Column("aircraft_id", sa.String(64), sa.ForeignKey("aircraft.id"), nullable=False),
    sa.Column("configuration_id", sa.Integer, sa.ForeignKey("configuration.id"), nullable=True),
    sa.Column("px4_version", sa.String(40), nullable=True),
    sa.Column("format", sa.String(100), nullable=True, comment="ulog, dataflash, mcap, motive-csv or vicon-csv"),
    sa.Column("start_utc", sa.DateTime(timezone=True), nullable=True),
    sa.Column("start_utc_source", sa.String(40), nullable=True),
    sa.Column("quality", sa.JSON, nullable=False),
    sa.Column("ingested_at", sa.DateTime(timezone=True), nullable=False),
    sa.Index("ix_log_aircraft_start", "aircraft_id", "start_utc"),
    sa.Index("ix_log_log_id", "log_id"),
)

dataset = sa.Table(
    "dataset",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("log_id", sa.Integer, sa.ForeignKey("log.id"), nullable=False),
    sa.Column("loop", sa.String(40), nullable=False),
    sa.Column("kind", sa.String(40), nullable=False),
    sa.Column("window_start", sa.Float, nullable=False),
    sa.Column("window_end", sa.Float, nullable=False),
    sa.Column("sample_time", sa.Float, nullable=False),
    sa.UniqueConstraint("log_id", "loop", "kind", "window_start", "window_end", "sample_time", name="uq_dataset_key"),
)

tuning_run = sa.Table(
    "tuning_run",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("dataset_id", sa.Integer, sa.ForeignKey("dataset.id"), nullable=False),
    sa.Column("method", sa.String(40), nullable=False),
    sa.Column("spec", sa.JSON, nullable=False),
    sa.Column("spec_hash", sa.String(64), nullable=False),
    sa.Column("code_version", sa.String(40), nullable=False),
    sa.Column("status", sa.String(20), nullable=False),
    sa.Column("reason", sa.Text, nullable=True),
    sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
    sa.Column("finished_at", sa.DateTime(timezone=True), nullable=False),
    sa.UniqueConstraint("dataset_id", "spec_hash", "code_version", name="uq_run_key"),
    sa.CheckConstraint(f"status IN ({', '.join(repr(s) for s in RUN_STATUSES)})", name="ck_run_status"),
    sa.Index("ix_run_status", "status"),
)

gain = sa.Table(
    "gain",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), nullable=False),
    sa.Column("loop", sa.String(40), nullable=False),
    sa.Column("parameter", sa.String(40), nullable=False),
    sa.Column("value", sa.Float, nullable=False),
    sa.Column("log_value", sa.Float, nullable=True, comment="the value in force in the log"),
    sa.UniqueConstraint("run_id", "loop", "parameter", name="uq_gain_key"),
    sa.Index("ix_gain_parameter", "parameter", "run_id"),
)

metric = sa.Table(
    "metric",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), nullable=False),
    sa.Column("name", sa.String(80), nullable=False),
    sa.Column("value", sa.Float, nullable=True),
    sa.UniqueConstraint("run_id", "name", name="uq_metric_key"),
)

quarantine = sa.Table(
    "quarantine",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("path", sa.Text, nullable=False),
    sa.Column("sha256", sa.String(64), nullable=False),
    sa.Column("error", sa.Text, nullable=False),
    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
    sa.Column("resolved_at", sa.DateTime(timezone=True), nullable=True, comment="when the same bytes ingested"),
    sa.UniqueConstraint("sha256", name="uq_quarantine_sha256"),
)

run_artefact = sa.Table(
    "run_artefact",
    metadata,
    sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), primary_key=True),
    sa.Column(
        "document",
        sa.JSON,
        nullable=False,
        comment="warnings, certificates (status, reason, assumptions, |Δ| curve), models, search trace",
    ),
)

watermark = sa.Table(
    "watermark",
    metadata,
    sa.Column("aircraft_id", sa.String(64), sa.ForeignKey("aircraft.id"), primary_key=True),
    sa.Column(
        "last_log_start_utc", sa.DateTime(timezone=True), nullable=False, comment="the latest log a retune tuned"
    ),
    sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
)

field_check = sa.Table(
    "field_check",
    metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), nullable=False),
    sa.Column("log_id", sa.Integer, sa.ForeignKey("log.id"), nullable=False, comment="the flight checked"),
    sa.Column("loop", sa.String(40), nullable=False, comment="pitch-rate, pitch-attitude, ..."),
    sa.Column("verdict", sa.String(40), nullable=False),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("matching_error", sa.Float, nullable=True),
    sa.Column("windows_used", sa.Integer, nullable=False),
    sa.Column("metrics", sa.JSON, nullable=False, comment="estimated_ and reference_ rise, overshoot, settling"),
    sa.Column("checked_at", sa.DateTime(timezone=True), nullable=False),
    sa.UniqueConstraint("run_id", "log_id", "loop", name="uq_field_check_key"),
    sa.Index("ix_field_check_log", "log_id"),
)

tables = {t.name: t for t in metadata.sorted_tables}
