"""ddtune's own ULog reader (the fast path): the definitions in Python, the data section framed by numpy.

It reads what ingest writes and gives exactly what pyulog gives for it (pyulog ≥ 1.3 is the
reference, kept equal by tests on every shared log and on simulated ones): the header's start
timestamp, info, initial/changed/default parameters, logged strings, dropouts, and each
subscription's fields as contiguous numpy columns, laid out by a numpy structured dtype built from
its format (nested formats flattened as ``outer.inner`` and ``a[i].b``, arrays as ``x[i]``,
trailing ``_padding`` fields dropped, ``bool`` and ``char`` as int8 — pyulog's names and types).

Anything it does not read exactly as pyulog does raises :class:`NotFramable` with the reason, and
the caller reads the file with pyulog instead: corruption (an unknown or zero-size message, a data
message before its subscription or of the wrong size), unknown flags or file versions, a msg_id
subscribed twice, a format it cannot parse, a file cut inside its definitions. Appended data is
read as pyulog reads it: segments ending at each appended offset, subscriptions per segment.

Memory: the file is mapped and its pages are released behind each forward walk (framing, the
records' checks, each topic's copy); a topic is decoded in chunks of :data:`CHUNK_ROWS` records
(:meth:`FastULog.iter_topics`), never whole, and the offsets of the data messages are kept
(8 bytes a message) so that a topic's records are copied straight out of the map.
"""

from __future__ import annotations

import contextlib
import itertools
import mmap
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import ulog_scan as scan
from .ulog_framing import bytes_missing

__all__ = ["CHUNK_ROWS", "FastULog", "NotFramable", "Subscription"]

# ULog field types: (struct code, the numpy type pyulog gives the field)
_TYPES: dict[str, tuple[str, type]] = {
    "int8_t": ("b", np.int8),
    "uint8_t": ("B", np.uint8),
    "int16_t": ("h", np.int16),
    "uint16_t": ("H", np.uint16),
    "int32_t": ("i", np.int32),
    "uint32_t": ("I", np.uint32),
    "int64_t": ("q", np.int64),
    "uint64_t": ("Q", np.uint64),
    "float": ("f", np.float32),
    "double": ("d", np.float64),
    "bool": ("?", np.int8),
    "char": ("c", np.int8),
}
_MAGIC = b"ULog\x01\x12\x35"
_PAGE = mmap.PAGESIZE
_MESSAGE_CHUNK = 1 << 18  # data messages checked at once
CHUNK_ROWS = 1 << 17  # records of a topic decoded at once: a Parquet row group
_MAX_FORMAT_ARRAY = 0xFFFF


class NotFramable(Exception):  # noqa: N818 - a reason to read the file with pyulog, not an error
    """The fast path cannot read this file exactly as pyulog does; the message says why."""


@dataclass(frozen=True)
class Subscription:
    """One subscription of the data section: a topic instance, its record layout and its message count."""

    msg_id: int
    multi_id: int
    name: str
    dtype: np.dtype
    timestamp_offset: int
    segment: int = 0  # which segment of the data section (appended data adds segments)
    count: int = 0


@dataclass
class FastULog:
    """A ULog read by the fast path. :meth:`read` parses everything but the topics' values.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from simulate.ulog_writer import Topic, write_ulog
    >>> from ingest.ulog_decode import FastULog
    >>> baro = Topic("sensor_baro", [("uint64_t", "timestamp"), ("float", "pressure")],
    ...              {"timestamp": np.array([1000, 2000]), "pressure": np.array([1013.25, 1013.0])})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     log = FastULog.read(write_ulog(f"{d}/x.ulg", [baro], parameters={"SYS_AUTOSTART": 4001}))
    ...     [(s.name, columns["pressure"].tolist()) for s, columns in log.iter_topics()]
    [('sensor_baro', [1013.25, 1013.0])]
    >>> log.initial_parameters
    {'SYS_AUTOSTART': 4001}
    """

    path: Path
    size: int
    start_timestamp: int = 0
    info: dict[str, object] = field(default_factory=dict)
    initial_parameters: dict[str, int | float] = field(default_factory=dict)
    changed_parameters: list[tuple[int, str, int | float]] = field(default_factory=list)
    default_parameters: dict[int, dict[str, int | float]] = field(default_factory=dict)
    has_default_parameters: bool = False
    logged_messages: list[tuple[int, int, str]] = field(default_factory=list)  # (timestamp, level, text)
    dropouts: list[tuple[int, int]] = field(default_factory=list)  # (timestamp, duration ms)
    subscriptions: list[Subscription] = field(default_factory=list)  # with data, by (name, multi_id)
    has_data_appended: bool = False
    appended_offsets: list[int] = field(default_factory=list)
    data_start: int = 0
    # (start, where the walk stopped, end) of each segment of the data section: one, or one more per
    # appended-data offset; a segment's messages are those that fit before its end
    segments: list[tuple[int, int, int]] = field(default_factory=list)
    missing_bytes: int = 0  # how many bytes the file's last message lacks (0: it is whole)
    # (segment, msg_id) → the offsets of its data messages, in file order: what iter_topics copies out
    _records: dict[tuple[int, int], np.ndarray] = field(default_factory=dict, repr=False)

    @classmethod
    def read(cls, path: str | os.PathLike) -> FastULog:
        """Parse a ULog's definitions and frame its data section (values are decoded by :meth:`iter_topics`).

        Raises
        ------
        NotFramable
            The file needs pyulog (corruption, unknown flags, ...): the message says why.
        """
        p = Path(path)
        log = cls(p, p.stat().st_size)
        with _Mapped(p) as m:
            formats = log._read_definitions(m)
            log._read_data_section(m, formats)
        return log

    def iter_topics(self, rows: int = CHUNK_ROWS) -> Iterator[tuple[Subscription, dict[str, np.ndarray]]]:
        """Each subscription's fields as contiguous numpy columns (pyulog's names and types), by (name, multi_id).

        A topic comes in consecutive chunks of at most ``rows`` records (at least one chunk), so
        that memory holds a chunk, never a topic; its chunks' lengths add up to ``count``.
        """
        with _Mapped(self.path, self.size) as m:
            for sub in self.subscriptions:
                yield from ((sub, chunk) for chunk in self._gather(m, sub, rows))

    def columns(self, name: str, multi_id: int = 0) -> dict[str, np.ndarray]:
        """One topic instance's fields, whole."""
        for sub in self.subscriptions:
            if (sub.name, sub.multi_id) == (name, multi_id):
                with _Mapped(self.path, self.size) as m:
                    return next(self._gather(m, sub, max(sub.count, 1)))
        raise KeyError(f"{self.path}: no topic {name!r} instance {multi_id}")

    # -- definitions -----------------------------------------------------------------------------

    def _read_definitions(self, m: _Mapped) -> dict[str, list[tuple[str, int, str]]]:
        mm = m.mm
        if self.size < 16 or mm[:7] != _MAGIC:
            raise NotFramable("the file header is not a ULog's")
        if mm[7] > 1:
            raise NotFramable(f"file version {mm[7]} (pyulog warns and reads on)")
        self.start_timestamp = struct.unpack_from("<Q", mm, 8)[0]
        formats: dict[str, list[tuple[str, int, str]]] = {}
        pos = 16
        while True:
            if pos + 3 > self.size:
                raise NotFramable("the file ends inside its definitions")
            kind, size, payload = m.message(pos)
            if pos + 3 + size > self.size:
                raise NotFramable("the file ends inside its definitions")
            if kind in b"ALC":
                self.data_start = pos
                return formats
            with _parsing(kind, pos):
                if kind == ord("B"):
                    self._read_flags(payload, pos)
                elif kind == ord("F"):
                    name, fields = _format(payload)
                    formats[name] = fields
                elif kind == ord("P"):
                    _, key, value = _info(payload)
                    self.initial_parameters[key] = value
                else:
                    self._read_common(kind, payload, size)
            pos += 3 + size

    def _read_flags(self, payload: bytes, pos: int) -> None:
        if pos != 16:
            raise NotFramable("the flag-bits message is not the first message")
        if len(payload) != 40:
            raise NotFramable(f"a flag-bits message of {len(payload)} bytes (40 expected)")
        compat, incompat = payload[:8], payload[8:16]
        if incompat[0] & ~1 or any(incompat[1:]):
            raise NotFramable("unknown incompatible flags")
        self.has_default_parameters = bool(compat[0] & 1)
        if incompat[0] & 1:  # data appended: where each appended segment starts (trailing zeros unused)
            offsets = list(struct.unpack_from("<3Q", payload, 16))
            while offsets and offsets[-1] == 0:
                offsets.pop()
            self.appended_offsets = offsets
            self.has_data_appended = True

    def _read_common(self, kind: int, payload: bytes, size: int) -> None:
        """The messages both sections may hold: info, multi-info, parameter defaults; others per pyulog."""
        if kind == ord("I"):
            _, key, value = _info(payload)
            self.info[key] = value
        elif kind == ord("M"):
            _info(payload[1:])  # multi-info: checked as pyulog parses it, not kept (ingest does not write it)
        elif kind == ord("Q"):
            bits = payload[0]
            _, key, value = _info(payload[1:])
            for bit in range(8):
                if bits & (1 << bit):  # pyulog keys a default by (bit value - 1): 0 system, 1 current setup
                    self.default_parameters.setdefault((1 << bit) - 1, {})[key] = value
        elif kind == 0 or size == 0 or size > 10000:
            raise NotFramable(f"a corrupt message header (type {kind}, size {size})")
        # else: a message type this version does not know, skipped as pyulog skips it

    # -- data section ----------------------------------------------------------------------------

    def _read_data_section(self, m: _Mapped, formats: dict[str, list[tuple[str, int, str]]]) -> None:
        """Each segment of the data section (one, or more when data was appended) as pyulog reads it:
        messages that fit before the next segment's offset, subscriptions that hold for one segment,
        the running last timestamp carried on."""
        bounds = [self.data_start, *self.appended_offsets, self.size]
        if any(b <= a for a, b in itertools.pairwise(bounds)):
            raise NotFramable(f"appended-data offsets {self.appended_offsets} out of order or past the file's end")
        last = self.start_timestamp
        subscriptions: list[Subscription] = []
        for segment, (start, end) in enumerate(itertools.pairwise(bounds)):
            subs, stop, last = self._read_segment(m, formats, segment, start, end, last)
            subscriptions += subs
            self.segments.append((start, stop, end))
        self.missing_bytes = bytes_missing(m.buf, self.segments[-1][1], self.size)
        self.subscriptions = sorted(subscriptions, key=lambda s: (s.name, s.multi_id))
        if len({(s.name, s.multi_id) for s in self.subscriptions}) < len(self.subscriptions):
            raise NotFramable("a topic instance is subscribed under two msg_ids")

    def _read_segment(self, m: _Mapped, formats, segment: int, start: int, end: int, last: int):
        """(subscriptions with data, where the chain stopped, the last timestamp) of one segment."""
        buf = m.buf
        framing = scan.frame(buf, start, end, m.release)
        if framing.bad_type:
            at = framing.stop
            raise NotFramable(
                f"a message of type {int(buf[at + 2])} and size {int(buf[at]) | int(buf[at + 1]) << 8} "
                f"at offset {at} (pyulog treats it as corruption or skips it)"
            )
        others, data = framing.others, framing.data
        subs: dict[int, Subscription] = {}
        subscribed: dict[int, int] = {}  # msg_id → the offset of its A message: its records follow it
        for off in others.tolist():
            kind, _, payload = m.message(off)
            if kind != scan.SUBSCRIBE:
                continue
            sub = _subscription(payload, formats, off, segment)
            if sub.msg_id in subs:
                raise NotFramable(f"msg_id {sub.msg_id} is subscribed twice (offset {off})")
            subs[sub.msg_id] = sub
            subscribed[sub.msg_id] = off
        msg_ids, other_ts, last = _read_records(m, data, others, subs.values(), subscribed, end, last)
        counts = np.bincount(msg_ids, minlength=1 << 16)
        order = np.argsort(msg_ids, kind="stable")  # each subscription's records, in file order
        del msg_ids
        bounds = np.concatenate([[0], np.cumsum(counts)])
        for msg_id in np.flatnonzero(counts).tolist():
            self._records[(segment, msg_id)] = data[order[bounds[msg_id] : bounds[msg_id + 1]]]
        del order, data
        for off, stamp in zip(others.tolist(), other_ts.tolist(), strict=True):
            kind, size, payload = m.message(off)
            with _parsing(kind, off):
                self._read_data_message(kind, payload, size, stamp)
        with_data = [replace(s, count=int(counts[s.msg_id])) for s in subs.values() if counts[s.msg_id]]
        return with_data, framing.stop, last

    def _read_data_message(self, kind: int, payload: bytes, size: int, last_timestamp: int) -> None:
        if kind == ord("L"):
            if size < 9:
                raise NotFramable(f"a logged string of {size} bytes")
            level, stamp = struct.unpack_from("<BQ", payload)
            self.logged_messages.append((stamp, level, payload[9:].decode("utf-8", "ignore")))
        elif kind == ord("C"):
            if size < 11:  # tagged strings are checked, not kept: ingest does not write them
                raise NotFramable(f"a tagged logged string of {size} bytes")
            payload[11:].decode("utf-8", "ignore")
        elif kind == ord("P"):
            _, key, value = _info(payload)
            self.changed_parameters.append((last_timestamp, key, value))
        elif kind == ord("O"):
            if size != 2:
                raise NotFramable(f"a dropout message of {size} bytes")
            self.dropouts.append((last_timestamp, struct.unpack("<H", payload)[0]))
        elif kind in b"AS":
            pass  # subscriptions are read before; sync markers only count
        else:
            self._read_common(kind, payload, size)

    def _gather(self, m: _Mapped, sub: Subscription, rows: int) -> Iterator[dict[str, np.ndarray]]:
        """A subscription's records in chunks of ``rows``: copied out of the map, then field by field into columns."""
        records = np.lib.stride_tricks.sliding_window_view(m.buf, sub.dtype.itemsize)
        offsets = self._records[(sub.segment, sub.msg_id)]
        m.release(None)
        for a in range(0, sub.count, rows):
            at = offsets[a : a + rows]
            chunk = records[at + 5].view(sub.dtype)[:, 0]  # a record starts after its header and msg_id
            yield {name: np.ascontiguousarray(chunk[name]) for name in sub.dtype.names}
            del chunk
            m.release(int(at[-1]))


class _Mapped:
    """A read-only map of the file, walked in chunks whose pages are released behind the walk."""

    def __init__(self, path: Path, size: int | None = None) -> None:
        self.path, self.expected = path, size

    def __enter__(self) -> _Mapped:
        self.file = open(self.path, "rb")  # closed in __exit__
        self.mm = mmap.mmap(self.file.fileno(), 0, access=mmap.ACCESS_READ)
        if self.expected is not None and len(self.mm) != self.expected:
            self.__exit__()
            raise NotFramable("the file changed size since it was read")
        self.buf = np.frombuffer(self.mm, np.uint8)
        self.released = 0
        return self

    def __exit__(self, *exc: object) -> None:
        self.buf = None  # the array exports the map's buffer: drop it before closing
        try:
            self.mm.close()
        except BufferError:  # an exception's frames still hold a view: the map goes with them
            pass
        self.file.close()

    def message(self, offset: int) -> tuple[int, int, bytes]:
        """(type, payload size, payload) of the message at ``offset``."""
        size, kind = struct.unpack_from("<HB", self.mm, offset)
        return kind, size, self.mm[offset + 3 : offset + 3 + size]

    def release(self, upto: int | None) -> None:
        """Let the pages before ``upto`` go from this process's memory (``None``: a new walk from the top).

        Walks go forward, so what lies behind is not read again soon; the pages stay in the page
        cache and a later read maps them back.
        """
        if upto is None:
            self.released = 0
            return
        done = upto - upto % _PAGE
        if done > self.released:
            self.mm.madvise(mmap.MADV_DONTNEED, self.released, done - self.released)
            self.released = done


@contextlib.contextmanager
def _parsing(kind: int, offset: int) -> Iterator[None]:
    """A message that does not parse (pyulog flags the file corrupt and resynchronises): NotFramable."""
    try:
        yield
    except NotFramable:
        raise
    except Exception as exc:
        raise NotFramable(f"a {chr(kind)!r} message at offset {offset} does not parse ({exc})") from exc


def _read_records(m: _Mapped, data, others, subs, subscribed: dict[int, int], end: int, last: int):
    """(msg_id of each data message, the running last timestamp at each other message, the last timestamp).

    NotFramable at the first data message pyulog would not read as a record: shorter than its
    msg_id, before its subscription, or not its format's size. Read in chunks, so that the
    temporary arrays stay small whatever the number of messages.
    """
    buf = m.buf
    # per msg_id: where its subscription is, its records' size, where their timestamp lies
    after = np.full(1 << 16, np.iinfo(np.int64).max, np.int64)
    expected = np.full(1 << 16, -1, np.int64)
    stamp_at = np.zeros(1 << 16, np.int64)
    for sub in subs:
        after[sub.msg_id] = subscribed[sub.msg_id]
        expected[sub.msg_id] = sub.dtype.itemsize
        stamp_at[sub.msg_id] = sub.timestamp_offset
    msg_ids = np.empty(len(data), np.uint16)
    before = np.searchsorted(data, others)  # how many data messages precede each other message
    other_ts = np.full(len(others), last, np.uint64)
    m.release(None)  # a walk from the segment's start
    for a in range(0, len(data), _MESSAGE_CHUNK):
        at = data[a : a + _MESSAGE_CHUNK]
        sizes = scan.u16_at(buf, at)
        short = sizes < 2
        ids = scan.u16_at(buf, np.minimum(at + 3, end - 2))  # a short message's are not read
        unsubscribed = ~short & (at < after[ids])
        bad = np.flatnonzero(unsubscribed | short | (sizes - 2 != expected[ids]))
        if len(bad):
            where = int(at[bad[0]])
            if unsubscribed[bad[0]]:
                raise NotFramable(f"a data message for an unsubscribed msg_id at offset {where}")
            raise NotFramable(f"a data message of the wrong size at offset {where}")
        msg_ids[a : a + len(at)] = ids
        running = np.maximum.accumulate(np.maximum(scan.u64_at(buf, at + 5 + stamp_at[ids]), np.uint64(last)))
        here = (before > a) & (before <= a + len(at))
        other_ts[here] = running[before[here] - a - 1]
        last = int(running[-1])
        m.release(int(at[-1]))
    return msg_ids, other_ts, last


def _info(payload: bytes) -> tuple[str, str, object]:
    """(type, key, value) of an info or parameter message, valued as pyulog values them."""
    key_len = payload[0]
    typ, key = payload[1 : 1 + key_len].decode("utf-8", "ignore").split(" ")[:2]
    raw = payload[1 + key_len :]
    if typ.startswith("char["):
        return typ, key, raw.decode("utf-8", "ignore")
    if typ in _TYPES:
        return typ, key, struct.unpack("<" + _TYPES[typ][0], raw)[0]
    return typ, key, bytes(raw)


def _format(payload: bytes) -> tuple[str, list[tuple[str, int, str]]]:
    """A format message: its name and fields (type, array length or 0, name)."""
    parts = payload.decode("utf-8", "ignore").split(":")
    fields = []
    for text in parts[1].split(";"):
        if not text:
            continue
        type_str, name = text.split(" ")[:2]
        if "[" in type_str:
            length = int(type_str[type_str.index("[") + 1 : type_str.index("]")])
            if not 0 <= length <= _MAX_FORMAT_ARRAY:
                raise ValueError(f"array length {length}")
            fields.append((type_str[: type_str.index("[")], length, name))
        else:
            fields.append((type_str, 0, name))
    return parts[0], fields


def _flatten(formats: dict[str, list[tuple[str, int, str]]], name: str, prefix: str = "") -> list[tuple[str, str]]:
    """(field name, type) of a format with nested formats inlined, in record order."""
    out: list[tuple[str, str]] = []
    for typ, length, field_name in formats[name]:
        names = [f"{prefix}{field_name}[{i}]" for i in range(length)] if length else [f"{prefix}{field_name}"]
        for full in names:
            if typ in _TYPES:
                out.append((full, typ))
            else:
                out.extend(_flatten(formats, typ, full + "."))
    return out


def _subscription(
    payload: bytes, formats: dict[str, list[tuple[str, int, str]]], offset: int, segment: int
) -> Subscription:
    if len(payload) < 3:
        raise NotFramable(f"a subscription of {len(payload)} bytes at offset {offset}")
    multi_id, msg_id = struct.unpack_from("<BH", payload)
    name = payload[3:].decode("utf-8", "ignore")
    try:
        fields = _flatten(formats, name)
    except (KeyError, RecursionError) as exc:
        raise NotFramable(f"subscription {name!r} at offset {offset}: its format is not defined") from exc
    while fields and fields[-1][0].startswith("_padding"):
        fields.pop()  # a record does not carry its trailing padding
    if ("timestamp", "uint64_t") not in fields:  # pyulog reads a uint64 there, whatever the field is
        raise NotFramable(f"subscription {name!r} has no uint64_t timestamp field")
    try:
        dtype = np.dtype([(n, _TYPES[t][1]) for n, t in fields]).newbyteorder("<")
    except ValueError as exc:  # a field name twice
        raise NotFramable(f"subscription {name!r}: {exc}") from exc
    return Subscription(msg_id, multi_id, name, dtype, int(dtype.fields["timestamp"][1]), segment)
