"""Reading PX4 ULog files with pyulog: topics, metadata, parameters, and the log's data-quality facts."""

from __future__ import annotations

import contextlib
import hashlib
import io
import mmap
import os
import re
import threading
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from pyulog import ULog

__all__ = ["IngestError", "ULogFile", "file_sha256", "parse_version", "read_ulog", "release_version"]


_STDOUT_SWAP = threading.Lock()


class IngestError(ValueError):
    """An input that cannot be ingested at all; the message names the file and what to do."""


@dataclass
class ULogFile:
    """A parsed ULog with everything ingest needs, and what went wrong while reading it."""

    path: Path
    sha256: str
    ulog: ULog
    warnings: list[str]
    quality: dict[str, object]
    info: dict[str, object]
    parameters: dict[str, float]
    changed_parameters: list[tuple[int, str, float]]
    default_parameters: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def start_us(self) -> int:
        return int(self.ulog.start_timestamp)


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 of the file's bytes: a log's identity forever."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_ulog(path: str | os.PathLike, sha256: str | None = None) -> ULogFile:
    """Parse a ULog; damaged files give what can be trusted plus their recorded damage.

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
    p = Path(path)
    if not p.is_file():
        raise IngestError(f"{p}: no such file")
    size = p.stat().st_size
    if size == 0:
        raise IngestError(f"{p}: the file is empty")
    with open(p, "rb") as f:
        magic = f.read(7)
    if magic != b"ULog\x01\x12\x35":
        raise IngestError(
            f"{p}: not a ULog file (its first bytes are {magic!r}, a ULog starts with b'ULog\\x01\\x12\\x35')"
        )
    out = io.StringIO()
    try:
        # redirect_stdout swaps the process-wide sys.stdout: two threads doing it at once (a flow's
        # parallel ingest tasks) restore each other's buffers and leave sys.stdout a StringIO, which
        # swallowed the demo's JSON. One parse at a time holds the swap (parsing holds the GIL anyway).
        with _STDOUT_SWAP, contextlib.redirect_stdout(out):
            ulog = ULog(str(p), None, True)
    except Exception as exc:  # pyulog raises bare exceptions on headers it cannot read
        raise IngestError(f"{p}: pyulog could not read it ({type(exc).__name__}: {exc})") from exc
    warnings = [line for line in out.getvalue().splitlines() if line.strip()]
    if not ulog.data_list:
        raise IngestError(
            f"{p}: no data message could be read ({size} bytes; pyulog: {'; '.join(warnings) or 'no warning'}): "
            "the file is cut inside its definitions or holds no data"
        )
    dropouts = list(ulog.dropouts)
    cut = _bytes_cut(p, size) if not ulog.file_corruption else None
    truncated = bool(cut) or any("end of file" in w.lower() or "truncat" in w.lower() for w in warnings)
    quality = {
        "file_corruption": bool(ulog.file_corruption),
        "dropouts": len(dropouts),
        "dropout_seconds": float(sum(d.duration for d in dropouts)) / 1e3,
        "truncated": truncated,
        "truncated_bytes": cut or 0,
        "appended_data": bool(ulog.has_data_appended),
        "size_bytes": size,
        "pyulog_warnings": len(warnings),
    }
    info = {k: (v.decode(errors="replace") if isinstance(v, bytes) else v) for k, v in ulog.msg_info_dict.items()}
    defaults = {}
    if ulog.has_default_parameters:
        for kind, name in ((0, "system"), (1, "current_setup")):
            with contextlib.suppress(Exception):
                defaults[name] = dict(ulog.get_default_parameters(kind))
    return ULogFile(
        path=p,
        sha256=sha256 or file_sha256(p),
        ulog=ulog,
        warnings=warnings,
        quality=quality,
        info=info,
        parameters=dict(ulog.initial_parameters),
        changed_parameters=[(int(t), str(n), float(v)) for t, n, v in ulog.changed_parameters],
        default_parameters=defaults,
    )


def _bytes_cut(path: Path, size: int) -> int | None:
    """How many bytes the last message lacks when the file ends inside it (pyulog drops it silently).

    Walks the message headers (uint16 size, uint8 type) from the end of the 16-byte file header.
    Appended-data files and corrupt files (pyulog resynchronises on those) are not walked: None.
    """
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        return _walk(data, size)


def _walk(data, size: int) -> int | None:
    offset = 16
    while offset + 3 <= size:
        length = data[offset] | (data[offset + 1] << 8)
        if data[offset + 2] == ord("B") and offset + 3 + length <= size and data[offset + 3 + 8] & 1:
            return None  # appended data: offsets point elsewhere
        offset += 3 + length
    if offset == size:
        return 0
    return offset + 3 - size if offset + 3 > size and offset < size else offset - size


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


def start_time_utc(log: ULogFile, user_time: datetime | None = None) -> tuple[datetime, str]:
    """The log's start in UTC and where it came from.

    ``time_ref_utc`` (seconds, when non-zero), else the first valid GPS ``time_utc_usec`` minus
    its log time, else ``user_time``, else the file's modification time.
    """
    ref = log.info.get("time_ref_utc")
    if isinstance(ref, int | float) and ref > 0:
        return datetime.fromtimestamp(float(ref), UTC), "time_ref_utc"
    for topic in ("vehicle_gps_position", "sensor_gps"):
        with contextlib.suppress(Exception):
            d = log.ulog.get_dataset(topic, 0).data
            valid = d["time_utc_usec"] > 0
            if valid.any():
                k = int(valid.argmax())
                utc_us = int(d["time_utc_usec"][k]) - (int(d["timestamp"][k]) - log.start_us)
                return datetime.fromtimestamp(utc_us / 1e6, UTC), f"{topic}.time_utc_usec"
    if user_time is not None:
        return (user_time if user_time.tzinfo else user_time.replace(tzinfo=UTC)), "user"
    return datetime.fromtimestamp(log.path.stat().st_mtime, UTC), "file_mtime"
