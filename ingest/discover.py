"""Which files are logs, and ingesting one of any kind: the reader is chosen by the file's suffix."""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

from .pipeline import IngestResult, ingest_dataflash, ingest_mcap, ingest_mocap_csv, ingest_ulog
from .ulog import IngestError

__all__ = [
    "FLIGHT_FORMATS",
    "FLIGHT_SUFFIXES",
    "LOG_SUFFIXES",
    "MOCAP_SUFFIXES",
    "discover",
    "distinct_files",
    "ingest_file",
    "same_stem_flight_log",
]

FLIGHT_SUFFIXES = (".ulg", ".bin")
FLIGHT_FORMATS = ("ulog", "dataflash")  # an ingest report's ``format`` of a flight log (PX4's, ArduPilot's)
MOCAP_SUFFIXES = (".mcap", ".csv")
LOG_SUFFIXES = FLIGHT_SUFFIXES + MOCAP_SUFFIXES


def discover(paths: Iterable[str | os.PathLike]) -> tuple[list[Path], list[tuple[Path, str]]]:
    """(files to ingest, [(path, why not)]): files as given, folders searched for logs below them.

    Flight logs come before mocap files (a mocap file is paired with a flight log that must be in
    the lake first); within each, the order is sorted by path. A path that does not exist, or a
    file that is no log ddtune reads, is reported instead.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from ingest.discover import discover
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> for name in ("b.mcap", "a.ulg", "notes.txt"):
    ...     _ = (root / name).write_bytes(b"")
    >>> found, refused = discover([root, root / "missing.ulg"])
    >>> [p.name for p in found], [(p.name, why) for p, why in refused]
    (['a.ulg', 'b.mcap'], [('missing.ulg', 'no such file or folder')])
    """
    found: list[Path] = []
    refused: list[tuple[Path, str]] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found += [q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in LOG_SUFFIXES]
        elif not p.exists():
            refused.append((p, "no such file or folder"))
        elif p.suffix.lower() not in LOG_SUFFIXES:
            refused.append((p, _not_a_log(p)))
        else:
            found.append(p)
    unique = sorted(set(found), key=lambda q: (q.suffix.lower() not in FLIGHT_SUFFIXES, str(q)))
    return unique, refused


def _not_a_log(p: Path) -> str:
    return f"{p.suffix or 'extensionless'} files are not logs ddtune reads ({', '.join(LOG_SUFFIXES)})"


def distinct_files(paths: Iterable[Path]) -> tuple[list[Path], list[tuple[Path, Path]]]:
    """(the first path of each distinct content, [(a later path, the first path with its bytes)]).

    Only files whose size another file shares are hashed (identical bytes have identical sizes),
    so a fleet's folder of distinct logs costs one ``stat`` each, not a read.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> for name, data in (("a.ulg", b"one"), ("b.ulg", b"two"), ("copy/a.ulg", b"one")):
    ...     (root / name).parent.mkdir(exist_ok=True)
    ...     _ = (root / name).write_bytes(data)
    >>> unique, again = distinct_files(sorted(root.rglob("*.ulg")))
    >>> [p.name for p in unique], [(str(p.relative_to(root)), q.name) for p, q in again]
    (['a.ulg', 'b.ulg'], [('copy/a.ulg', 'a.ulg')])
    """
    from .ulog import file_sha256

    size = {p: p.stat().st_size for p in paths}
    shared = Counter(size.values())
    first: dict[tuple[int, str], Path] = {}
    unique, again = [], []
    for p in size:
        key = (size[p], file_sha256(p) if shared[size[p]] > 1 else "")
        if key in first:
            again.append((p, first[key]))
        else:
            first[key] = p
            unique.append(p)
    return unique, again


def same_stem_flight_log(path: Path, candidates: Iterable[Path] = ()) -> Path | None:
    """The flight log a mocap file belongs with by name: ``<stem>.ulg`` (``.bin``) among ``candidates`` or beside it."""
    stem = path.stem
    for c in candidates:
        if c.suffix.lower() in FLIGHT_SUFFIXES and c.stem == stem:
            return c
    for suffix in FLIGHT_SUFFIXES:
        if (beside := path.with_suffix(suffix)).is_file():
            return beside
    return None


def ingest_file(
    path: str | os.PathLike,
    lake: str | os.PathLike,
    *,
    aircraft_id: str | None = None,
    attributes: dict[str, object] | None = None,
    units: str | None = None,
    up: str | None = None,
    decoder: str = "auto",
) -> IngestResult:
    """Ingest one log into the lake with the reader its suffix calls for.

    ``.bin``: an ArduPilot DataFlash log (:func:`ingest.pipeline.ingest_dataflash`).
    ``.ulg``: :func:`ingest.ingest_ulog` (``aircraft_id`` only for logs without ``sys_uuid``;
    ``attributes`` enter the configuration fingerprint; ``decoder`` picks the ULog reader).
    ``.mcap``: a ROS 2 bag's poses (``units``; ROS bags are ENU, so ``up`` must be unset or ``"z"``).
    ``.csv``: a Motive or Vicon take (``units``, ``up``). Mocap files carry no identity: ``aircraft_id`` is required.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise IngestError(f"{p}: {_not_a_log(p)}")
    if suffix == ".bin":
        return replace(ingest_dataflash(p, lake, aircraft_id=aircraft_id, attributes=attributes), format="dataflash")
    if suffix in FLIGHT_SUFFIXES:
        res = ingest_ulog(p, lake, aircraft_id=aircraft_id, attributes=attributes, decoder=decoder)
        return replace(res, format="ulog")
    if not aircraft_id:
        raise IngestError(f"{p}: mocap files carry no vehicle identity: give one with --aircraft or pair it with a log")
    if suffix == ".mcap":
        if up == "y":
            raise IngestError(f"{p}: ROS bags are ENU, z up (REP 103); --up applies to CSV takes")
        return replace(ingest_mcap(p, lake, aircraft_id=aircraft_id, units=units or "m"), format="mcap")
    return replace(ingest_mocap_csv(p, lake, aircraft_id=aircraft_id, units=units, up=up), format="csv")
