"""Schema migrations of the store (Alembic), and the check that refuses a schema newer than this code."""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa

from .errors import StoreSchemaError

__all__ = ["REVISIONS", "StoreSchemaError", "current", "downgrade", "head", "upgrade", "verify"]

_SCRIPTS = Path(__file__).with_name("migrations")

# The revisions of store/migrations/versions, oldest first (a test checks them against Alembic's
# own reading of the scripts): every command checks the schema, and Alembic costs ~0.35 s to import,
# so it is imported only to migrate.
REVISIONS = ("0001", "0002", "0003", "0004", "0005", "0006")
_MIGRATION_LOCK = 0x6464_7475_6E65  # "ddtune": the advisory lock a PostgreSQL migration holds




def _config(connection: sa.Connection):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(_SCRIPTS))
    cfg.attributes["connection"] = connection
    return cfg


def head() -> str:
    """The newest revision this code knows."""
    return REVISIONS[-1]


def current(engine: sa.Engine) -> str | None:
    """The revision the store is at (None for an empty store), read from Alembic's version table."""
    with engine.connect() as conn:
        if not sa.inspect(conn).has_table("alembic_version"):
            return None
        return conn.execute(sa.text("SELECT version_num FROM alembic_version")).scalar()


def upgrade(engine: sa.Engine, revision: str = "head") -> None:
    """Apply pending migrations (``ddtune store upgrade``)."""
    from alembic import command

    verify(engine, allow_behind=True)
    with engine.begin() as conn:
        if conn.dialect.name == "postgresql":
            # a fleet's tasks (or two commands) opening a new store at once: one migrates, the others wait here
            # and then find the version table at head (SQLite's BEGIN IMMEDIATE already serialises them)
            conn.execute(sa.text("SELECT pg_advisory_xact_lock(:key)"), {"key": _MIGRATION_LOCK})
        command.upgrade(_config(conn), revision)


def downgrade(engine: sa.Engine, revision: str) -> None:
    """Revert to ``revision`` (``"base"`` removes every table)."""
    from alembic import command

    with engine.begin() as conn:
        command.downgrade(_config(conn), revision)


def verify(engine: sa.Engine, *, allow_behind: bool = False) -> str | None:
    """Raise StoreSchemaError unless the store is at this code's head (or behind it, when allowed)."""
    rev = current(engine)
    known = set(REVISIONS)
    if rev is not None and rev not in known:
        raise StoreSchemaError(
            f"the store's schema is at revision {rev}, newer than this ddtune knows (head {head()}): "
            "upgrade ddtune before using this store"
        )
    if not allow_behind and rev != head():
        raise StoreSchemaError(
            f"the store's schema is at revision {rev or 'empty'}, behind this ddtune's {head()}: "
            "run `ddtune store upgrade`"
        )
    return rev
