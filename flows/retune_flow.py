"""Retune flow: the logs that arrived since each aircraft's watermark, tuned, compared with the last gains."""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Iterator
from datetime import UTC, datetime

from ingest.discover import FLIGHT_FORMATS
from ingest.meta import read_log_meta

from . import steps, work
from ._prefect import flow
from .backfill_flow import FLEET_GLOB, ingest_fleet, named_by_url
from .config import Settings
from .spec import DRIFT_THRESHOLD
from .tasks import check_task
from .tune_flow import tune_logs

__all__ = ["LOCK_PATIENCE", "RetuneLockError", "retune_flow"]

_NO_TIME = datetime.max.replace(tzinfo=UTC)  # logs without a start time sort last
LOCK_PATIENCE = 600.0
"""Seconds a retune keeps asking Prefect's API for its aircraft's lock while the API fails (each ask is itself
Prefect's client retrying ≈ 60 s): a machine's shared SQLite database answers 503 while a backfill writes."""


class RetuneLockError(RuntimeError):
    """Prefect's API kept failing while a retune asked for its aircraft's lock (not another retune holding it)."""


@flow(name="ddtune-retune")
def retune_flow(
    source: str,
    home: str,
    lake: str,
    store_url: str,
    aircraft: str | None = None,
    since: str | None = None,
    threshold: float | None = None,
    pattern: str = FLEET_GLOB,
) -> dict:
    """{"runs", "failed", "drift", "checks", "watermarks", "ingested", "left"}: the JSON of ``ddtune retune``.

    The files under ``source`` (a folder, or an fsspec URL mirrored first) are ingested (those the
    lake has are not read again); of their flight logs, those that started after their aircraft's
    watermark (and at or after ``since``) are tuned. Each recommended run's gains are compared with
    the latest earlier recommended gains of the same aircraft and configuration — a configuration
    change starts a new baseline — and stored as metrics ``drift_<parameter>`` (the relative change); a change beyond
    ``threshold`` (else the log's spec's ``[drift] threshold``, default 0.25) is listed under
    ``drift``. The watermarks move to the latest log tuned, in the transaction that stores the
    drift. Each of those logs is field-checked too (``ddtune check``): ``checks`` lists the loops
    that fly a recommended run's gains, with the verdict. ``left`` names the logs not tuned and why.
    Prefect's API failing past :data:`LOCK_PATIENCE` while the aircraft's lock is asked for lists
    each log due under ``failed`` and tunes nothing (what was ingested stands for the re-run).
    """
    from store.queries import aircraft_names, watermarks
    from store.writes import record_retune

    done, _, mirror = ingest_fleet(source, pattern, home, lake, store_url, {})
    engine = Settings.resolve(home=home, store=store_url).engine()
    flights = [d["log_id"] for d in done["ingested"] if d["format"] in FLIGHT_FORMATS]
    metas = {log_id: read_log_meta(lake, log_id) for log_id in flights}
    names = aircraft_names(engine, {m.aircraft_id for m in metas.values()})
    if aircraft is not None:
        metas = {k: m for k, m in metas.items() if aircraft in (m.aircraft_id, names.get(m.aircraft_id))}
    # two retunes of one aircraft never interleave: the second reads the watermark the first moved
    try:
        with one_retune_per_aircraft({m.aircraft_id for m in metas.values()}):
            targets, newest, left = _after_watermarks(metas, watermarks(engine), since)
            runs, failed = tune_logs(targets, lake, home, store_url)
            limits = {log_id: _threshold(path) if threshold is None else threshold for log_id, path in targets}
            drift, metrics = steps.runs_drift(engine, runs, limits)
            record_retune(engine, newest, metrics)
    except RetuneLockError as exc:  # nothing tuned, no watermark moved; what was ingested stands for the re-run
        due, _, left = _after_watermarks(metas, watermarks(engine), since)
        runs, drift, targets = [], [], []
        failed = [{"log_id": log_id, "reason": str(exc)} for log_id, _ in due]
    # every new flight that flies a recommended run's gains says whether they delivered (tuning.field)
    futures = [check_task.submit(log_id, home, lake, store_url) for log_id, _ in targets]
    checks = []
    for (log_id, _), future in zip(targets, futures, strict=True):
        try:
            checks += [c for c in future.result() if c["run_id"] is not None]
        except Exception as exc:  # failed past its retries: the check is missing, the retune stands
            failed.append({"log_id": log_id, "reason": f"field check: {work.gave_up(exc)}"})
    named = work.with_names(store_url, home, runs, done["failed"] + failed)
    marks = {a: t.isoformat() for a, t in sorted(watermarks(engine).items())}
    new = [d for d in done["ingested"] if not d["already_ingested"]]
    result = {**named, "drift": drift, "checks": checks, "watermarks": marks, "ingested": new, "left": left}
    return named_by_url(result, mirror)


def _threshold(spec_path: str | None) -> float:
    """The drift threshold of a log's spec (``[drift] threshold``), else :data:`DRIFT_THRESHOLD`."""
    from .spec import load_spec

    return load_spec(spec_path).drift_threshold if spec_path else DRIFT_THRESHOLD


def _after_watermarks(metas: dict, marks: dict, since: str | None) -> tuple[list, dict, list]:
    """(targets: (log id, spec file), the newest start per aircraft, the logs left with why), oldest first."""
    from store.queries import parse_since

    start_from = parse_since(since)
    targets, newest, left = [], {}, []
    for log_id, meta in sorted(metas.items(), key=lambda kv: (kv[1].start_utc or _NO_TIME, kv[0])):
        start, mark = meta.start_utc, marks.get(meta.aircraft_id)
        why = (
            "no UTC start time: a retune orders logs by time (tune it with ddtune tune)" if start is None
            else f"started before --since {since}" if start_from and start < start_from
            else f"not newer than the watermark {mark.isoformat()}" if mark and start <= mark
            else None
        )  # fmt: skip
        if why:
            left.append({"log_id": log_id, "aircraft": meta.aircraft_id, "reason": why})
            continue
        targets.append((log_id, work.spec_path_for(meta.source_path, None)))
        newest[meta.aircraft_id] = max(newest.get(meta.aircraft_id, start), start)
    return targets, newest, left


@contextlib.contextmanager
def one_retune_per_aircraft(aircraft_ids: set[str], patience: float | None = None) -> Iterator[None]:
    """A Prefect global concurrency limit of one per aircraft, held for the block (created when missing).

    Slots live in Prefect's database: retunes on one Prefect server (or one machine's local API)
    exclude each other per aircraft; retunes of other aircraft run side by side. A slot another
    retune holds is waited for; an API that keeps failing (``patience`` seconds, default
    :data:`LOCK_PATIENCE`) raises :class:`RetuneLockError` before the block runs.
    """
    names = [f"ddtune-retune-{re.sub(r'[^A-Za-z0-9_.-]', '_', a)}" for a in sorted(aircraft_ids)]
    if not names:
        yield
        return
    with contextlib.ExitStack() as held:
        _take_slots(names, LOCK_PATIENCE if patience is None else patience, held)
        yield


def _take_slots(names: list[str], patience: float, held: contextlib.ExitStack) -> None:
    """The limits ``names`` made (upserted) and one slot of each taken into ``held``; a failing API asked again."""
    from prefect.client.orchestration import get_client
    from prefect.concurrency.sync import concurrency
    from prefect.exceptions import ObjectAlreadyExists

    deadline, pause = time.monotonic() + patience, 1.0
    while True:
        try:
            with get_client(sync_client=True) as client:
                for name in names:
                    try:
                        client.upsert_global_concurrency_limit_by_name(name, 1)
                    except ObjectAlreadyExists:  # another retune of this aircraft created it a moment ago
                        pass
            held.enter_context(concurrency(names, occupy=1, strict=True))
            return
        except Exception as exc:
            cause = _api_failure(exc)
            if cause is None:
                raise
            if time.monotonic() + pause > deadline:
                aircraft = ", ".join(n.removeprefix("ddtune-retune-") for n in names)
                raise RetuneLockError(
                    f"Prefect's API kept failing for {patience:g} s while this retune asked for the lock of "
                    f"{aircraft} ({cause}); run the retune again (a Prefect server, PREFECT_API_URL, "
                    "holds concurrent fleet work better than one machine's shared SQLite database)"
                ) from None
        time.sleep(pause)
        pause = min(2 * pause, 30.0)


def _api_failure(exc: BaseException) -> str | None:
    """What failed, when ``exc`` (or what it was raised from) is Prefect's API failing for now: a 5xx, 429, no answer.

    Examples
    --------
    >>> import httpx
    >>> request = httpx.Request("POST", "http://127.0.0.1/v2/concurrency_limits/increment-with-lease")
    >>> busy = httpx.HTTPStatusError("busy", request=request, response=httpx.Response(503, request=request))
    >>> _api_failure(RuntimeError("slots"))
    >>> try:
    ...     raise RuntimeError("slots") from busy
    ... except RuntimeError as exc:
    ...     _api_failure(exc)
    '503 Service Unavailable'
    """
    import httpx

    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, httpx.HTTPStatusError):
            status = exc.response.status_code
            return f"{status} {exc.response.reason_phrase}" if status >= 500 or status == 429 else None
        if isinstance(exc, httpx.TransportError):
            return f"{type(exc).__name__}: {exc}"
        exc = exc.__cause__ or exc.__context__
    return None
