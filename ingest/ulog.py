"""Reading PX4 ULog files (ddtune's fast decoder or pyulog): topics, metadata, parameters, and data-quality facts."""

from __future__ import annotations

import contextlib
import hashlib
import mmap
import os
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .console import captured
from .ulog_decode import CHUNK_ROWS, FastULog, NotFramable
from .ulog_framing import bytes_missing

__all__ = [
    "GPS_TOPICS",
    "IngestError",
    "TopicInstance",
    "ULogFile",
    "file_head",
    "file_sha256",
    "gps_start_utc_us",
    "parse_version",
    "read_ulog",
    "release_version",
    "start_time_utc",
]


_LEVELS = dict(enumerate(("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG"), 48))


class IngestError(ValueError):
    """An input that cannot be ingested at all; the message names the file and what to do."""


@dataclass(frozen=True)
class TopicInstance:
    """One logged topic instance: its name, instance, field names (pyulog's) and number of records."""

    name: str
    multi_id: int
    fields: tuple[str, ...]
    rows: int

    @property
    def raw_name(self) -> str:
        """The lake's name for it under ``raw/``: the topic, with ``_<instance>`` from instance 1 on."""
        return self.name if self.multi_id == 0 else f"{self.name}_{self.multi_id}"


@dataclass
class ULogFile:
    """A parsed ULog with everything ingest needs, and what went wrong while reading it.

    The same facts whichever reader produced them (``decoder``: ``"fast"``, ddtune's own, or
    ``"pyulog"``, with ``decoder_reason`` saying why pyulog read it). Topic values are read by
    :meth:`iter_topics`, a batch at a time on the fast path.
    """

    path: Path
    sha256: str
    warnings: list[str]
    quality: dict[str, object]
    info: dict[str, object]
    parameters: dict[str, float]
    changed_parameters: list[tuple[int, str, float]]
    start_us: int
    topics: tuple[TopicInstance, ...]
    logged_messages: list[dict[str, object]]
    dropouts: list[dict[str, int]]
    default_parameters: dict[str, dict[str, float]] = field(default_factory=dict)
    decoder: str = "pyulog"
    decoder_reason: str | None = None
    _source: object = None

    def iter_topics(self, rows: int = CHUNK_ROWS) -> Iterator[tuple[TopicInstance, dict[str, np.ndarray]]]:
        """Every topic instance's fields (pyulog's names: ``x[0]``, ``a.b``), in (name, instance) order.

        A topic comes as consecutive chunks of at most ``rows`` records (at least one), whose lengths
        add up to its ``rows``; drop each chunk's arrays before taking the next, or they add up.
        """
        if self.decoder == "fast":
            topics = {(t.name, t.multi_id): t for t in self.topics}
            for sub, columns in self._source.iter_topics(rows):
                yield topics[(sub.name, sub.multi_id)], columns
        else:
            for topic, d in zip(self.topics, self._source.data_list, strict=True):
                for a in range(0, max(topic.rows, 1), rows):  # views of pyulog's arrays, which it holds whole
                    yield topic, {k: v[a : a + rows] for k, v in d.data.items()}

    def dataset(self, name: str, multi_id: int = 0) -> dict[str, np.ndarray]:
        """One topic instance's fields (KeyError when the log has none)."""
        if self.decoder == "fast":
            return self._source.columns(name, multi_id)
        for d in self._source.data_list:
            if (d.name, d.multi_id) == (name, multi_id):
                return d.data
        raise KeyError(f"{self.path}: no topic {name!r} instance {multi_id}")


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 of the file's bytes: a log's identity forever."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_head(path: str | os.PathLike, n: int) -> tuple[Path, int, bytes]:
    """(path, size, its first ``n`` bytes) of a log file; IngestError when it is missing or empty."""
    p = Path(path)
    if not p.is_file():
        raise IngestError(f"{p}: no such file")
    size = p.stat().st_size
    if size == 0:
        raise IngestError(f"{p}: the file is empty")
    with open(p, "rb") as f:
        return p, size, f.read(n)


def read_ulog(path: str | os.PathLike, sha256: str | None = None, decoder: str = "auto") -> ULogFile:
    """Parse a ULog; damaged files give what can be trusted plus their recorded damage.

    ``decoder``: ``"fast"`` reads the file with ddtune's own decoder (:mod:`ingest.ulog_decode`)
    unless it cannot read it exactly as pyulog would (corruption, unknown flags, ...: then pyulog
    reads it and ``decoder_reason`` says why); ``"pyulog"`` always uses pyulog; ``"auto"`` (the
    default) is ``"fast"``, quicker than pyulog at every size. The facts are the same.

    pyulog prints its warnings to standard output: they are captured into ``warnings``.
    ``quality`` records ``file_corruption`` (pyulog skipped messages), ``dropouts`` (count and
    total duration in seconds, from the logger's dropout messages), ``truncated`` (the file ends
    mid-message: pyulog stops silently, detected from its warnings or a last message that runs
    past the end) and ``appended_data``. ``sha256``: the file's, when the caller hashed it already.

    Raises
    ------
    IngestError
        The file is empty, not a ULog, or unreadable; the message says which.
    """
    if decoder not in ("auto", "fast", "pyulog"):
        raise ValueError(f"decoder {decoder!r}: expected 'auto', 'fast' or 'pyulog'")
    p, size, magic = file_head(path, 7)
    if magic != b"ULog\x01\x12\x35":
        raise IngestError(
            f"{p}: not a ULog file (its first bytes are {magic!r}, a ULog starts with b'ULog\\x01\\x12\\x35')"
        )
    reason = None
    if decoder != "pyulog":
        try:
            return _from_fast(p, sha256 or file_sha256(p), FastULog.read(p))
        except NotFramable as exc:
            reason = str(exc)
        except Exception as exc:  # the fast path's own fault, or a file it cannot map: pyulog reads it
            reason = f"the fast path failed ({type(exc).__name__}: {exc})"
    return _from_pyulog(p, sha256 or file_sha256(p), size, reason)


def _from_fast(p: Path, sha256: str, fast) -> ULogFile:
    if not fast.subscriptions:
        raise IngestError(f"{p}: no data message could be read ({fast.size} bytes): the file holds no data")
    dropouts = [{"timestamp_us": int(t), "duration_ms": int(d)} for t, d in fast.dropouts]
    quality = _quality(
        corrupt=False,
        dropouts=dropouts,
        cut=fast.missing_bytes,
        appended=fast.has_data_appended,
        size=fast.size,
        warnings=[],
    )
    defaults = {}
    if fast.has_default_parameters:
        defaults = {name: dict(fast.default_parameters.get(kind, {})) for kind, name in _DEFAULT_KINDS}
    return ULogFile(
        path=p,
        sha256=sha256,
        warnings=[],
        quality=quality,
        info=_info(fast.info),
        parameters=dict(fast.initial_parameters),
        changed_parameters=[(int(t), str(n), float(v)) for t, n, v in fast.changed_parameters],
        start_us=int(fast.start_timestamp),
        topics=tuple(TopicInstance(s.name, s.multi_id, s.dtype.names, s.count) for s in fast.subscriptions),
        logged_messages=[_logged(t, level, text) for t, level, text in fast.logged_messages],
        dropouts=dropouts,
        default_parameters=defaults,
        decoder="fast",
        _source=fast,
    )


class _LoopingError(RuntimeError):
    """pyulog went round in circles (not one of the errors it catches, so it escapes its loops)."""


class _Watched:
    """The file pyulog reads, stopped once it has read it several times over.

    pyulog skips a damaged definition by seeking back 2 + its claimed size after the read; when the read
    hit the end of the file, that lands *before* the header and it reads the same bytes for ever (found
    by fuzzing a ULog with a flipped byte near its end). A whole read is about one pass (two with
    appended data); more than ``_PASSES`` is a loop.
    """

    _PASSES = 6

    def __init__(self, f, size: int) -> None:
        self._f = f
        self._budget = self._PASSES * size + (1 << 20)

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self._budget -= max(len(data), 1)
        if self._budget < 0:
            raise _LoopingError(
                "pyulog kept re-reading a damaged stretch of the file (a message whose size runs past the end): "
                "the log is corrupt there; re-copy it from the vehicle, or cut it before the damage"
            )
        return data

    def __getattr__(self, name: str):  # seek, tell, close, …: the file's own
        return getattr(self._f, name)


def _numeric_changes(changes, warnings: list[str]) -> list[tuple[int, str, float]]:
    """pyulog's parameter changes as numbers; one whose value is not a number (a damaged message) is dropped, said."""
    out = []
    for t, name, value in changes:
        try:
            out.append((int(t), str(name), float(value)))
        except (TypeError, ValueError):
            warnings.append(f"a change of parameter {str(name)[:40]!r} has no numeric value (a damaged message)")
    return out


def _from_pyulog(p: Path, sha256: str, size: int, reason: str | None) -> ULogFile:
    from pyulog import ULog

    try:
        with captured() as out, open(p, "rb") as raw:  # pyulog prints its warnings: they become the log's
            ulog = ULog(_Watched(raw, size), None, True)
    except _LoopingError as exc:
        raise IngestError(f"{p}: {exc}") from None
    except Exception as exc:  # pyulog raises bare exceptions on headers it cannot read
        raise IngestError(f"{p}: pyulog could not read it ({type(exc).__name__}: {exc})") from exc
    warnings = [line for line in out.getvalue().splitlines() if line.strip()]
    if not ulog.data_list:
        raise IngestError(
            f"{p}: no data message could be read ({size} bytes; pyulog: {'; '.join(warnings) or 'no warning'}): "
            "the file is cut inside its definitions or holds no data"
        )
    dropouts = [{"timestamp_us": int(d.timestamp), "duration_ms": int(d.duration)} for d in ulog.dropouts]
    cut = _bytes_cut(p, size) if not ulog.file_corruption else None
    truncated = bool(cut) or any("end of file" in w.lower() or "truncat" in w.lower() for w in warnings)
    quality = _quality(
        corrupt=bool(ulog.file_corruption),
        dropouts=dropouts,
        cut=cut or 0,
        appended=bool(ulog.has_data_appended),
        size=size,
        warnings=warnings,
        truncated=truncated,
    )
    defaults = {}
    if ulog.has_default_parameters:
        for kind, name in _DEFAULT_KINDS:
            with contextlib.suppress(Exception):
                defaults[name] = dict(ulog.get_default_parameters(kind))
    return ULogFile(
        path=p,
        sha256=sha256,
        warnings=warnings,
        quality=quality,
        info=_info(ulog.msg_info_dict),
        parameters=dict(ulog.initial_parameters),
        changed_parameters=_numeric_changes(ulog.changed_parameters, warnings),
        start_us=int(ulog.start_timestamp),
        topics=tuple(
            TopicInstance(d.name, d.multi_id, tuple(d.data), len(next(iter(d.data.values())))) for d in ulog.data_list
        ),
        logged_messages=[_logged(m.timestamp, m.log_level, m.message) for m in ulog.logged_messages],
        dropouts=dropouts,
        default_parameters=defaults,
        decoder="pyulog",
        decoder_reason=reason,
        _source=ulog,
    )


_DEFAULT_KINDS = ((0, "system"), (1, "current_setup"))


def _quality(
    *,
    corrupt: bool,
    dropouts: list[dict[str, int]],
    cut: int,
    appended: bool,
    size: int,
    warnings: list[str],
    truncated: bool | None = None,
) -> dict[str, object]:
    return {
        "file_corruption": corrupt,
        "dropouts": len(dropouts),
        "dropout_seconds": float(sum(d["duration_ms"] for d in dropouts)) / 1e3,
        "truncated": bool(cut) if truncated is None else truncated,
        "truncated_bytes": cut,
        "appended_data": appended,
        "size_bytes": size,
        "pyulog_warnings": len(warnings),
    }


def _info(raw: dict[str, object]) -> dict[str, object]:
    return {k: (v.decode(errors="replace") if isinstance(v, bytes) else v) for k, v in raw.items()}


def _logged(timestamp: int, level: int, message: str) -> dict[str, object]:
    """A logged string as meta.json keeps it; ULog stores the level as the ASCII digit '0'–'7'."""
    return {"timestamp_us": int(timestamp), "level": _LEVELS.get(level, "UNKNOWN"), "message": message}


def _bytes_cut(path: Path, size: int) -> int:
    """How many bytes the last message lacks when the file ends inside it (pyulog drops it silently).

    Walks the message headers (uint16 size, uint8 type) from the end of the 16-byte file header,
    or, when data was appended, from the last appended-data offset (where pyulog reads last).
    """
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        return _walk(data, size)


def _walk(data, size: int) -> int:
    offset = 16
    if size >= 19 + 40 and data[18] == ord("B") and data[19 + 8] & 1:  # the flag bits: data appended
        appended = [o for o in struct.unpack_from("<3Q", data, 19 + 16) if o]
        if appended and appended[-1] < size:
            offset = appended[-1]
    while offset + 3 <= size:
        after = offset + 3 + (data[offset] | (data[offset + 1] << 8))
        if after > size:
            break
        offset = after
    return bytes_missing(data, offset, size)


def release_version(raw: object) -> str | None:
    """``vMAJOR.MINOR.PATCH`` from a ``ver_sw_release`` value ((major<<24)|(minor<<16)|(patch<<8)|type)."""
    if isinstance(raw, int) and raw > 0:
        return f"v{(raw >> 24) & 0xFF}.{(raw >> 16) & 0xFF}.{(raw >> 8) & 0xFF}"
    return None


def parse_version(info: dict[str, object]) -> str | None:
    """The firmware version: :func:`release_version` of ``ver_sw_release``, else the ``ver_sw`` tag."""
    release = release_version(info.get("ver_sw_release"))
    if release is not None:
        return release
    tag = str(info.get("ver_sw", ""))
    m = re.match(r"v?(\d+\.\d+\.\d+)", tag)
    return f"v{m.group(1)}" if m else None


GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")


def gps_start_utc_us(data: dict[str, np.ndarray], start_us: int) -> int | None:
    """The log's start in UTC µs from a GPS topic's first valid ``time_utc_usec``, or None."""
    if "time_utc_usec" not in data or "timestamp" not in data:
        return None
    valid = data["time_utc_usec"] > 0
    if not valid.any():
        return None
    k = int(valid.argmax())
    return int(data["time_utc_usec"][k]) - (int(data["timestamp"][k]) - start_us)


def start_time_utc(
    log: ULogFile, user_time: datetime | None = None, gps_utc_us: dict[str, int | None] | None = None
) -> tuple[datetime, str]:
    """The log's start in UTC and where it came from.

    ``time_ref_utc`` (seconds, when non-zero), else the first valid GPS ``time_utc_usec`` minus
    its log time (``gps_utc_us``: :func:`gps_start_utc_us` of each :data:`GPS_TOPICS` topic's
    instance 0, gathered while the topics are read; read here when not given), else
    ``user_time``, else the file's modification time.
    """
    ref = log.info.get("time_ref_utc")
    if isinstance(ref, int | float) and ref > 0:
        return datetime.fromtimestamp(float(ref), UTC), "time_ref_utc"
    for topic in GPS_TOPICS:
        if gps_utc_us is not None:
            utc_us = gps_utc_us.get(topic)
        elif any((t.name, t.multi_id) == (topic, 0) for t in log.topics):
            utc_us = gps_start_utc_us(log.dataset(topic), log.start_us)
        else:
            utc_us = None
        if utc_us is not None:
            return datetime.fromtimestamp(utc_us / 1e6, UTC), f"{topic}.time_utc_usec"
    if user_time is not None:
        return (user_time if user_time.tzinfo else user_time.replace(tzinfo=UTC)), "user"
    return datetime.fromtimestamp(log.path.stat().st_mtime, UTC), "file_mtime"
