"""The first schema: every table of the results store.

Frozen at this revision on purpose (a migration must not follow later edits of store/schema.py).

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

_STATUSES = ("recommended", "rejected", "uncertified", "failed", "comparison only")


def upgrade() -> None:
    tz = sa.DateTime(timezone=True)
    op.create_table(
        "aircraft",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(200)),
        sa.Column("created_at", tz, nullable=False),
    )
    op.create_table(
        "configuration",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("aircraft_id", sa.String(64), sa.ForeignKey("aircraft.id"), nullable=False),
        sa.Column("fingerprint", sa.String(64), nullable=False),
        sa.Column("attributes", sa.JSON, nullable=False),
        sa.Column("valid_from", tz, nullable=False),
        sa.UniqueConstraint("aircraft_id", "fingerprint", name="uq_configuration_aircraft_fingerprint"),
    )
    op.create_table(
        "log",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("lake_path", sa.Text),
        sa.Column("aircraft_id", sa.String(64), sa.ForeignKey("aircraft.id"), nullable=False),
        sa.Column("configuration_id", sa.Integer, sa.ForeignKey("configuration.id")),
        sa.Column("px4_version", sa.String(40)),
        sa.Column("vehicle", sa.String(100)),
        sa.Column("start_utc", tz),
        sa.Column("start_utc_source", sa.String(40)),
        sa.Column("quality", sa.JSON, nullable=False),
        sa.Column("ingested_at", tz, nullable=False),
    )
    op.create_index("ix_log_aircraft_start", "log", ["aircraft_id", "start_utc"])
    op.create_table(
        "dataset",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("log_id", sa.Integer, sa.ForeignKey("log.id"), nullable=False),
        sa.Column("loop", sa.String(40), nullable=False),
        sa.Column("kind", sa.String(40), nullable=False),
        sa.Column("window_start", sa.Float, nullable=False),
        sa.Column("window_end", sa.Float, nullable=False),
        sa.Column("sample_time", sa.Float, nullable=False),
        sa.UniqueConstraint(
            "log_id", "loop", "kind", "window_start", "window_end", "sample_time", name="uq_dataset_key"
        ),
    )
    op.create_table(
        "tuning_run",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("dataset_id", sa.Integer, sa.ForeignKey("dataset.id"), nullable=False),
        sa.Column("method", sa.String(40), nullable=False),
        sa.Column("spec", sa.JSON, nullable=False),
        sa.Column("spec_hash", sa.String(64), nullable=False),
        sa.Column("code_version", sa.String(40), nullable=False),
        sa.Column("status", sa.String(20), nullable=False),
        sa.Column("reason", sa.Text),
        sa.Column("started_at", tz, nullable=False),
        sa.Column("finished_at", tz, nullable=False),
        sa.UniqueConstraint("dataset_id", "spec_hash", "code_version", name="uq_run_key"),
        sa.CheckConstraint(f"status IN ({', '.join(repr(s) for s in _STATUSES)})", name="ck_run_status"),
    )
    op.create_index("ix_run_status", "tuning_run", ["status"])
    op.create_table(
        "gain",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), nullable=False),
        sa.Column("loop", sa.String(40), nullable=False),
        sa.Column("parameter", sa.String(40), nullable=False),
        sa.Column("value", sa.Float, nullable=False),
        sa.Column("log_value", sa.Float),
        sa.UniqueConstraint("run_id", "loop", "parameter", name="uq_gain_key"),
    )
    op.create_index("ix_gain_parameter", "gain", ["parameter", "run_id"])
    op.create_table(
        "metric",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), nullable=False),
        sa.Column("name", sa.String(80), nullable=False),
        sa.Column("value", sa.Float),
        sa.UniqueConstraint("run_id", "name", name="uq_metric_key"),
    )
    op.create_table(
        "quarantine",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("path", sa.Text, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("error", sa.Text, nullable=False),
        sa.Column("created_at", tz, nullable=False),
        sa.UniqueConstraint("sha256", name="uq_quarantine_sha256"),
    )


def downgrade() -> None:
    for name in ("quarantine", "metric", "gain", "tuning_run", "dataset", "log", "configuration", "aircraft"):
        op.drop_table(name)
