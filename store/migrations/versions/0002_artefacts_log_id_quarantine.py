"""Run artefacts (what is not a number, as JSON per run), the lake's log_id on each log, resolved quarantines.

Frozen at this revision on purpose (a migration must not follow later edits of store/schema.py).

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "run_artefact",
        sa.Column("run_id", sa.Integer, sa.ForeignKey("tuning_run.id"), primary_key=True),
        sa.Column("document", sa.JSON, nullable=False),
    )
    with op.batch_alter_table("log") as batch:
        batch.add_column(sa.Column("log_id", sa.String(16), nullable=True))
    op.execute("UPDATE log SET log_id = substr(sha256, 1, 16)")
    with op.batch_alter_table("log") as batch:
        batch.alter_column("log_id", existing_type=sa.String(16), nullable=False)
        batch.create_index("ix_log_log_id", ["log_id"])
    with op.batch_alter_table("quarantine") as batch:
        batch.add_column(sa.Column("resolved_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("quarantine") as batch:
        batch.drop_column("resolved_at")
    with op.batch_alter_table("log") as batch:
        batch.drop_index("ix_log_log_id")
        batch.drop_column("log_id")
    op.drop_table("run_artefact")
