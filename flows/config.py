"""Where ddtune keeps things: home, lake and store URL, resolved in one place for the CLI and the flows."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING


def code_version() -> str:
    """The installed ddtune's version (``ddtune --version``, and part of every run's identity)."""
    from importlib import metadata  # ≈ 25 ms: only the commands that ask pay it

    try:
        return metadata.version("ddtune")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


__all__ = ["Settings", "code_version"]

if TYPE_CHECKING:
    from ingest.location import Folder


@dataclass(frozen=True)
class Settings:
    """The folders and the store a command works on (ARCHITECTURE.md, defaults).

    Attributes
    ----------
    home : Path
        ``--home``, else ``$DDTUNE_HOME``, else ``./.ddtune``.
    lake : Path or UPath
        ``--lake``, else ``$DDTUNE_LAKE``, else ``<home>/lake``. An fsspec URL (``s3://bucket/prefix``) is a ``UPath``
        (``ingest.location.folder``): the lake then lives in object storage.
    store_url : str
        ``--store``, else ``$DDTUNE_STORE_URL``, else ``sqlite:///<home>/store.db``.
    default_store : bool
        True when the store is the default SQLite file in ``home`` (its folder may be created).

    Paths (and SQLite URLs) are made absolute, so that they name the same thing from any working
    folder, as the flows' task cache keys need.
    """

    home: Path
    lake: Folder
    store_url: str
    default_store: bool

    @classmethod
    def resolve(cls, home: str | None = None, lake: str | None = None, store: str | None = None) -> Settings:
        """Settings from command-line values (None: not given) and the environment.

        Examples
        --------
        >>> from flows.config import Settings
        >>> s = Settings.resolve(home="/tmp/h", store="postgresql+psycopg://db/fleet")
        >>> str(s.lake), s.store_url, s.default_store
        ('/tmp/h/lake', 'postgresql+psycopg://db/fleet', False)
        """
        root = Path(home or os.environ.get("DDTUNE_HOME") or ".ddtune").absolute()
        url = store or os.environ.get("DDTUNE_STORE_URL")
        if url and url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
            url = f"sqlite:///{Path(url.removeprefix('sqlite:///')).absolute()}"
        return cls(
            home=root,
            lake=_lake(lake) if (lake := lake or os.environ.get("DDTUNE_LAKE")) else root / "lake",
            store_url=url or f"sqlite:///{root / 'store.db'}",
            default_store=not url,
        )

    def engine(self, *, for_upgrade: bool = False):
        """The store's engine (:func:`store.open_engine`); ``for_upgrade`` opens a store behind the code."""
        import store

        return store.open_engine(self.store_url, create_parent=self.default_store, for_upgrade=for_upgrade)


def _lake(given: str | os.PathLike) -> Folder:
    """``--lake`` as a folder; an fsspec URL's protocol package missing is a usage error."""
    if "://" not in str(given):  # a local path: without importing ingest (and pyarrow) for it
        return Path(given).absolute()
    from ingest.location import LocationError, folder

    from .usage import UsageError

    try:
        return folder(given)
    except LocationError as exc:
        raise UsageError(f"--lake {exc}") from None
