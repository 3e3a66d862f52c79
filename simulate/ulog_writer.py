"""A ULog writer for synthetic flights: formats, info, parameters, subscriptions and interleaved data.

Follows the ULog file format (PX4 docs, "ULog File Format", version 1): a 16-byte header, a
flag-bits message, then definitions (``F`` formats, ``I`` info, ``P`` parameters), then the data
section (``A`` subscriptions, ``D`` data, ``L`` logged strings, ``P`` changed parameters, ``O``
dropouts, ``C`` tagged strings, an ``S`` sync marker) in timestamp order, optionally appended
data; nested formats and ``_padding`` fields as PX4 writes them. Data records are packed with numpy
structured arrays and scattered into one buffer, so a 100 MB log writes in about a second. Checked
by reading it back with pyulog.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Topic", "write_ulog"]

_MAGIC = b"ULog\x01\x12\x35"
_TYPES = {
    "uint64_t": "<u8",
    "int64_t": "<i8",
    "uint32_t": "<u4",
    "int32_t": "<i4",
    "uint16_t": "<u2",
    "int16_t": "<i2",
    "uint8_t": "u1",
    "int8_t": "i1",
    "bool": "u1",
    "float": "<f4",
    "double": "<f8",
}
_LEVELS = {"emerg": 0, "alert": 1, "crit": 2, "err": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}


@dataclass(frozen=True)
class Topic:
    """One logged topic instance.

    Attributes
    ----------
    name : str
        The uORB topic, e.g. ``"vehicle_angular_velocity"``.
    fields : sequence of (type, name)
        ULog field types (``"float"``, ``"uint64_t"``, ...) and names; an array field is
        ``("float", "xyz[3]")``. ``timestamp`` (``uint64_t``) must be the first.
    data : mapping
        Field name (without ``[n]``) → values, one per sample (shape (n,) or (n, size)).
    multi_id : int
        The instance (multi-instance topics such as ``sensor_gyro``).
    """

    name: str
    fields: Sequence[tuple[str, str]]
    data: Mapping[str, np.ndarray]
    multi_id: int = 0

    def records(
        self, msg_id: int, formats: Mapping[str, Sequence[tuple[str, str]]] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(timestamps, rows): every sample as a whole ``D`` message, one uint8 row each.

        A field whose type names one of ``formats`` is a nested record; its data is a mapping of
        the nested fields' names to values (shape (n,) or (n, count)). ``_padding`` fields take
        zeros; trailing ones are not written, as PX4's logger does not write them.
        """
        if self.fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"topic {self.name}: the first field must be ('uint64_t', 'timestamp')")
        fields = list(self.fields)
        while fields and fields[-1][1].startswith("_padding"):
            fields.pop()
        dtype = np.dtype([("size", "<u2"), ("type", "u1"), ("msg_id", "<u2"), *_layout(fields, formats or {})])
        n = len(self.data["timestamp"])
        rows = np.zeros(n, dtype)  # packed: ULog fields carry no implicit padding
        rows["size"] = dtype.itemsize - 3
        rows["type"] = ord("D")
        rows["msg_id"] = msg_id
        for _, name in fields:
            base, _ = _split(name)
            if not base.startswith("_padding"):
                _assign(rows[base], self.data[base])
        return rows["timestamp"].copy(), rows.view(np.uint8).reshape(n, dtype.itemsize)

    def format_message(self) -> bytes:
        # ULog puts an array's length on the type: "float[3] xyz"
        parts = [(t, *_split(n)) for t, n in self.fields]
        body = f"{self.name}:" + "".join(f"{t}[{c}] {b};" if c else f"{t} {b};" for t, b, c in parts)
        return _message("F", body.encode())


def write_ulog(
    path: str | os.PathLike,
    topics: Sequence[Topic],
    *,
    info: Mapping[str, object] | None = None,
    parameters: Mapping[str, int | float] | None = None,
    changed_parameters: Sequence[tuple[int, str, int | float]] = (),
    messages: Sequence[tuple[int, str, str]] = (),
    dropouts: Sequence[tuple[int, int]] = (),
    start_us: int | None = None,
    formats: Mapping[str, Sequence[tuple[str, str]]] | None = None,
    multi_info: Mapping[str, Sequence[str]] | None = None,
    default_parameters: Mapping[str, tuple[int, int | float]] | None = None,
    tagged_messages: Sequence[tuple[int, str, int, str]] = (),
    sync: bool = False,
    appended: Sequence[Topic] = (),
) -> Path:
    """Write a ULog file and return its path.

    Parameters
    ----------
    path : path-like
        Where to write (parents are created).
    topics : sequence of Topic
        The logged topics; their samples are interleaved by timestamp.
    info : mapping
        Info messages: ``str`` values become ``char[n]``; ``int`` become ``int32_t`` except
        ``ver_sw_release`` / ``ver_hw_subtype``-style values ≥ 2³¹ (``uint32_t``); a
        ``(type, value)`` pair sets the type explicitly.
    parameters : mapping
        Initial parameters: ``int`` → ``int32_t``, ``float`` → ``float``.
    changed_parameters : sequence of (timestamp_us, name, value)
        Parameter changes in the data section (typed like the initial value of that name).
    messages : sequence of (timestamp_us, level, text)
        Logged strings (``level`` one of ``info``, ``warning``, ``err``, ...).
    dropouts : sequence of (timestamp_us, duration_ms)
        Logger dropout messages.
    start_us : int, optional
        The header's timestamp; default the first sample's.
    formats : mapping
        Nested formats (name → fields, as a topic's): a topic field of such a type is a nested record.
    multi_info : mapping
        Multi-info messages (``M``): key → string values (the first starts, the others continue it).
    default_parameters : mapping
        Parameter defaults (``Q``): name → (bits: 1 system, 2 current setup; value), typed like the value.
    tagged_messages : sequence of (timestamp_us, level, tag, text)
        Tagged logged strings (``C``).
    sync : bool
        A sync message (``S``) at the start of the data section.
    appended : sequence of Topic
        Topics written after the log as appended data (the flag bit set, the offset recorded, their
        own subscriptions), as a logger appends data to a closed log.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from pyulog import ULog
    >>> from simulate.ulog_writer import Topic, write_ulog
    >>> t = Topic("sensor_baro", [("uint64_t", "timestamp"), ("float", "pressure")],
    ...           {"timestamp": np.array([1000, 2000]), "pressure": np.array([1013.25, 1013.0])})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = write_ulog(f"{d}/x.ulg", [t], info={"sys_name": "PX4"}, parameters={"SYS_AUTOSTART": 4001})
    ...     log = ULog(str(p))
    ...     float(log.get_dataset("sensor_baro").data["pressure"][1]), log.initial_parameters["SYS_AUTOSTART"]
    (1013.0, 4001)
    """
    parameters = dict(parameters or {})
    formats = dict(formats or {})
    stamps, blocks, subscriptions = _subscribed(topics, formats, first_id=0)
    extras: list[tuple[int, bytes]] = []
    for ts, name, value in changed_parameters:
        extras.append((int(ts), _parameter(name, value, parameters.get(name, value))))
    for ts, level, text in messages:
        extras.append((int(ts), _message("L", struct.pack("<BQ", 48 + _LEVELS[level], int(ts)) + text.encode())))
    for ts, duration in dropouts:
        extras.append((int(ts), _message("O", struct.pack("<H", int(duration)))))
    for ts, level, tag, text in tagged_messages:
        payload = struct.pack("<BHQ", 48 + _LEVELS[level], int(tag), int(ts)) + text.encode()
        extras.append((int(ts), _message("C", payload)))
    first = min((int(s[0]) for s in stamps if s.size), default=0)
    head = bytearray(_MAGIC + bytes([1]) + struct.pack("<Q", first if start_us is None else int(start_us)))
    tail = b""
    if appended:
        more_stamps, more_blocks, more_subscriptions = _subscribed(appended, formats, first_id=len(topics))
        tail = b"".join(more_subscriptions) + _interleave(more_stamps, more_blocks, [])
    compat = bytes([1 if default_parameters else 0]) + bytes(7)  # bit 0: the log has parameter defaults
    incompat = bytes([1 if appended else 0]) + bytes(7)  # bit 0: data appended
    flags_at = len(head)
    head += _message("B", compat + incompat + bytes(24))
    for name, fields in formats.items():
        head += Topic(name, fields, {}).format_message()
    for topic in {t.name: t for t in (*topics, *appended)}.values():
        head += topic.format_message()
    for key, value in (info or {}).items():
        head += _info(key, value)
    for key, values in (multi_info or {}).items():
        for k, value in enumerate(values):
            head += _info(key, value, kind="M", continued=k > 0)
    for name, value in parameters.items():
        head += _parameter(name, value, value)
    for name, (bits, value) in (default_parameters or {}).items():
        head += _parameter(name, value, value, kind="Q", prefix=bytes([bits]))
    head += b"".join(subscriptions)
    if sync:
        head += _message("S", b"\x2f\x73\x13\x20\x25\x0c\xbb\x12")
    body = _interleave(stamps, blocks, extras)
    if appended:  # the first appended-data offset, in the flag-bits message
        struct.pack_into("<Q", head, flags_at + 3 + 16, len(head) + len(body))
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "wb") as f:
        f.write(head)
        f.write(body)
        f.write(tail)
    return p


def _subscribed(
    topics: Sequence[Topic], formats: Mapping[str, Sequence[tuple[str, str]]], first_id: int
) -> tuple[list[np.ndarray], list[np.ndarray], list[bytes]]:
    """(timestamps, records, ``A`` messages) of topics subscribed from msg_id ``first_id`` on."""
    stamps, blocks, subscriptions = [], [], []
    for msg_id, topic in enumerate(topics, start=first_id):
        ts, rows = topic.records(msg_id, formats)
        stamps.append(ts)
        blocks.append(rows)
        subscriptions.append(_message("A", struct.pack("<BH", topic.multi_id, msg_id) + topic.name.encode()))
    return stamps, blocks, subscriptions


def _interleave(stamps: list[np.ndarray], blocks: list[np.ndarray], extras: list[tuple[int, bytes]]) -> bytes:
    """All records in timestamp order (stable: topics in their given order at equal times)."""
    keys = np.concatenate([*stamps, np.array([t for t, _ in extras], dtype=np.uint64)])
    sizes = np.concatenate(
        [
            *(np.full(len(s), b.shape[1], np.int64) for s, b in zip(stamps, blocks, strict=True)),
            np.array([len(m) for _, m in extras], dtype=np.int64),
        ]
    )
    order = np.argsort(keys, kind="stable")
    offsets = np.empty_like(sizes)
    offsets[order] = np.concatenate([[0], np.cumsum(sizes[order])[:-1]])
    out = np.empty(int(sizes.sum()), np.uint8)
    start = 0
    for rows in blocks:
        where = offsets[start : start + len(rows)]
        for j in range(rows.shape[1]):  # one byte column at a time keeps the index arrays small
            out[where + j] = rows[:, j]
        start += len(rows)
    for k, (_, message) in enumerate(extras):
        o = int(offsets[start + k])
        out[o : o + len(message)] = np.frombuffer(message, np.uint8)
    return out.tobytes()


def _layout(fields: Sequence[tuple[str, str]], formats: Mapping[str, Sequence[tuple[str, str]]]) -> list[tuple]:
    out: list[tuple] = []
    for type_, name in fields:
        base, count = _split(name)
        kind = np.dtype(_layout(formats[type_], formats)) if type_ in formats else np.dtype(_TYPES[type_])
        out.append((base, kind, (count,)) if count else (base, kind))
    return out


def _assign(target: np.ndarray, value: object) -> None:
    if isinstance(value, Mapping):  # a nested record, field by field
        for key, inner in value.items():
            _assign(target[key], inner)
    else:
        target[...] = value


def _split(name: str) -> tuple[str, int]:
    if name.endswith("]"):
        base, count = name[:-1].split("[")
        return base, int(count)
    return name, 0


def _message(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _info(key: str, value: object, kind: str = "I", continued: bool = False) -> bytes:
    if isinstance(value, tuple):
        type_, value = value
    elif isinstance(value, str):
        type_ = f"char[{len(value.encode())}]"
    elif isinstance(value, bool | int):
        type_ = "uint32_t" if value >= 2**31 else "int32_t"
    else:
        type_ = "float"
    if type_.startswith("char["):
        raw = str(value).encode()
    else:
        raw = np.array([value], dtype=_TYPES[type_]).tobytes()
    name = f"{type_} {key}".encode()
    lead = bytes([int(continued)]) if kind == "M" else b""
    return _message(kind, lead + bytes([len(name)]) + name + raw)


def _parameter(name: str, value: int | float, like: int | float, kind: str = "P", prefix: bytes = b"") -> bytes:
    type_ = "int32_t" if isinstance(like, int) and not isinstance(like, bool) else "float"
    key = f"{type_} {name}".encode()
    return _message(kind, prefix + bytes([len(key)]) + key + np.array([value], dtype=_TYPES[type_]).tobytes())
