"""Bounded memos of identified models, keyed by the record's bytes: one dataset, many reference models.

A bandwidth search tunes one dataset for ten reference models; the plant model identified from
the data (an OE fit, a PBSID model) does not depend on them, so it is identified once.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import TypeVar

import numpy as np

__all__ = ["Memo", "forget_all", "record_key"]

T = TypeVar("T")
_MEMOS: list[Memo] = []


def record_key(*arrays: np.ndarray, **settings: object) -> tuple:
    """A key for ``arrays`` (their float64 bytes and shapes) and hashable ``settings``."""
    digest = hashlib.blake2b()
    for a in arrays:
        a = np.ascontiguousarray(a, float)
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    return (digest.digest(), tuple(sorted(settings.items())))


class Memo:
    """The last ``size`` results by key, oldest dropped first."""

    def __init__(self, size: int = 8) -> None:
        self._items: dict[object, object] = {}
        self._size = size
        _MEMOS.append(self)

    def get_or_make(self, key: object, make: Callable[[], T]) -> T:
        if key in self._items:
            return self._items[key]  # type: ignore[return-value]
        value = make()
        self._items[key] = value
        while len(self._items) > self._size:
            self._items.pop(next(iter(self._items)))
        return value

    def clear(self) -> None:
        self._items.clear()


def forget_all() -> None:
    """Empty every memo (a benchmark timing one identification per tune calls it)."""
    for memo in _MEMOS:
        memo.clear()
