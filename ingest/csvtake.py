"""The rows of a mocap CSV take, after the checks every CSV format shares (file, up axis, text encoding)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from .frames import UP_AXES
from .ulog import IngestError

__all__ = ["MAX_COLUMNS", "read_take_rows"]

MAX_COLUMNS = 100_000
"""Columns a take's row may have: 3 per marker and 7 per rigid body, so 30 000 markers' worth."""


def read_take_rows(path: str | os.PathLike, up: str) -> tuple[Path, list[list[str]]]:
    """(path, rows) of a CSV export; IngestError for a missing or empty file, an unknown up axis or non-UTF-8 text."""
    p = Path(path)
    if not p.is_file() or p.stat().st_size == 0:
        raise IngestError(f"{p}: no such file, or it is empty")
    if up not in UP_AXES:
        raise IngestError(f"up axis must be 'y' or 'z', got {up!r}")
    try:
        with open(p, newline="", encoding="utf-8-sig") as f:
            rows = []
            for row in (reader := csv.reader(f)):
                if len(row) > MAX_COLUMNS:  # refused at the row: a CSV from elsewhere is never held whole
                    raise IngestError(
                        f"{p}: line {reader.line_num} has {len(row):,} columns, more than a mocap take's "
                        f"{MAX_COLUMNS:,}: not a Motive or Vicon export"
                    )
                rows.append(row)
            return p, rows
    except UnicodeDecodeError as exc:
        raise IngestError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start}): export the take as CSV") from None
