"""Two run statuses: "out of range" (certified, but a gain lies outside PX4's documented range) and
"keep current" (certified, but not better than the gains the log flew).

Frozen at this revision on purpose (a migration must not follow later edits of store/schema.py).

Revision ID: 0003
Revises: 0002
"""

from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

_BEFORE = ("recommended", "rejected", "uncertified", "failed", "comparison only")
_AFTER = (*_BEFORE, "out of range", "keep current")


def _check(statuses: tuple[str, ...]) -> str:
    return f"status IN ({', '.join(repr(s) for s in statuses)})"


def upgrade() -> None:
    with op.batch_alter_table("tuning_run") as batch:
        batch.drop_constraint("ck_run_status", type_="check")
        batch.create_check_constraint("ck_run_status", _check(_AFTER))


def downgrade() -> None:
    op.execute(
        "UPDATE tuning_run SET status = 'uncertified' WHERE status IN ('out of range', 'keep current')"
    )
    with op.batch_alter_table("tuning_run") as batch:
        batch.drop_constraint("ck_run_status", type_="check")
        batch.create_check_constraint("ck_run_status", _check(_BEFORE))
