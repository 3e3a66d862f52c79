"""Ingesting one log into the lake: identity, canonical channels, raw topics, and metadata."""

from __future__ import annotations

import os
import re
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa

from . import lake
from .identity import configuration_attributes, fingerprint
from .meta import Configuration, LogMeta, read_log_meta, write_log_meta
from .topics import GROUPS, RULES, Rule, map_topic, rule_applies
from .ulog import (
    GPS_TOPICS,
    IngestError,
    ULogFile,
    file_sha256,
    gps_start_utc_us,
    parse_version,
    read_ulog,
    start_time_utc,
)

# The mocap readers (and pandas, which they need) are imported by the functions that use them:
# a flight log's ingest, the common case, does without them (≈ 0.4 s of a command's start-up).

__all__ = ["IngestResult", "aircraft_id_of", "ingest_dataflash", "ingest_mcap", "ingest_mocap_csv", "ingest_ulog"]


@dataclass(frozen=True)
class IngestResult:
    """What ingesting one file did."""

    path: Path
    sha256: str
    log_id: str
    aircraft_id: str
    groups: dict[str, str] = field(default_factory=dict)  # canonical group → the topic it came from
    raw_topics: tuple[str, ...] = ()
    quality: dict[str, object] = field(default_factory=dict)
    already_ingested: bool = False
    warnings: tuple[str, ...] = ()
    format: str = "ulog"  # ulog | dataflash | mcap | csv
    decoder: str | None = None  # a ULog's reader: "fast" (ddtune's) or "pyulog"; None when not parsed


def aircraft_id_of(info: dict[str, object], user_id: str | None) -> str:
    """The stable aircraft id: ``uuid-<sys_uuid>`` when the log has one, else ``user_id``.

    ``user_id`` is the fallback for logs without ``sys_uuid`` (SITL, old firmware, mocap files),
    never a replacement of a log's own identity: a folder of several aircraft's logs ingested
    with one ``--aircraft`` keeps them apart. Renaming an aircraft is the store's (its name).
    Raises IngestError when neither exists.
    """
    uuid = re.sub(r"[^0-9a-z]", "", str(info.get("sys_uuid") or "").strip().lower())
    if uuid:
        return f"uuid-{uuid}"
    if user_id:
        if not re.fullmatch(r"[A-Za-z0-9._-]{1,64}", user_id):
            raise IngestError(f"aircraft id {user_id!r} must be 1–64 letters, digits, '.', '_' or '-'")
        return user_id
    raise IngestError("the log has no sys_uuid (a SITL or old log): give the aircraft an id with --aircraft")


def ingest_ulog(
    path: str | os.PathLike,
    lake_root: str | os.PathLike,
    *,
    aircraft_id: str | None = None,
    start_utc: datetime | None = None,
    attributes: dict[str, object] | None = None,
    decoder: str = "auto",
) -> IngestResult:
    """Ingest a ULog into the lake; ingesting the same bytes again is a no-op (hashed, never re-parsed).

    Canonical groups come from the topic map (:mod:`ingest.topics`, instance 0 of each topic).
    Every topic and instance is also kept whole under ``<lake>/raw/<topic>[_<instance>]`` (fields
    ``a[0]`` become ``a_0``), mapped ones included, so that no parsed field is lost. Times: ``t`` in
    seconds since the log's start, from ``timestamp_sample`` where the topic has it (when the
    value was true: a torque setpoint carries its gyro sample's) and ``timestamp`` otherwise;
    ``timestamp_us`` as logged, ``timestamp_sample_us`` where the topic has it. ``meta.json`` is
    written last, so a log without it is incomplete and is ingested again. ``decoder``: which
    ULog reader (:func:`ingest.ulog.read_ulog`); the lake is the same whichever reads the file.
    Topics are read and written one at a time (the fast path decodes them in bounded batches).
    """
    # hash first: a log already in the lake is never parsed again
    sha, log_id, done = _identity(Path(path), lake_root)
    if done is not None:
        return _reconfigured(done, lake_root, attributes)
    log = read_ulog(path, sha256=sha or None, decoder=decoder)
    aid = aircraft_id_of(log.info, aircraft_id)
    fields = {(t.name, t.multi_id): t.fields for t in log.topics}
    chosen: dict[str, Rule] = {}  # group → the first rule whose topic (instance 0) has its fields
    for group in GROUPS:
        for rule in (r for r in RULES if r.group == group):
            topic_fields = fields.get((rule.topic, 0), ())
            if "timestamp" in topic_fields and rule_applies(rule, topic_fields):
                chosen[group] = rule
                break
    gps: dict[str, int | None] = {}
    read: dict[str, int] = {}  # rows of each topic instance so far: its chunks come one after another
    with lake.TableWriter() as writer:  # Parquet is written while the next chunk is decoded
        for topic, data in log.iter_topics():
            read[topic.raw_name] = read.get(topic.raw_name, 0) + len(next(iter(data.values()), ()))
            more = read[topic.raw_name] < topic.rows  # row groups of one file until the topic's last chunk
            times = _times(log, data)  # shared by the raw table and the groups the topic fills
            raw_columns = {k.replace("[", "_").replace("]", ""): v for k, v in data.items() if k != "timestamp"}
            raw_path = lake.channel_path(lake_root, topic.raw_name, aid, log_id, raw=True)
            writer.put(raw_path, _table(times, raw_columns), more)
            for group, rule in chosen.items():
                if (rule.topic, 0) == (topic.name, topic.multi_id):
                    group_path = lake.channel_path(lake_root, group, aid, log_id)
                    writer.put(group_path, _table(times, map_topic(rule, data)), more)
            if topic.multi_id == 0 and topic.name in GPS_TOPICS and gps.get(topic.name) is None:
                gps[topic.name] = gps_start_utc_us(data, log.start_us)  # the first chunk with a valid fix gives it
            del data, raw_columns  # the chunk's arrays go before the next chunk is decoded
        groups = {group: rule.topic for group, rule in chosen.items()}
        raw = [t.raw_name for t in log.topics]
        start, source = start_time_utc(log, start_utc, gps)
        config = configuration_attributes(log.parameters, log.info, attributes)
        meta = LogMeta(
            log_id=log_id,
            sha256=log.sha256,
            aircraft_id=aid,
            format="ulog",
            source_path=str(log.path),
            start_timestamp_us=log.start_us,
            start_utc=start,
            start_utc_source=source,
            px4_version=parse_version(log.info),
            configuration=Configuration(fingerprint(config), config),
            quality=log.quality,
            warnings=log.warnings,
            groups=groups,
            parameters=log.parameters,
            changed_parameters=log.changed_parameters,
            dropouts=log.dropouts,
            details={
                "info": log.info,
                "default_parameters": log.default_parameters,
                "logged_messages": log.logged_messages,
                "raw_topics": raw,
            },
        )
        writer.wait()  # every part whole before the meta.json that marks the log complete
        write_log_meta(lake_root, meta)
    return IngestResult(
        log.path,
        log.sha256,
        log_id,
        aid,
        groups,
        tuple(raw),
        log.quality,
        False,
        tuple(log.warnings),
        decoder=log.decoder,
    )


def ingest_dataflash(
    path: str | os.PathLike,
    lake_root: str | os.PathLike,
    *,
    aircraft_id: str | None = None,
    start_utc: datetime | None = None,
    attributes: dict[str, object] | None = None,
) -> IngestResult:
    """Ingest an ArduPilot DataFlash log into the lake; the same bytes again are a no-op.

    Canonical groups come from :mod:`ingest.ardupilot_messages` (SI units, the PX4 map's columns),
    plus ``system_id`` (SYSTEMID's injection) and ``flight_mode``; every message type and instance
    is kept whole under ``<lake>/raw/<TYPE>[_<instance>]``. ``t`` counts seconds from the log's
    first message, ``timestamp_us`` is ``TimeUS``. The aircraft is the board's UID from the boot
    messages (``ap-<uid>``), else a non-default ``SYSID_THISMAV`` (``mav-<n>``), else
    ``aircraft_id``. The start time is the first GPS fix's, else ``start_utc``, else the file's
    modification time. ``meta.json`` is written last.
    """
    from .ardupilot_messages import canonical_groups, system_id_group
    from .dataflash import read_dataflash
    from .identity import ardupilot_configuration_attributes

    sha, log_id, done = _identity(Path(path), lake_root)
    if done is not None:
        return _reconfigured(done, lake_root, attributes)
    log = read_dataflash(path, sha256=sha or None)
    aid = _ardupilot_aircraft(log, aircraft_id)
    groups = canonical_groups(log.tables, log.units, log.warnings)
    sysid = system_id_group(log.tables.get(("SIDD", None), {}), log.systemid)
    if sysid is not None:
        groups["system_id"] = ("SIDD", sysid)
    if log.modes:  # the modes as read (Copter 3.2's MODE has Mode, the number, and no ModeNum)
        times, numbers, reasons = (np.array(column) for column in zip(*log.modes, strict=True))
        groups["flight_mode"] = ("MODE", {"timestamp_us": times, "mode": numbers, "reason": reasons})
    raw = []
    with lake.TableWriter() as writer:
        for (name, instance), table in log.tables.items():
            raw_name = name if instance is None else f"{name}_{instance}"
            raw.append(raw_name)
            writer.put(lake.channel_path(lake_root, raw_name, aid, log_id, raw=True), _dataflash_table(log, table))
        for group, (_, table) in groups.items():
            writer.put(lake.channel_path(lake_root, group, aid, log_id), _dataflash_table(log, table))
        gps = log.start_utc()
        if gps is not None:
            start, source = gps
        elif start_utc is not None:
            start, source = (start_utc if start_utc.tzinfo else start_utc.replace(tzinfo=UTC)), "user"
        else:
            start, source = datetime.fromtimestamp(log.path.stat().st_mtime, UTC), "file_mtime"
        firmware, board = log.firmware, log.board
        config = ardupilot_configuration_attributes(log.parameters, firmware, board, attributes)
        meta = LogMeta(
            log_id=log_id,
            sha256=log.sha256,
            aircraft_id=aid,
            format="dataflash",
            source_path=str(log.path),
            start_timestamp_us=log.start_us,
            start_utc=start,
            start_utc_source=source,
            configuration=Configuration(fingerprint(config), config),
            quality=log.quality,
            warnings=log.warnings,
            groups={group: message for group, (message, _) in groups.items()},
            parameters=log.parameters,
            changed_parameters=log.changed_parameters,
            details={
                "autopilot": "ardupilot",
                "firmware": " ".join(firmware) if firmware else None,
                "board": list(board) if board else None,
                "logged_messages": [{"timestamp_us": t, "message": m} for t, m in log.messages],
                "modes": [list(m) for m in log.modes],
                "systemid": [asdict(r) for r in log.systemid],
                "raw_topics": raw,
            },
        )
        writer.wait()  # every part whole before the meta.json that marks the log complete
        write_log_meta(lake_root, meta)
    return IngestResult(
        log.path, log.sha256, log_id, aid, meta.groups, tuple(raw), log.quality, False, tuple(log.warnings),
        format="dataflash",
    )  # fmt: skip


def _ardupilot_aircraft(log, user_id: str | None) -> str:
    """``ap-<board uid>``, else ``mav-<SYSID_THISMAV>`` when set off its default 1, else the user's id."""
    board = log.board
    if board is not None:
        return f"ap-{board[1]}"
    mav = log.parameters.get("SYSID_THISMAV")
    if mav is not None and int(mav) != 1:
        return f"mav-{int(mav)}"
    if user_id:
        return aircraft_id_of({}, user_id)
    raise IngestError(
        f"{log.path}: the log names no board id (no boot MSG line with the board's UID) and SYSID_THISMAV is the "
        "default 1: give the aircraft an id with --aircraft"
    )


def _dataflash_table(log, columns: dict[str, np.ndarray]) -> pa.Table:
    ts = np.asarray(columns["timestamp_us"], dtype=np.int64)
    rest = {k: v for k, v in columns.items() if k != "timestamp_us"}
    return lake.arrow_table({"t": (ts - log.start_us) / 1e6, "timestamp_us": ts, **rest})


def ingest_mcap(
    path: str | os.PathLike,
    lake_root: str | os.PathLike,
    *,
    aircraft_id: str,
    frame_pair: tuple[str, str] | None = None,
    units: str = "m",
) -> IngestResult:
    """Ingest a ROS 2 bag's pose streams into the lake's ``mocap_pose`` group (NED/FRD, one ``source`` each).

    ``t`` counts seconds from the bag's first message (log time); ``timestamp_us`` is the log
    time, ``timestamp_sample_us`` the message's header stamp (often another clock: aligning it
    to a flight log is a later step, so ``time_offset_s`` is 0 here). Bags carry no vehicle
    identity: ``aircraft_id`` is required. Positions are metres (ROS REP 103) unless ``units="mm"``.
    Idempotent on the file's sha256.
    """
    scale = _length_scale(units)
    p = Path(path)
    options = _reader_options(units=units, frame_pair=list(frame_pair) if frame_pair else None)
    sha, log_id, done = _identity(p, lake_root, options)
    if done is not None:
        return done
    aid = aircraft_id_of({}, aircraft_id)
    import pandas as pd

    from .rosbag import read_mcap_poses

    poses = read_mcap_poses(p, frame_pair)
    if not poses.sources:
        if poses.quality.get("truncated"):
            raise IngestError(
                f"{p}: the bag is truncated or damaged and no complete chunk with a pose stream could be recovered "
                f"({poses.quality.get('messages', 0)} messages read before the damage): re-copy the bag"
            )
        seen = ", ".join(poses.quality.get("ignored_channels", [])) or "none"
        raise IngestError(
            f"{p}: no pose stream (PoseStamped, Odometry, /tf, RigidBodies, VehicleOdometry); its channels: {seen}"
        )
    first = min(int(f["log_time_ns"].iloc[0]) for f in poses.sources.values())
    parts = []
    for source, f in poses.sources.items():
        parts.append(
            pd.DataFrame(
                {
                    "t": (f["log_time_ns"].to_numpy() - first) / 1e9,
                    "timestamp_us": f["log_time_ns"].to_numpy() // 1000,
                    "timestamp_sample_us": f["stamp_ns"].to_numpy() // 1000,
                    "x": f["x"] * scale,
                    "y": f["y"] * scale,
                    "z": f["z"] * scale,
                    "qw": f["qw"],
                    "qx": f["qx"],
                    "qy": f["qy"],
                    "qz": f["qz"],
                    "source": source,
                    "time_offset_s": 0.0,
                }
            )
        )
    table = pa.Table.from_pandas(pd.concat(parts, ignore_index=True), preserve_index=False)
    with lake.TableWriter() as writer:  # the part and the meta.json, or nothing
        writer.put(lake.channel_path(lake_root, "mocap_pose", aid, log_id), table)
        quality = {**poses.quality, "warnings": len(poses.warnings)}
        meta = LogMeta(
            log_id=log_id,
            sha256=sha,
            aircraft_id=aid,
            format="mcap",
            source_path=str(p),
            start_timestamp_us=first // 1000,
            quality=quality,
            warnings=poses.warnings,
            groups={"mocap_pose": "mcap"},
            details={"sources": {s: len(f) for s, f in poses.sources.items()}, "reader_options": options},
        )
        writer.wait()  # every part whole before the meta.json that marks the log complete
        write_log_meta(lake_root, meta)
    return IngestResult(p, sha, log_id, aid, {"mocap_pose": "mcap"}, (), quality, False, tuple(poses.warnings))


def ingest_mocap_csv(
    path: str | os.PathLike,
    lake_root: str | os.PathLike,
    *,
    aircraft_id: str,
    units: str | None = None,
    up: str | None = None,
) -> IngestResult:
    """Ingest a mocap CSV take into ``mocap_pose`` (NED/FRD, one ``source`` per rigid body or subject).

    Vicon Nexus trajectory exports (a ``Trajectories`` section; subjects fitted from their
    markers, :mod:`ingest.vicon`, up axis default ``z``) and OptiTrack Motive exports
    (:mod:`ingest.motive`, up axis default ``y``). ``t`` and ``timestamp_us`` are the take's own
    clock; aligning it to a flight log is :func:`ingest.pairing.pair_mocap` (``time_offset_s`` 0
    here). Idempotent on the file's sha256.
    """
    p = Path(path)
    options = _reader_options(units=units, up=up)
    sha, log_id, done = _identity(p, lake_root, options)
    if done is not None:
        return done
    aid = aircraft_id_of({}, aircraft_id)
    import pandas as pd

    from .motive import read_motive_csv
    from .vicon import is_vicon_csv, read_vicon_csv

    if p.is_file() and is_vicon_csv(p):
        take = read_vicon_csv(p, units=units, up=up or "z")
        fmt, extra = "vicon-csv", {"rate_hz": take.rate}
    else:
        take = read_motive_csv(p, units=units, up=up or "y")
        fmt, extra = "motive-csv", {"settings": take.settings}
    parts = [
        f.assign(
            t=f["time_s"],
            timestamp_us=(f["time_s"] * 1e6).round().astype("int64"),
            source=f"{p.name}:{body}",
            time_offset_s=0.0,
        ).drop(columns="time_s")
        for body, f in take.bodies.items()
    ]
    frame = pd.concat(parts, ignore_index=True)[
        ["t", "timestamp_us", "x", "y", "z", "qw", "qx", "qy", "qz", "source", "time_offset_s"]
    ]
    with lake.TableWriter() as writer:  # the part and the meta.json, or nothing
        writer.put(
            lake.channel_path(lake_root, "mocap_pose", aid, log_id), pa.Table.from_pandas(frame, preserve_index=False)
        )
        quality = {"occluded_frames": take.occluded}
        meta = LogMeta(
            log_id=log_id,
            sha256=sha,
            aircraft_id=aid,
            format=fmt,
            source_path=str(p),
            quality=quality,
            groups={"mocap_pose": "csv"},
            details={**extra, "reader_options": options},
        )
        writer.wait()  # every part whole before the meta.json that marks the log complete
        write_log_meta(lake_root, meta)
    return IngestResult(p, sha, log_id, aid, {"mocap_pose": "csv"}, (), quality, False)


def _length_scale(units: str) -> float:
    scales = {"m": 1.0, "mm": 1e-3}
    if units not in scales:
        raise IngestError(f"length units must be 'm' or 'mm', got {units!r}")
    return scales[units]


def _reconfigured(done: IngestResult, lake_root, attributes: dict[str, object] | None) -> IngestResult:
    """A log already in the lake takes the attributes given now (a spec's ``[aircraft] attributes``).

    The configuration is what the user says the aircraft carried, and they may say it after the
    first ingest: the log's parameters are read again from its meta.json and the new fingerprint
    replaces the old one there (the store follows, through the log's registration). No
    attributes given leaves the configuration as it is.
    """
    if not attributes:
        return done
    meta = read_log_meta(lake_root, done.log_id)
    assert meta is not None
    config = configuration_attributes(meta.parameters, meta.details.get("info", {}), attributes)
    before = meta.configuration
    if before is not None and config == before.attributes:
        return done
    now = Configuration(fingerprint(config), config)
    write_log_meta(lake_root, replace(meta, configuration=now))
    given = ", ".join(f"{k}={v}" for k, v in attributes.items())
    old = before.fingerprint if before else "none"
    note = f"configuration {old} → {now.fingerprint}: the attributes given now ({given}) apply"
    return replace(done, warnings=(*done.warnings, note))


def _reader_options(**options) -> dict[str, object]:
    """The reader options a caller gave (None: not given), which are part of what was ingested."""
    return {k: v for k, v in options.items() if v is not None}


def _identity(p: Path, lake_root, options: dict[str, object] | None = None) -> tuple[str, str, IngestResult | None]:
    """(sha256, log id, the earlier result when the lake already has these bytes read this way).

    A mocap file read with other options than the lake's copy (``--units mm`` after ``m``
    proved wrong) is read again: its bytes alone do not say what was ingested. Options not given
    now accept whatever the lake's copy was read with.
    """
    sha = file_sha256(p) if p.is_file() else ""
    log_id = lake.log_id_of(sha) if sha else ""
    existing = read_log_meta(lake_root, log_id) if sha else None
    stored = existing.details.get("reader_options", {}) if existing else {}
    if options and any(stored.get(k) != v for k, v in options.items()):
        return sha, log_id, None
    if existing is not None and existing.sha256 == sha:
        earlier = IngestResult(
            p,
            sha,
            log_id,
            existing.aircraft_id,
            existing.groups,
            tuple(existing.details.get("raw_topics", ())),
            existing.quality,
            True,
        )
        return sha, log_id, earlier
    return sha, log_id, None


def _times(log: ULogFile, data: dict) -> dict[str, np.ndarray]:
    """A topic's time columns: ``t`` (s since the log's start), ``timestamp_us``, ``timestamp_sample_us``.

    None of them for a topic without ``timestamp`` (a damaged format): it is kept raw, off the time axis.
    """
    if "timestamp" not in data:
        return {}
    ts = np.asarray(data["timestamp"], dtype=np.int64)
    when = ts
    out = {"timestamp_us": ts}
    if "timestamp_sample" in data:
        sample = np.asarray(data["timestamp_sample"], dtype=np.int64)
        out["timestamp_sample_us"] = sample
        # the sample time is when the value was true (a torque setpoint carries its gyro sample's)
        when = np.where(sample > 0, sample, ts)
    return {"t": (when - log.start_us) / 1e6, **out}


def _table(times: dict[str, np.ndarray], columns: dict[str, np.ndarray]) -> pa.Table:
    return lake.arrow_table({**times, **{k: v for k, v in columns.items() if k not in times}})
