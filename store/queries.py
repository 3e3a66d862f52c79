"""Analyst queries: gains over time, the gains to fly now, drift across retunes, fleet statistics."""

from __future__ import annotations

import difflib
from datetime import UTC, datetime
from typing import TYPE_CHECKING

import sqlalchemy as sa

from .errors import StoreQueryError

if TYPE_CHECKING:  # pandas costs ≈ 0.5 s to import: only the functions that build frames load it
    import pandas as pd
from .schema import RUN_STATUSES, dataset, field_check, gain, log, metric, run_artefact, tuning_run, watermark
from .schema import aircraft as aircraft_table
from .schema import configuration as configuration_table

__all__ = [
    "GAIN_COLUMNS",
    "RUN_COLUMNS",
    "StoreQueryError",
    "aircraft_names",
    "drift",
    "drift_changes",
    "field_checks",
    "find_run",
    "fleet_summary",
    "gain_rows",
    "gains_over_time",
    "latest_recommended",
    "modelled_runs",
    "parse_since",
    "previous_recommended",
    "recommended_runs",
    "run_details",
    "run_rows",
    "runs",
    "watermarks",
]

# which log formats each autopilot writes (a run's autopilot is its log's)
AUTOPILOT_FORMATS = {"px4": ("ulog",), "ardupilot": ("dataflash",)}
GAIN_COLUMNS = ["time", "aircraft", "configuration", "loop", "parameter", "value", "run", "status"]




def parse_since(since: str | datetime | None) -> datetime | None:
    """A UTC datetime from ``YYYY-MM-DD`` or an ISO 8601 timestamp (naive means UTC)."""
    if since is None or isinstance(since, datetime):
        return _utc(since)
    try:
        value = datetime.fromisoformat(str(since))
    except ValueError:
        raise StoreQueryError(
            f"--since {since!r} is not a date: use YYYY-MM-DD or an ISO 8601 time such as 2026-03-01T12:00:00Z"
        ) from None
    return _utc(value)


def _utc(value: datetime | None) -> datetime | None:
    """A naive datetime read as UTC (SQLite hands times back naive; every stored time is UTC)."""
    return value if value is None or value.tzinfo else value.replace(tzinfo=UTC)


def _base():
    return sa.select(
        log.c.start_utc.label("time"),
        log.c.aircraft_id.label("aircraft"),
        configuration_table.c.fingerprint.label("configuration"),
        gain.c.loop,
        gain.c.parameter,
        gain.c.value,
        tuning_run.c.id.label("run"),
        tuning_run.c.status,
    ).select_from(
        gain.join(tuning_run, gain.c.run_id == tuning_run.c.id)
        .join(dataset, tuning_run.c.dataset_id == dataset.c.id)
        .join(log, dataset.c.log_id == log.c.id)
        .outerjoin(configuration_table, log.c.configuration_id == configuration_table.c.id)
    )


def _resolve(conn: sa.Connection, column, name: str, what: str, label_column=None) -> list:
    """Ids whose ``column`` (or ``label_column``) equals ``name``; else an error with close matches.

    An exact match wins; then a match regardless of case (``Alpha`` finds the aircraft named
    ``alpha``), on the id and on the label.
    """
    ids = [r[0] for r in conn.execute(sa.select(column).where(column == name).distinct())]
    if not ids and label_column is not None:
        ids = [r[0] for r in conn.execute(sa.select(column).where(label_column == name).distinct())]
    for candidate in (column, label_column):
        if not ids and candidate is not None:
            match = sa.func.lower(candidate) == name.lower()
            ids = [r[0] for r in conn.execute(sa.select(column).where(match).distinct())]
    if ids:
        return ids
    known_ids = [str(r[0]) for r in conn.execute(sa.select(column).distinct())]
    known = list(known_ids)
    if label_column is not None:
        known += [str(r[0]) for r in conn.execute(sa.select(label_column).distinct()) if r[0]]
    close = difflib.get_close_matches(name, known, n=5, cutoff=0.5)
    count = len(set(known_ids))  # an aircraft's id and its name are one aircraft
    plural = what if what == "aircraft" or count == 1 else f"{what}s"  # "6 aircraft", "1 parameter"
    hint = f"; close matches: {', '.join(close)}" if close else f"; the store has {count} {plural}"
    raise StoreQueryError(f"no {what} {name!r} in the store{hint}")


def gains_over_time(
    engine: sa.Engine,
    aircraft: str | None = None,
    configuration: str | None = None,
    parameter: str | None = None,
    since: str | datetime | None = None,
    status: str | None = "recommended",
    autopilot: str | None = None,
) -> pd.DataFrame:
    """Every stored gain, with the UTC start of the log its run tuned, oldest first.

    ``aircraft`` is the stable id or the name; ``configuration`` the fingerprint; ``status`` None
    for every run; ``autopilot`` ``"px4"`` or ``"ardupilot"`` (the runs of that autopilot's logs).
    Columns: time, aircraft, configuration, loop, parameter, value, run, status.
    """
    return _frame(gain_rows(engine, aircraft, configuration, parameter, since, status, autopilot), GAIN_COLUMNS)


def _frame(rows: list[dict], columns: list[str]) -> pd.DataFrame:
    import pandas as pd

    frame = pd.DataFrame(rows, columns=columns)
    if not frame.empty:
        frame["time"] = pd.to_datetime(frame["time"], utc=True)
    return frame


def gain_rows(
    engine: sa.Engine,
    aircraft: str | None = None,
    configuration: str | None = None,
    parameter: str | None = None,
    since: str | datetime | None = None,
    status: str | None = "recommended",
    autopilot: str | None = None,
) -> list[dict]:
    """The rows of :func:`gains_over_time` as dicts (``time`` a UTC datetime), without pandas.

    The command line prints these: importing pandas costs a ``ddtune gains`` half a second.
    """
    since_dt = parse_since(since)
    stmt = _base()
    with engine.connect() as conn:
        if aircraft is not None:
            ids = _resolve(conn, aircraft_table.c.id, aircraft, "aircraft", aircraft_table.c.name)
            stmt = stmt.where(log.c.aircraft_id.in_(ids))
        if configuration is not None:
            _resolve(conn, configuration_table.c.fingerprint, configuration, "configuration")
            stmt = stmt.where(configuration_table.c.fingerprint == configuration)
        if parameter is not None:
            _resolve(conn, gain.c.parameter, parameter, "parameter")
            stmt = stmt.where(gain.c.parameter == parameter)
        if since_dt is not None:
            stmt = stmt.where(log.c.start_utc >= since_dt)
        if status is not None:
            _check_status(status)
            stmt = stmt.where(tuning_run.c.status == status)
        if autopilot is not None:
            if autopilot not in AUTOPILOT_FORMATS:
                raise StoreQueryError(f"autopilot {autopilot!r}: expected one of {', '.join(AUTOPILOT_FORMATS)}")
            stmt = stmt.where(log.c.format.in_(AUTOPILOT_FORMATS[autopilot]))
        order = stmt.order_by(log.c.start_utc, tuning_run.c.id, gain.c.loop, gain.c.parameter)
        rows = [dict(r) for r in conn.execute(order).mappings()]
    for r in rows:
        r["time"] = _utc(r["time"])
    return rows


def latest_recommended(
    engine: sa.Engine, aircraft: str | None = None, configuration: str | None = None
) -> pd.DataFrame:
    """The gains to fly now: for each (loop, parameter), the value of the latest recommended run.

    Latest means the run whose log started last (ties: the higher run id). Give an aircraft or a
    configuration.
    """
    if (aircraft is None) == (configuration is None):
        raise StoreQueryError("latest_recommended takes an aircraft or a configuration (one of them)")
    frame = gains_over_time(engine, aircraft=aircraft, configuration=configuration)
    if frame.empty:
        return frame
    latest = frame.sort_values(["time", "run"]).groupby(["aircraft", "loop", "parameter"], as_index=False).tail(1)
    return latest.sort_values(["aircraft", "loop", "parameter"]).reset_index(drop=True)


def drift(engine: sa.Engine, aircraft: str, parameter: str, window: str | None = None) -> pd.DataFrame:
    """How one gain moved across retunes, with the configuration changes that coincide.

    Columns: time, configuration, value, change (from the previous retune), config_changed, and
    changed_attributes (the attribute names — payload, firmware, airframe… — that differ from the
    previous retune's configuration). ``window`` limits to the last span (a pandas offset such as
    ``"90D"``) before the latest retune.
    """
    import pandas as pd

    frame = gains_over_time(engine, aircraft=aircraft, parameter=parameter)
    if frame.empty:
        return frame.assign(change=[], config_changed=[], changed_attributes=[])
    with engine.connect() as conn:
        attrs = {
            r.fingerprint: dict(r.attributes or {})
            for r in conn.execute(sa.select(configuration_table.c.fingerprint, configuration_table.c.attributes))
        }
    frame = frame.sort_values(["time", "run"]).reset_index(drop=True)
    if window is not None:
        try:
            span = pd.Timedelta(window)
        except ValueError:
            raise StoreQueryError(f"window {window!r} is not a time span: use e.g. '90D' or '12h'") from None
        frame = frame[frame["time"] >= frame["time"].max() - span].reset_index(drop=True)
    frame["change"] = frame["value"].diff()
    previous = frame["configuration"].shift(1)
    frame["config_changed"] = (frame["configuration"] != previous) & previous.notna()
    changed = []
    for now, before in zip(frame["configuration"], previous, strict=True):
        if pd.isna(before) or now == before:
            changed.append("")
            continue
        a, b = attrs.get(now, {}), attrs.get(before, {})
        changed.append(", ".join(sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))))
    frame["changed_attributes"] = changed
    return frame[["time", "configuration", "value", "change", "config_changed", "changed_attributes", "run"]]


def fleet_summary(engine: sa.Engine, parameter: str) -> pd.DataFrame:
    """Per configuration, the recommended values of one parameter: count, median, spread, outliers.

    Spread is the interquartile range; outliers are values beyond 1.5 IQR of the quartiles
    (Tukey's fences), listed with their runs.
    """
    import pandas as pd

    frame = gains_over_time(engine, parameter=parameter)
    columns = ["configuration", "count", "median", "iqr", "min", "max", "outliers", "outlier_runs"]
    if frame.empty:
        return pd.DataFrame(columns=columns)
    frame["configuration"] = frame["configuration"].fillna("(none)")
    grouped = frame.groupby("configuration")["value"]
    quartiles = grouped.quantile([0.25, 0.75]).unstack()  # one vectorised pass, not a lambda per group
    summary = grouped.agg(["size", "median", "min", "max"]).rename(columns={"size": "count"})
    summary["iqr"] = quartiles[0.75] - quartiles[0.25]
    q1 = frame["configuration"].map(quartiles[0.25])
    q3 = frame["configuration"].map(quartiles[0.75])
    iqr = q3 - q1
    frame["outlier"] = (frame["value"] < q1 - 1.5 * iqr) | (frame["value"] > q3 + 1.5 * iqr)
    outliers = frame[frame["outlier"]].groupby("configuration")["run"]
    summary["outliers"] = outliers.size().reindex(summary.index, fill_value=0)
    summary["outlier_runs"] = outliers.agg(lambda r: ",".join(str(x) for x in r)).reindex(summary.index, fill_value="")
    return summary.reset_index()[columns]


RUN_COLUMNS = [
    "run", "time", "aircraft", "name", "log_id", "loop", "kind", "status", "reason",
    "wn_inner", "wn_outer", "margin_inner", "margin_outer", "cost_inner", "cost_outer",
]  # fmt: skip
_RUN_METRICS = ("wn_inner", "wn_outer", "certificate_margin_inner", "certificate_margin_outer", "cost_inner",
                "cost_outer")  # fmt: skip


def _check_status(status: str) -> None:
    if status not in RUN_STATUSES:
        raise StoreQueryError(f"unknown status {status!r}: use one of {', '.join(RUN_STATUSES)}, or 'all'")


def runs(engine: sa.Engine, aircraft: str | None = None, status: str | None = None) -> pd.DataFrame:
    """Every tuning run, whatever its status, newest log first: what was tried and why it ended so.

    Columns (:data:`RUN_COLUMNS`): run, time (the log's UTC start), aircraft, name, log_id, loop,
    kind, status, reason, the reference models' ω_n, each loop's certificate margin and cost.
    """
    return _frame(run_rows(engine, aircraft, status), RUN_COLUMNS)


def _runs_with_their_data():
    """tuning_run joined to its dataset, log and aircraft: what every run query reads from."""
    return (
        tuning_run.join(dataset, tuning_run.c.dataset_id == dataset.c.id)
        .join(log, dataset.c.log_id == log.c.id)
        .join(aircraft_table, log.c.aircraft_id == aircraft_table.c.id)
    )


def _run_identity() -> list:
    return [
        tuning_run.c.id.label("run"),
        log.c.log_id,
        log.c.aircraft_id.label("aircraft"),
        dataset.c.loop,
        dataset.c.kind,
        tuning_run.c.status,
        tuning_run.c.reason,
    ]


def run_rows(engine: sa.Engine, aircraft: str | None = None, status: str | None = None) -> list[dict]:
    """The rows of :func:`runs` as dicts, without pandas (what ``ddtune runs`` prints)."""
    stmt = (
        sa.select(*_run_identity(), log.c.start_utc.label("time"), aircraft_table.c.name)
        .select_from(_runs_with_their_data())
        .order_by(log.c.start_utc.desc(), tuning_run.c.id.desc())
    )
    with engine.connect() as conn:
        if aircraft is not None:
            ids = _resolve(conn, aircraft_table.c.id, aircraft, "aircraft", aircraft_table.c.name)
            stmt = stmt.where(log.c.aircraft_id.in_(ids))
        if status is not None:
            _check_status(status)
            stmt = stmt.where(tuning_run.c.status == status)
        rows = [dict(r) for r in conn.execute(stmt).mappings()]
        ids = [r["run"] for r in rows]
        values: dict[tuple[int, str], float | None] = {}
        for chunk in range(0, len(ids), 500):  # bounded IN lists
            part = ids[chunk : chunk + 500]
            for run_id, name, value in conn.execute(
                sa.select(metric.c.run_id, metric.c.name, metric.c.value).where(
                    metric.c.run_id.in_(part), metric.c.name.in_(_RUN_METRICS)
                )
            ):
                values[(run_id, name)] = value
    for r in rows:
        for name in _RUN_METRICS:
            r[name.removeprefix("certificate_")] = values.get((r["run"], name))
        r["time"] = _utc(r["time"])
    return rows


def aircraft_names(engine: sa.Engine, ids) -> dict[str, str | None]:
    """{aircraft id: its name (None when unnamed)} for the ids the store knows."""
    ids = sorted(set(ids))
    if not ids:
        return {}
    with engine.connect() as conn:
        rows = conn.execute(
            sa.select(aircraft_table.c.id, aircraft_table.c.name).where(aircraft_table.c.id.in_(ids))
        ).all()
    return dict(rows)


def find_run(
    engine: sa.Engine,
    sha256: str,
    loop: str,
    kind: str,
    window: tuple[float, float],
    spec_hash: str,
    code_version: str,
) -> int | None:
    """The id of the stored run of this log's (loop, kind, window), spec hash and code version, if any."""
    stmt = (
        sa.select(tuning_run.c.id)
        .select_from(_runs_with_their_data())
        .where(
            log.c.sha256 == sha256,
            dataset.c.loop == loop,
            dataset.c.kind == kind,
            dataset.c.window_start == float(window[0]),
            dataset.c.window_end == float(window[1]),
            tuning_run.c.spec_hash == spec_hash,
            tuning_run.c.code_version == code_version,
        )
        .order_by(tuning_run.c.id)
    )
    with engine.connect() as conn:
        return conn.execute(stmt).scalars().first()


def run_details(engine: sa.Engine, run_id: int) -> dict:
    """One run as a document: its dataset, status and reason, gains, metrics and artefacts (parsed JSON)."""
    with engine.connect() as conn:
        row = conn.execute(
            sa.select(
                *_run_identity(),
                tuning_run.c.method,
                tuning_run.c.spec,
                tuning_run.c.code_version,
                tuning_run.c.started_at,
                tuning_run.c.finished_at,
                log.c.start_utc,
                aircraft_table.c.name.label("aircraft_name"),
                dataset.c.window_start,
                dataset.c.window_end,
                dataset.c.sample_time,
            )
            .select_from(_runs_with_their_data())
            .where(tuning_run.c.id == run_id)
        ).mappings().first()
        if row is None:
            raise StoreQueryError(f"no tuning run {run_id} in the store: list runs with `ddtune runs`")
        gains = conn.execute(
            sa.select(gain.c.loop, gain.c.parameter, gain.c.value, gain.c.log_value)
            .where(gain.c.run_id == run_id)
            .order_by(gain.c.id)  # as the tune listed them (the policy's order), like a fresh run's report
        ).mappings().all()
        metrics = dict(
            conn.execute(sa.select(metric.c.name, metric.c.value).where(metric.c.run_id == run_id)).all()
        )
        document = conn.execute(sa.select(run_artefact.c.document).where(run_artefact.c.run_id == run_id)).scalar()
    out = dict(row)
    for key in ("started_at", "finished_at", "start_utc"):
        out[key] = out[key].isoformat() if out[key] is not None else None
    out["window"] = [out.pop("window_start"), out.pop("window_end")]
    out["gains"] = [dict(g) for g in gains]
    out["metrics"] = metrics
    out["artefacts"] = _as_object(document)
    return out


def _as_object(document) -> dict:
    """A JSON column's value as an object (a driver may hand back the text)."""
    import json

    if isinstance(document, str | bytes):
        document = json.loads(document)
    return dict(document or {})


def watermarks(engine: sa.Engine) -> dict[str, datetime]:
    """Each aircraft's retune watermark: the start time (UTC) of the latest log a retune tuned."""
    with engine.connect() as conn:
        rows = conn.execute(sa.select(watermark.c.aircraft_id, watermark.c.last_log_start_utc)).all()
    return {aircraft_id: _utc(last) for aircraft_id, last in rows}


def previous_recommended(engine: sa.Engine, run_id: int) -> dict[str, tuple[float, int]]:
    """{parameter: (value, run)} of the latest earlier recommended gain of each of this run's parameters.

    Earlier: a log of the same aircraft and the same configuration that started before this
    run's log (a configuration change starts a new baseline: the earlier configuration's gains
    are not compared). Empty when there is none, or the run's log has no start time.
    """
    with engine.connect() as conn:
        this = conn.execute(
            _base()
            .where(tuning_run.c.id == run_id)
            .with_only_columns(log.c.aircraft_id, log.c.configuration_id, log.c.start_utc, gain.c.parameter)
        ).all()
        if not this or this[0].start_utc is None or this[0].configuration_id is None:
            return {}
        aircraft_id, configuration_id, start = this[0].aircraft_id, this[0].configuration_id, this[0].start_utc
        rows = conn.execute(
            _base()
            .where(
                log.c.aircraft_id == aircraft_id,
                log.c.configuration_id == configuration_id,
                log.c.start_utc < start,
                tuning_run.c.status == "recommended",
                gain.c.parameter.in_([r.parameter for r in this]),
            )
            .order_by(log.c.start_utc, tuning_run.c.id)
        ).all()
    return {r.parameter: (r.value, r.run) for r in rows}  # ordered: the latest of each wins



def recommended_runs(engine: sa.Engine, aircraft_id: str) -> list[dict]:
    """Every recommended run of an aircraft, latest first: {"run_id", "loop", "gains", "reference_models", …}.

    ``gains`` maps each PX4 parameter the run tuned to its value; ``reference_models`` and
    ``predicted_closed_loop`` are the run's artefact's (by loop role: ``inner``, ``outer``; empty or None
    when the run kept none).
    """
    with engine.connect() as conn:
        rows = conn.execute(
            _base()
            .where(log.c.aircraft_id == aircraft_id, tuning_run.c.status == "recommended")
            .add_columns(dataset.c.loop.label("pair"))
            .order_by(log.c.start_utc.desc(), tuning_run.c.id.desc())
        ).all()
        ids = list(dict.fromkeys(r.run for r in rows))
        query = sa.select(run_artefact.c.run_id, run_artefact.c.document).where(run_artefact.c.run_id.in_(ids))
        documents = dict(conn.execute(query).all()) if ids else {}
    runs: dict[int, dict] = {}
    for r in rows:
        entry = runs.setdefault(
            r.run, {"run_id": r.run, "loop": r.pair, "gains": {}, "reference_models": {}, "predicted_closed_loop": None}
        )
        entry["gains"][r.parameter] = r.value
    for run_id, entry in runs.items():
        document = _as_object(documents.get(run_id) or {})
        entry["reference_models"] = document.get("reference_models", {})
        entry["predicted_closed_loop"] = document.get("predicted_closed_loop")
    return list(runs.values())


def modelled_runs(engine: sa.Engine, aircraft_id: str) -> list[dict]:
    """The runs of an aircraft that kept a plant model, latest first: {"run_id", "loop", "status", "format",
    "plant_model", "reference_models"} (``format``: the tuned log's, ``ulog`` or ``dataflash``).

    Every status but ``failed`` and ``rejected``: a ``keep current`` run identified the aircraft as well
    as a recommended one, and a field check of gains nobody tuned is held to that model's prediction.
    """
    with engine.connect() as conn:
        rows = conn.execute(
            sa.select(tuning_run.c.id, tuning_run.c.status, dataset.c.loop, log.c.format)
            .select_from(tuning_run.join(dataset, tuning_run.c.dataset_id == dataset.c.id).join(
                log, dataset.c.log_id == log.c.id))
            .where(log.c.aircraft_id == aircraft_id, tuning_run.c.status.notin_(("failed", "rejected")))
            .order_by(log.c.start_utc.desc(), tuning_run.c.id.desc())
        ).all()  # fmt: skip
        ids = [r.id for r in rows]
        query = sa.select(run_artefact.c.run_id, run_artefact.c.document).where(run_artefact.c.run_id.in_(ids))
        documents = dict(conn.execute(query).all()) if ids else {}
    out = []
    for r in rows:
        document = _as_object(documents.get(r.id) or {})
        if document.get("plant_model"):
            out.append({"run_id": r.id, "loop": r.loop, "status": r.status, "format": r.format,
                        "plant_model": document["plant_model"],
                        "reference_models": document.get("reference_models", {})})  # fmt: skip
    return out


def drift_changes(engine: sa.Engine) -> dict[tuple[int, str], float]:
    """{(run, parameter): relative change} of every gain a retune compared (its ``drift_<parameter>`` metrics)."""
    query = sa.select(metric.c.run_id, metric.c.name, metric.c.value).where(metric.c.name.like("drift_%"))
    with engine.connect() as conn:
        return {(run, name.removeprefix("drift_")): value for run, name, value in conn.execute(query)}


def field_checks(engine: sa.Engine, run_id: int | None = None) -> list[dict]:
    """The stored field checks (of one run, or all), oldest flight first, with the checked log's lake id."""
    query = (
        sa.select(field_check, log.c.log_id.label("lake_log_id"), log.c.start_utc)
        .select_from(field_check.join(log, field_check.c.log_id == log.c.id))
        .order_by(log.c.start_utc, field_check.c.id)
    )
    if run_id is not None:
        query = query.where(field_check.c.run_id == run_id)
    with engine.connect() as conn:
        rows = conn.execute(query).mappings().all()
    return [
        {
            "run_id": r["run_id"],
            "log_id": r["lake_log_id"],
            "loop": r["loop"],
            "verdict": r["verdict"],
            "reason": r["reason"],
            "matching_error": r["matching_error"],
            "windows_used": r["windows_used"],
            "metrics": _as_object(r["metrics"]),
            "start_utc": _utc(r["start_utc"]),
        }
        for r in rows
    ]
