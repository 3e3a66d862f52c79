"""The store's exceptions, in a module that imports nothing heavy (the CLI catches them on every command)."""

from __future__ import annotations

__all__ = ["ReadOnlyError", "StoreQueryError", "StoreSchemaError"]


class StoreSchemaError(RuntimeError):
    """The store's schema is not the one this ddtune expects (or it cannot be opened); the message says what to do."""


class StoreQueryError(ValueError):
    """A query names something the store does not have; the message lists close matches."""


class ReadOnlyError(ValueError):
    """The statement would change something, or is not a single query."""
