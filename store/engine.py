"""Opening the store: URL defaults, SQLite tuned for concurrent writers, and transactions that retry."""

from __future__ import annotations

import os
import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.exc import DBAPIError, OperationalError

from . import migrate

__all__ = ["default_home", "default_url", "open_engine"]

T = TypeVar("T")


def default_home(home: str | os.PathLike | None = None) -> Path:
    """``home``, else ``$DDTUNE_HOME``, else ``./.ddtune`` (ARCHITECTURE.md, defaults)."""
    return Path(home or os.environ.get("DDTUNE_HOME") or ".ddtune")


def default_url(url: str | None = None, home: str | os.PathLike | None = None) -> str:
    """``url``, else ``$DDTUNE_STORE_URL``, else ``sqlite:///<home>/store.db``."""
    if url:
        return url
    if os.environ.get("DDTUNE_STORE_URL"):
        return os.environ["DDTUNE_STORE_URL"]
    path = default_home(home) / "store.db"
    return f"sqlite:///{path}"


def open_engine(url: str | None = None, *, home: str | os.PathLike | None = None, create: bool = True) -> sa.Engine:
    """An engine on the store, its schema checked (an empty store is created when ``create``).

    SQLite gets WAL journaling (readers never block the writer), a 60 s busy timeout, foreign
    keys, and ``BEGIN IMMEDIATE`` for every transaction, so that two writers queue on the lock
    instead of failing to upgrade a read lock ("database is locked").
    """
    url = default_url(url, home)
    if url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    if url.startswith("sqlite"):
        engine = sa.create_engine(url, connect_args={"timeout": 60})
        _tune_sqlite(engine)
    else:
        engine = sa.create_engine(url, pool_pre_ping=True)
    rev = migrate.verify(engine, allow_behind=True)
    if rev is None and create:
        retrying(lambda: migrate.upgrade(engine))
    else:
        migrate.verify(engine)
    return engine


def _tune_sqlite(engine: sa.Engine) -> None:
    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None  # let the "begin" hook below issue BEGIN
        cur = dbapi_connection.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA busy_timeout=60000")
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
