"""Mistakes in what a command was asked, and the files and folders it may write: one line each, exit 2."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["UsageError", "output_file", "output_folder", "write_text"]


class UsageError(Exception):
    """A mistake in what the user asked for: one line naming it, exit 2."""


def output_file(path: str, flag: str = "--out") -> Path:
    """``path`` as a file this command may write: its folder exists, and it is not a folder itself."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"{flag} {path}: is a folder; give a file name, e.g. {out / 'out.csv'}")
    if not out.parent.is_dir():
        raise UsageError(f"{flag} {path}: the folder {out.parent} does not exist; create it first")
    if not os.access(out.parent, os.W_OK):
        raise UsageError(f"{flag} {path}: the folder {out.parent} is not writable")
    return out


def output_folder(path: Path, flag: str = "--out") -> Path:
    """``path`` as a folder this command may create and write into."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path}: exists and is not a folder; give a folder instead")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".ddtune-write-check"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write there ({exc.strerror or exc}); give another folder") from None
    return path


def write_text(path: str, text: str, flag: str = "--out") -> Path:
    from ingest.lake import write_text_atomic  # pyarrow with it: only for a command that writes

    out = output_file(path, flag)
    try:
        write_text_atomic(out, text)  # renamed into place whole: never half a file
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write ({exc.strerror or exc})") from None
    return out
