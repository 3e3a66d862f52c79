"""Opening the store: SQLite tuned for concurrent writers, schema checks, and transactions that retry."""

from __future__ import annotations

import os
import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.exc import ArgumentError, DatabaseError, DBAPIError, NoSuchModuleError, OperationalError

from . import migrate
from .migrate import StoreSchemaError

__all__ = ["open_engine", "retrying"]

T = TypeVar("T")


def open_engine(url: str, *, create: bool = True, create_parent: bool = True, for_upgrade: bool = False) -> sa.Engine:
    """An engine on the store at ``url``, its schema checked (an empty store is created when ``create``).

    A store behind this code's schema is refused (run ``ddtune store upgrade``) unless
    ``for_upgrade``; one ahead of it always is. ``create_parent`` creates a SQLite file's folder
    (for the default store in ddtune's home; a folder named in a user's URL must exist).

    SQLite gets WAL journaling (readers never block the writer), a busy timeout (60 s, or
    ``$DDTUNE_SQLITE_BUSY_TIMEOUT`` seconds), foreign keys, and ``BEGIN IMMEDIATE`` for every
    transaction, so that two writers queue on the lock instead of failing to upgrade a read lock
    ("database is locked").
    """
    if url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
        folder = Path(url.removeprefix("sqlite:///")).parent
        if create_parent:
            folder.mkdir(parents=True, exist_ok=True)
        elif not folder.is_dir():
            raise StoreSchemaError(f"the store's folder {folder} does not exist: create it or give another --store")
    try:
        if url.startswith("sqlite"):
            busy = sqlite_busy_timeout()
            engine = sa.create_engine(url, connect_args={"timeout": busy})
            _tune_sqlite(engine, busy)
        else:
            engine = sa.create_engine(url, pool_pre_ping=True)
        rev = migrate.verify(engine, allow_behind=True)
    except (ArgumentError, NoSuchModuleError) as exc:
        raise StoreSchemaError(
            f"{url!r} is not a store URL ddtune can open ({str(exc).splitlines()[0]}): give e.g. "
            "sqlite:///path/to/store.db or postgresql+psycopg://user@host:5432/database"
        ) from None
    except ImportError as exc:  # a dialect SQLAlchemy knows whose driver is not installed (mysql://…)
        raise StoreSchemaError(
            f"{url!r}: its database driver ({exc.name or exc}) is not installed, and ddtune's store runs on SQLite "
            "and PostgreSQL only: give sqlite:///path/to/store.db or postgresql+psycopg://user@host:5432/database"
        ) from None
    except DatabaseError as exc:
        detail = str(getattr(exc, "orig", exc)).strip().splitlines()
        last = detail[-1] if detail else str(exc)
        if "does not exist" in last and "database" in last:
            name = sa.engine.make_url(url).database
            last += f" (create it first: createdb {name}, or psql -c 'CREATE DATABASE {name}')"
        elif "not a database" in last:
            last += ": the file is not a SQLite store; give another --store or move the file away"
        raise StoreSchemaError(f"cannot open the store at {url}: {last}") from None
    if rev is None and create:
        retrying(lambda: migrate.upgrade(engine))
    elif not for_upgrade:
        migrate.verify(engine)
    return engine


def sqlite_busy_timeout() -> float:
    """Seconds a SQLite writer waits for the lock: ``$DDTUNE_SQLITE_BUSY_TIMEOUT``, default 60."""
    raw = os.environ.get("DDTUNE_SQLITE_BUSY_TIMEOUT", "60")
    try:
        value = float(raw)
    except ValueError:
        raise StoreSchemaError(f"DDTUNE_SQLITE_BUSY_TIMEOUT={raw!r}: give seconds, e.g. 60") from None
    if not value >= 0:
        raise StoreSchemaError(f"DDTUNE_SQLITE_BUSY_TIMEOUT={raw!r}: give seconds ≥ 0")
    return value


def _tune_sqlite(engine: sa.Engine, busy: float = 60.0) -> None:
    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None  # let the "begin" hook below issue BEGIN
        cur = dbapi_connection.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute(f"PRAGMA busy_timeout={round(busy * 1000)}")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")


def retrying(work: Callable[[], T], attempts: int = 8) -> T:
    """Run ``work`` (one transaction), again on a lock timeout or a serialisation failure."""
    for attempt in range(attempts):
        try:
            return work()
        except (OperationalError, DBAPIError) as exc:
            text = str(exc).lower()
            transient = "locked" in text or "busy" in text or "serializ" in text or "deadlock" in text
            if not transient or attempt == attempts - 1:
                raise
            time.sleep(min(2.0, 0.05 * 2**attempt) * (0.5 + random.random()))
    raise AssertionError("unreachable")
