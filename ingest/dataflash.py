"""Reading ArduPilot DataFlash (``.bin``) logs with pymavlink's DFReader: messages as columns, and the log's facts.

A DataFlash log describes itself: ``FMT`` gives each message type's layout, ``FMTU`` with
``UNIT`` and ``MULT`` each column's unit and scale. DFReader parses and scales the messages;
this module gathers them into columns per message type and instance, and reads what ingest
needs besides: the parameters in force and their changes (``PARM``), the boot messages
(firmware, board id: ``MSG``), the flight modes (``MODE``), the SYSTEMID runs (``SIDS``), the
GPS time, and what went wrong (bytes skipped, a cut-off last message).
"""

from __future__ import annotations

import contextlib
import os
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from .console import captured
from .ulog import IngestError, file_head, file_sha256

__all__ = ["DATAFLASH_MAGIC", "DataFlashLog", "SystemIdRun", "read_dataflash"]

DATAFLASH_MAGIC = b"\xa3\x95\x80"  # a message header, then FMT's type: how every DataFlash log starts
_FIRMWARE = re.compile(
    r"^(ArduCopter|ArduPlane|ArduRover|ArduSub|Blimp|AntennaTracker|ArduHeli|APM:Copter|APM:Plane|APM:Rover)\s+V?(\S+)"
)
# Copter 3.3 and older announce themselves as "APM:Copter V3.3-dev (ae3192b8)"
_OLD_NAMES = {"APM:Copter": "ArduCopter", "APM:Plane": "ArduPlane", "APM:Rover": "ArduRover"}
_BOARD = re.compile(r"^(\S+)\s+([0-9A-Fa-f]{8})\s+([0-9A-Fa-f]{8})\s+([0-9A-Fa-f]{8})$")
_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
_GPS_LEAP_SECONDS = 18  # GPS time runs ahead of UTC by 18 s since 2017
SYSTEMID_MODE = 25


@dataclass(frozen=True)
class SystemIdRun:
    """One SYSTEMID engagement: its ``SIDS`` settings, and when the mode started and ended (µs, the log's clock)."""

    axis: int
    magnitude: float
    f_start: float
    f_stop: float
    t_fade_in: float
    t_const: float
    t_record: float
    t_fade_out: float
    start_us: int
    end_us: int


@dataclass
class DataFlashLog:
    """A parsed DataFlash log: columns per (message type, instance), units, and the log's facts."""

    path: Path
    sha256: str
    tables: dict[tuple[str, int | None], dict[str, np.ndarray]]
    units: dict[str, dict[str, str]]
    parameters: dict[str, float]
    changed_parameters: list[tuple[int, str, float]]
    messages: list[tuple[int, str]]
    modes: list[tuple[int, int, int]]  # (TimeUS, mode number, reason)
    systemid: list[SystemIdRun]
    start_us: int
    quality: dict[str, object]
    warnings: list[str] = field(default_factory=list)

    @property
    def firmware(self) -> tuple[str, str] | None:
        """(vehicle, version) from the boot message, e.g. ("ArduCopter", "4.5.7")."""
        for _, text in self.messages:
            m = _FIRMWARE.match(text.strip())
            if m:
                return _OLD_NAMES.get(m.group(1), m.group(1)), m.group(2)
        return None

    @property
    def board(self) -> tuple[str, str] | None:
        """(board name, 96-bit UID as 24 hex digits) from the boot message that prints them."""
        for _, text in self.messages:
            m = _BOARD.match(text.strip())
            if m:
                return m.group(1), "".join(m.group(i) for i in (2, 3, 4)).lower()
        return None

    def start_utc(self) -> tuple[datetime, str] | None:
        """The log's first sample in UTC, from the first GPS fix's week and milliseconds (None: no GPS time)."""
        gps = self.tables.get(("GPS", 0)) or self.tables.get(("GPS", None))
        if not gps or "GWk" not in gps or "GMS" not in gps:
            return None
        status = gps.get("Status", np.full(gps["GWk"].size, 3))
        good = np.flatnonzero((status >= 3) & (gps["GWk"] > 0))
        if not good.size:
            return None
        k = good[0]
        at = _GPS_EPOCH + timedelta(
            weeks=int(gps["GWk"][k]), milliseconds=int(gps["GMS"][k]), seconds=-_GPS_LEAP_SECONDS
        )
        return at - timedelta(microseconds=int(gps["timestamp_us"][k]) - self.start_us), "GPS.GWk/GMS"


def read_dataflash(path: str | os.PathLike, sha256: str | None = None) -> DataFlashLog:
    """Parse a DataFlash log; damaged files give what could be read, with the damage recorded.

    ``quality`` records ``skipped_bytes`` (garbage DFReader stepped over, as it reported),
    ``truncated`` (the file ends inside a message) and ``messages``. Columns are DFReader's
    values (multipliers applied, strings decoded) as numpy arrays, ``TimeUS`` as
    ``timestamp_us``; instanced types (``IMU``, ``GPS``) by their instance field.

    Raises
    ------
    IngestError
        The file is missing, empty, not a DataFlash log, or holds no message; the message says which.
    """
    p, size, head = file_head(path, 3)
    if head != DATAFLASH_MAGIC:
        raise IngestError(
            f"{p}: not a DataFlash log (its first bytes are {head!r}; a .bin log starts with "
            f"{DATAFLASH_MAGIC!r}, a message header and FMT's type)"
        )
    from pymavlink import DFReader

    rows: dict[tuple[str, int | None], list[list]] = {}
    formats: dict[str, object] = {}
    try:
        with captured(stderr=True) as said, _python_indexer():
            reader = DFReader.DFReader_binary(str(p), zero_time_base=True)
            while (m := reader.recv_msg()) is not None:
                fmt = m.fmt
                instance = None
                if fmt.instance_field is not None:
                    instance = int(m._elements[fmt.colhash[fmt.instance_field]])
                rows.setdefault((fmt.name, instance), []).append(m._elements)
                formats[fmt.name] = fmt
            left = reader.data_len - reader.offset
    except Exception as exc:  # DFReader raises bare Exceptions on formats it cannot read
        what = str(exc)
        if "Unsupported format char" in what:
            raise IngestError(
                f"{p}: the log defines a message pymavlink cannot decode ({what}): a newer firmware's format; "
                "upgrade pymavlink (pip install -U pymavlink) and ingest it again"
            ) from None
        raise IngestError(f"{p}: DataFlash log unreadable ({type(exc).__name__}: {what})") from None
    data_types = {name for name, _ in rows} - {"FMT", "FMTU", "UNIT", "MULT"}
    if not data_types:
        raise IngestError(f"{p}: no message could be read besides format definitions ({size} bytes)")
    # a type redefined mid-log with other columns (a damaged FMT) keeps the rows of its last layout
    mismatched = 0
    for key, values in rows.items():
        width = len(formats[key[0]].columns)
        kept = [v for v in values if len(v) == width]
        mismatched += len(values) - len(kept)
        rows[key] = kept
    tables = {key: _columns(formats[key[0]], values) for key, values in sorted(rows.items(), key=_order) if values}
    units = {
        name: dict(zip(fmt.columns, fmt.units or [""] * len(fmt.columns), strict=False))
        for name, fmt in formats.items()
    }
    notes = [line.strip() for line in said.getvalue().splitlines() if line.strip()]
    skipped = sum(int(m.group(1)) for line in notes if (m := re.match(r"Skipped (\d+) bad bytes", line)))
    truncated = 0 < left
    start = min(
        (int(t["timestamp_us"][0]) for t in tables.values() if t["timestamp_us"].size and t["timestamp_us"][0] > 0),
        default=0,
    )
    warnings = list(notes)
    parameters, changed = _parameters(_readable(tables, "PARM", warnings))
    modes = _modes(_readable(tables, "MODE", warnings))
    systemid = _systemid_runs(_readable(tables, "SIDS", warnings), modes, start, tables)
    if mismatched:
        warnings.append(f"{mismatched} messages of a type redefined with other columns (a damaged FMT) were dropped")
    if truncated:
        warnings.append(f"the file ends {left} bytes into a message: the log was cut off (a lost battery, a full card)")
    quality = {
        "messages": int(sum(len(v) for v in rows.values())),
        "skipped_bytes": skipped,
        "mismatched_messages": mismatched,
        "truncated": truncated,
        "truncated_bytes": int(left) if truncated else 0,
        "file_corruption": skipped > 0 or mismatched > 0,
    }
    return DataFlashLog(
        path=p,
        sha256=sha256 or file_sha256(p),
        tables=tables,
        units=units,
        parameters=parameters,
        changed_parameters=changed,
        messages=[(int(t), str(s)) for t, s in zip(*_pair(tables.get(("MSG", None), {}), "Message"), strict=True)],
        modes=modes,
        systemid=systemid,
        start_us=start,
        quality=quality,
        warnings=warnings,
    )


@contextlib.contextmanager
def _python_indexer():
    """DFReader's Python indexer instead of its C one: the C one prints to the process's file descriptors,
    past any redirect, so its complaints about a damaged file would reach the user's terminal raw."""
    before = os.environ.get("PYMAVLINK_FAST_INDEX")
    os.environ["PYMAVLINK_FAST_INDEX"] = "0"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PYMAVLINK_FAST_INDEX", None)
        else:
            os.environ["PYMAVLINK_FAST_INDEX"] = before


def _order(item) -> tuple[str, int]:
    (name, instance), _ = item
    return name, -1 if instance is None else instance


def _columns(fmt, values: list[list]) -> dict[str, np.ndarray]:
    """A message type's rows as columns: scaled as DFReader's accessors scale them, TimeUS as timestamp_us.

    Copter 3.2 and 3.3 stamp their messages with ``TimeMS`` (ms since boot), kept as it is and as
    ``timestamp_us``; their ``GPS`` message's ``TimeMS`` is GPS time of week (beside ``Week``), not
    the boot clock, and gives no ``timestamp_us``.
    """
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(fmt.columns):
        column = [row[i] for row in values]
        if fmt.msg_types[i] is str or fmt.msg_fmts[i] == "a":
            out[name] = np.array([_text(v) for v in column], dtype=object)
            continue
        a = np.asarray(column)
        mult = fmt.msg_mults[i]
        if mult is not None:
            a = a / (1 / mult) if 0 < mult < 1 else a * mult
        out["timestamp_us" if name == "TimeUS" else name] = a
    if "timestamp_us" not in out and "TimeMS" in out and "Week" not in out:
        out["timestamp_us"] = np.asarray(out["TimeMS"], dtype=np.int64) * 1000
    if "timestamp_us" not in out:
        out["timestamp_us"] = np.zeros(len(values), dtype=np.int64)
    out["timestamp_us"] = out["timestamp_us"].astype(np.int64)
    return out


def _text(v) -> str:
    if isinstance(v, bytes):
        v = v.split(b"\0", 1)[0]
        try:
            return v.decode("utf-8")
        except UnicodeDecodeError:
            return v.decode("latin-1")
    return str(v)


def _pair(table: dict[str, np.ndarray], column: str) -> tuple[np.ndarray, np.ndarray]:
    if not table or column not in table:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=object)
    return table["timestamp_us"], table[column]


# the columns ddtune reads a message's meaning from; a damaged FMT can define the type without them
_MEANING = {
    "PARM": ("Name", "Value"),
    "MODE": ("Mode",),
    "SIDS": ("Ax", "Mag", "FSt", "FSp", "TFin", "TC", "TR", "TFout"),
}


def _readable(tables: dict, name: str, warnings: list[str]) -> dict[str, np.ndarray]:
    """The table of message ``name`` if it has the columns its meaning is read from, else {} and a warning."""
    table = tables.get((name, None), {})
    missing = [c for c in _MEANING[name] if table and c not in table]
    if missing:
        warnings.append(
            f"{name} messages have no {', '.join(missing)} column (a damaged FMT): what they say was not read "
            "(their raw table is kept)"
        )
        return {}
    return table


def _parameters(parm: dict[str, np.ndarray]) -> tuple[dict[str, float], list[tuple[int, str, float]]]:
    """(the parameters at boot, the changes after): ArduPilot logs every parameter once at boot, then
    a PARM line for each later change (a line repeating the value in force is no change)."""
    initial: dict[str, float] = {}
    current: dict[str, float] = {}
    changed: list[tuple[int, str, float]] = []
    if not parm:
        return initial, changed
    for t, name, value in zip(parm["timestamp_us"], parm["Name"], parm["Value"], strict=True):
        name, value = str(name), _float32(value)
        if name not in initial:
            initial[name] = current[name] = value
        elif value != current[name]:
            current[name] = value
            changed.append((int(t), name, value))
    return initial, changed


def _float32(value) -> float:
    """A logged float32 as the decimal it was set to (0.001, not 0.0010000000474974513)."""
    return float(str(np.float32(value)))


def _modes(mode: dict[str, np.ndarray]) -> list[tuple[int, int, int]]:
    if not mode:
        return []
    # Copter 3.2's MODE has Mode (the number) and ThrCrs, no ModeNum; a Mode that is text needs ModeNum
    number = mode.get("ModeNum", mode["Mode"])
    if number.dtype == object:
        return []
    reasons = mode.get("Rsn", np.zeros(number.size))
    return [(int(t), int(m), int(r)) for t, m, r in zip(mode["timestamp_us"], number, reasons, strict=True)]


def _systemid_runs(sids: dict[str, np.ndarray], modes, start_us: int, tables) -> list[SystemIdRun]:
    """Each SIDS record with the SYSTEMID span it opened: until the next mode change, else the log's end."""
    if not sids:
        return []
    end_of_log = max((int(t["timestamp_us"][-1]) for t in tables.values() if t["timestamp_us"].size), default=start_us)
    runs = []
    for k in range(sids["timestamp_us"].size):
        t0 = int(sids["timestamp_us"][k])
        later = [t for t, m, _ in modes if t > t0 and m != SYSTEMID_MODE]
        runs.append(
            SystemIdRun(
                axis=int(sids["Ax"][k]),
                magnitude=_float32(sids["Mag"][k]),
                f_start=_float32(sids["FSt"][k]),
                f_stop=_float32(sids["FSp"][k]),
                t_fade_in=_float32(sids["TFin"][k]),
                t_const=_float32(sids["TC"][k]),
                t_record=_float32(sids["TR"][k]),
                t_fade_out=_float32(sids["TFout"][k]),
                start_us=t0,
                end_us=min(later) if later else end_of_log,
            )
        )
    return runs
