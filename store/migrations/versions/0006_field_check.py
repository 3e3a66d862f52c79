"""A field check per (run, log, loop): did a later flight of the run's gains deliver its reference model?

Frozen at this revision on purpose (a migration must not follow later edits of store/schema.py).

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "field_check",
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


def downgrade() -> None:
    op.drop_table("field_check")
