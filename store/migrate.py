"""Schema migrations of the store (Alembic), and the check that refuses a schema newer than this code."""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory

__all__ = ["StoreSchemaError", "current", "downgrade", "head", "upgrade", "verify"]

_SCRIPTS = Path(__file__).with_name("migrations")


class StoreSchemaError(RuntimeError):
    """The store's schema is not the one this ddtune expects; the message says what to run."""


def _config(connection: sa.Connection) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(_SCRIPTS))
    cfg.attributes["connection"] = connection
    return cfg


def head() -> str:
    """The newest revision this code knows."""
    return ScriptDirectory(str(_SCRIPTS)).get_current_head()


def current(engine: sa.Engine) -> str | None:
    """The revision the store is at (None for an empty store)."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: sa.Engine, revision: str = "head") -> None:
    """Apply pending migrations (``ddtune store upgrade``)."""
    verify(engine, allow_behind=True)
    with engine.begin() as conn:
        command.upgrade(_config(conn), revision)


def downgrade(engine: sa.Engine, revision: str) -> None:
    """Revert to ``revision`` (``"base"`` removes every table)."""
    with engine.begin() as conn:
        command.downgrade(_config(conn), revision)


def verify(engine: sa.Engine, *, allow_behind: bool = False) -> str | None:
    """Raise StoreSchemaError unless the store is at this code's head (or behind it, when allowed)."""
    rev = current(engine)
    known = {s.revision for s in ScriptDirectory(str(_SCRIPTS)).walk_revisions()}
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
