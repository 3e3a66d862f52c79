"""A log's ``meta.json`` as a typed record: what ingest writes beside a log's lake files, and what later stages read."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime
from typing import Any

from . import lake

__all__ = ["Configuration", "LogMeta", "read_log_meta", "write_log_meta"]

_IDENTITY = ("log_id", "sha256", "aircraft_id", "format", "source_path")  # what every meta.json has


@dataclass(frozen=True)
class Configuration:
    """The aircraft's configuration a log was flown in: its fingerprint and the attributes it hashes."""

    fingerprint: str
    attributes: dict[str, Any]


@dataclass(frozen=True, kw_only=True)
class LogMeta:
    """What the lake knows of one ingested file (a flight log or a mocap take).

    ``groups`` maps each canonical channel group to the topic (or reader) it came from;
    ``parameters`` are the values at the log's start and ``changed_parameters`` the
    ``(timestamp_us, name, value)`` changes after it; ``details`` keeps the format's own facts
    (a ULog's info, logged messages and raw topics, a mocap reader's options) under their keys.
    The JSON layout is flat: ``details`` are written beside the typed fields.

    Examples
    --------
    >>> m = LogMeta(log_id="0123456789abcdef", sha256="ab" * 32, aircraft_id="x", format="ulog", source_path="a.ulg")
    >>> LogMeta.from_document(m.document()) == m
    True
    """

    log_id: str
    sha256: str
    aircraft_id: str
    format: str  # "ulog", "dataflash", "mcap", "vicon-csv", "motive-csv"
    source_path: str
    start_timestamp_us: int = 0
    start_utc: datetime | None = None
    start_utc_source: str | None = None
    px4_version: str | None = None
    configuration: Configuration | None = None
    quality: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    groups: dict[str, str] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    changed_parameters: list = field(default_factory=list)
    dropouts: list = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def autopilot(self) -> str | None:
        """``"px4"`` (a ULog), ``"ardupilot"`` (a DataFlash log), None (a mocap file)."""
        return {"ulog": "px4", "dataflash": "ardupilot"}.get(self.format)

    def document(self) -> dict[str, Any]:
        """The JSON object of ``meta.json``."""
        typed = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "details"}
        typed["start_utc"] = self.start_utc.isoformat() if self.start_utc else None
        typed["configuration"] = asdict(self.configuration) if self.configuration else None
        return {**self.details, **{k: v for k, v in typed.items() if v is not None}}

    @classmethod
    def from_document(cls, document: dict[str, Any]) -> LogMeta:
        """Read a ``meta.json`` object (the keys of older lakes included: absent ones take their defaults)."""
        names = {f.name for f in fields(cls)} - {"details"}
        missing = [f.name for f in fields(cls) if f.name in _IDENTITY and f.name not in document]
        if missing:
            raise ValueError(
                f"meta.json lacks {', '.join(missing)}: the lake's record of this log is damaged; delete its "
                "folder under <lake>/logs and ingest the file again"
            )
        typed = {k: v for k, v in document.items() if k in names}
        if typed.get("start_utc"):
            typed["start_utc"] = datetime.fromisoformat(typed["start_utc"])
        if typed.get("configuration"):
            typed["configuration"] = Configuration(**typed["configuration"])
        return cls(**typed, details={k: v for k, v in document.items() if k not in names})


def read_log_meta(lake_root: str | os.PathLike, log_id: str) -> LogMeta | None:
    """A log's :class:`LogMeta`, or None when the lake does not have the log."""
    document = lake.read_meta(lake_root, log_id)
    return None if document is None else LogMeta.from_document(document)


def write_log_meta(lake_root: str | os.PathLike, meta: LogMeta) -> None:
    """Write ``meta.json`` atomically: a log is in the lake once this is written, so it is written last."""
    lake.write_json_atomic(lake.meta_path(lake_root, meta.log_id), meta.document())
