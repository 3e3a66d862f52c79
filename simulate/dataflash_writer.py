"""Writing ArduPilot DataFlash (``.bin``) logs: FMT-described binary messages, with FMTU/UNIT/MULT unit metadata.

A DataFlash log is a stream of messages ``0xA3 0x95 <type id> <payload>``; the ``FMT`` message
(type 128) describes every other type: its id, length, 4-character name, format characters
and column names. ``FMTU`` gives each column's unit and multiplier character, defined by
``UNIT`` and ``MULT`` messages. This writer emits what ArduPilot's AP_Logger does for the
messages ddtune reads, and is tested against pymavlink's DFReader.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["UNITS", "DataFlashWriter", "MessageType"]

_HEAD = b"\xa3\x95"
_FMT_ID = 128
# format character → (struct code, multiplier the value is stored with)
_CODES = {
    "b": ("b", 1), "B": ("B", 1), "h": ("h", 1), "H": ("H", 1), "i": ("i", 1), "I": ("I", 1), "f": ("f", 1),
    "d": ("d", 1), "n": ("4s", 1), "N": ("16s", 1), "Z": ("64s", 1), "c": ("h", 100), "C": ("H", 100),
    "e": ("i", 100), "E": ("I", 100), "L": ("i", 10_000_000), "M": ("B", 1), "q": ("q", 1), "Q": ("Q", 1),
}  # fmt: skip
# ArduPilot's unit characters (AP_Logger's log_Units) for the ones ddtune writes
UNITS = {
    "-": "", "s": "s", "d": "deg", "k": "deg/s", "E": "rad/s", "r": "rad", "n": "m/s", "o": "m/s/s", "m": "m",
    "D": "deglatitude", "U": "deglongitude", "#": "instance", "%": "%", "h": "degheading",
}  # fmt: skip
_MULTS = {"-": 0.0, "?": 1.0, "0": 1.0, "F": 1e-6, "C": 1e-3, "B": 1e-2, "G": 1e-7}


@dataclass(frozen=True)
class MessageType:
    """A message layout: its name, format characters, columns, and FMTU's unit and multiplier characters."""

    name: str
    format: str
    columns: tuple[str, ...]
    units: str = ""
    multipliers: str = ""

    def __post_init__(self) -> None:
        if len(self.format) != len(self.columns):
            raise ValueError(f"{self.name}: {len(self.format)} format characters for {len(self.columns)} columns")
        for what, chars in (("units", self.units), ("multipliers", self.multipliers)):
            if chars and len(chars) != len(self.columns):
                raise ValueError(f"{self.name}: {len(chars)} {what} characters for {len(self.columns)} columns")
        unknown = set(self.format) - set(_CODES)
        if unknown:
            raise ValueError(f"{self.name}: format characters {sorted(unknown)} are not DataFlash's")

    @property
    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(_CODES[c][0] for c in self.format))


class DataFlashWriter:
    """Builds a DataFlash log in memory; :meth:`save` writes it.

    Messages are kept with their ``TimeUS`` and written in time order (a real log interleaves
    its messages as they happen); the FMT, UNIT, MULT and FMTU records come first.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from simulate.dataflash_writer import DataFlashWriter, MessageType
    >>> w = DataFlashWriter()
    >>> w.define(MessageType("MSG", "QZ", ("TimeUS", "Message")))
    >>> w.add("MSG", [1000], [b"ArduCopter V4.5.7"])
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.bin"
    >>> w.save(path)
    >>> path.read_bytes()[:3]
    b'\\xa3\\x95\\x80'
    """

    def __init__(self) -> None:
        self._types: dict[str, tuple[int, MessageType]] = {}
        self._records: list[tuple[np.ndarray, list[bytes]]] = []
        self._head: list[bytes] = []
        fmt = MessageType("FMT", "BBnNZ", ("Type", "Length", "Name", "Format", "Columns"))
        self._fmt_type = fmt
        self._head.append(self._fmt_record(_FMT_ID, fmt))
        for t in (
            MessageType("UNIT", "QbZ", ("TimeUS", "Id", "Label")),
            MessageType("MULT", "Qbd", ("TimeUS", "Id", "Mult")),
            MessageType("FMTU", "QBNN", ("TimeUS", "FmtType", "UnitIds", "MultIds")),
        ):
            self.define(t)
        for char, label in UNITS.items():
            self._head.append(self._record("UNIT", (0, ord(char), label.encode())))
        for char, mult in _MULTS.items():
            self._head.append(self._record("MULT", (0, ord(char), mult)))

    def define(self, message: MessageType) -> None:
        """Declare a message type (its FMT record, and FMTU when it has units)."""
        if message.name in self._types:
            raise ValueError(f"message {message.name} is defined already")
        type_id = 129 + len(self._types)
        if type_id > 255:
            raise ValueError("a DataFlash log has at most 127 message types besides FMT")
        self._types[message.name] = (type_id, message)
        self._head.append(self._fmt_record(type_id, message))
        if message.units:
            self._head.append(
                self._record(
                    "FMTU",
                    (0, type_id, message.units.encode(), (message.multipliers or "-" * len(message.units)).encode()),
                )
            )

    def add(self, name: str, time_us: Sequence[int] | np.ndarray, *columns: Sequence | np.ndarray) -> None:
        """Messages of type ``name``: ``TimeUS`` values and one sequence per further column, in the
        column order, in physical units (a ``c`` column is given in degrees and stored ×100)."""
        type_id, message = self._types[name]
        if len(columns) != len(message.columns) - 1:
            raise ValueError(f"{name} has {len(message.columns) - 1} columns after TimeUS, got {len(columns)}")
        times = np.asarray(time_us, dtype=np.int64)
        packer = message.struct
        header = _HEAD + bytes([type_id])
        scaled = [_stored(c, col) for c, col in zip(message.format[1:], columns, strict=True)]
        payloads = [header + packer.pack(int(t), *row) for t, *row in zip(times, *scaled, strict=True)]
        self._records.append((times, payloads))

    def data(self) -> bytes:
        """The log's bytes: the head, then every message in ``TimeUS`` order (ties in the order added)."""
        if not self._records:
            return b"".join(self._head)
        times = np.concatenate([t for t, _ in self._records])
        payloads = [p for _, ps in self._records for p in ps]
        order = np.argsort(times, kind="stable")
        return b"".join(self._head) + b"".join(payloads[i] for i in order)

    def save(self, path: str | os.PathLike) -> None:
        """Write the log (all at once: a simulated log is small)."""
        with open(path, "wb") as f:
            f.write(self.data())

    def _fmt_record(self, type_id: int, message: MessageType) -> bytes:
        length = 3 + message.struct.size
        payload = self._fmt_type.struct.pack(
            type_id, length, message.name.encode(), message.format.encode(), ",".join(message.columns).encode()
        )
        return _HEAD + bytes([_FMT_ID]) + payload

    def _record(self, name: str, values: tuple) -> bytes:
        type_id, message = self._types[name]
        return _HEAD + bytes([type_id]) + message.struct.pack(*values)


def _stored(char: str, column: Sequence | np.ndarray) -> list:
    """A column as its format stores it: strings as bytes, scaled integers rounded."""
    if char in "nNZ":
        return [v if isinstance(v, bytes) else str(v).encode() for v in column]
    scale = _CODES[char][1]
    values = np.asarray(column)
    if char in "fd":
        return values.astype(float).tolist()
    return np.round(values.astype(float) * scale).astype(np.int64).tolist()
