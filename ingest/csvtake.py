"""The rows of a mocap CSV take, after the checks every CSV format shares (file, up axis, text encoding)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from .frames import UP_AXES
from .ulog import IngestError

__all__ = ["read_take_rows"]


def read_take_rows(path: str | os.PathLike, up: str) -> tuple[Path, list[list[str]]]:
    """(path, rows) of a CSV export; IngestError for a missing or empty file, an unknown up axis or non-UTF-8 text."""
    p = Path(path)
    if not p.is_file() or p.stat().st_size == 0:
        raise IngestError(f"{p}: no such file, or it is empty")
    if up not in UP_AXES:
        raise IngestError(f"up axis must be 'y' or 'z', got {up!r}")
    try:
        with open(p, newline="", encoding="utf-8-sig") as f:
            return p, list(csv.reader(f))
    except UnicodeDecodeError as exc:
        raise IngestError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start}): export the take as CSV") from None
