"""The ``log.vehicle`` column holds the file's format (ulog, mcap, motive-csv, vicon-csv): named ``format``.

Frozen at this revision on purpose (a migration must not follow later edits of store/schema.py).

Revision ID: 0004
Revises: 0003
"""

from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("log") as batch:
        batch.alter_column("vehicle", new_column_name="format")


def downgrade() -> None:
    with op.batch_alter_table("log") as batch:
        batch.alter_column("format", new_column_name="vehicle")
