"""A retune's watermark per aircraft: the start time of the latest log it tuned.

Frozen at this revision on purpose (a migration must not follow later edits of store/schema.py).

Revision ID: 0005
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "watermark",
        sa.Column("aircraft_id", sa.String(64), sa.ForeignKey("aircraft.id"), primary_key=True),
        sa.Column(
            "last_log_start_utc", sa.DateTime(timezone=True), nullable=False, comment="the latest log a retune tuned"
        ),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
    )


def downgrade() -> None:
    op.drop_table("watermark")
