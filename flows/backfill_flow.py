"""Backfill flow: a fleet's folder of logs into the lake and the store, tuned — once each, resumable."""

from __future__ import annotations

from pathlib import Path

from ingest.discover import FLIGHT_FORMATS, FLIGHT_SUFFIXES, distinct_files
from ingest.location import is_url
from ingest.meta import read_log_meta
from ingest.remote import Mirror

from . import progress, work
from ._prefect import flow
from .ingest_flow import ingest_flow
from .tasks import mirror_task
from .tune_flow import tune_logs

__all__ = ["FLEET_GLOB", "backfill_flow", "fleet_files", "ingest_fleet", "named_by_url"]


FLEET_GLOB = "**/*"  # every flight log at any depth: PX4's .ulg and ArduPilot's .bin alike


def fleet_files(root: Path, pattern: str) -> list[Path]:
    """The flight logs under ``root`` matching ``pattern`` (a glob relative to it, ``**`` for any depth), sorted.

    Only flight logs (:data:`ingest.discover.FLIGHT_SUFFIXES`, any case: ``.ulg``, ``.bin``, ``.BIN``)
    are taken; the mocap files beside them are found by their name.
    """
    return sorted(p for p in root.glob(pattern) if p.is_file() and p.suffix.lower() in FLIGHT_SUFFIXES)


def ingest_fleet(
    root: str, pattern: str, home: str, lake: str, store_url: str, options: dict
) -> tuple[dict, list[tuple[Path, Path]], Mirror | None]:
    """(the ingest flow's {"ingested", "failed"}, [(a later path, the first with its bytes)], the mirror or None).

    Called inside a flow: each distinct file through ``ingest_flow``, a subflow on the calling
    flow's own task runner (threads, processes or a Dask cluster). A ``root`` that is a URL
    (``s3://bucket/prefix``) is first mirrored into ``<home>/mirror`` (one task; what is there
    already is not downloaded again) and the mirror is ingested: the lake and the store name the
    mirrored files, :func:`named_by_url` gives the flow's result the URLs back.
    """
    from prefect.context import FlowRunContext  # after ._prefect configured Prefect

    mirror = None
    if is_url(root):
        progress.report("mirroring", 0, 1, root)
        copied = mirror_task(root, pattern, home)
        mirror = Mirror(root, Path(copied["root"]), tuple(copied["fetched"]))
        root = str(mirror.root)
    progress.report("finding logs", 0, 1, str(root))
    unique, again = distinct_files(fleet_files(Path(root), pattern))
    if not unique:
        return {"ingested": [], "failed": []}, again, mirror
    ingest = ingest_flow.with_options(task_runner=FlowRunContext.get().task_runner.duplicate())
    return ingest([str(p) for p in unique], home, lake, store_url, options), again, mirror


def _advance_watermarks(lake: str, home: str, store_url: str, log_ids: list[str]) -> None:
    """Each aircraft's retune watermark moved (forward only) to the latest start among the logs tuned.

    A retune after a backfill then tunes only what arrived after it.
    """
    from store.writes import record_retune

    from .config import Settings

    newest: dict = {}
    for log_id in log_ids:
        meta = read_log_meta(lake, log_id)
        if meta is not None and meta.start_utc is not None:
            newest[meta.aircraft_id] = max(newest.get(meta.aircraft_id, meta.start_utc), meta.start_utc)
    if newest:
        record_retune(Settings.resolve(home=home, store=store_url).engine(), newest, {})


def named_by_url(result: dict, mirror: Mirror | None) -> dict:
    """A fleet flow's result with every mirrored file's path (``path``, ``same_as``) given as its URL."""
    if mirror is None:
        return result

    def renamed(entries: list) -> list:
        return [{k: mirror.url_of(v) if k in ("path", "same_as") else v for k, v in e.items()} for e in entries]

    return {k: renamed(v) if k in ("ingested", "skipped", "duplicates", "failed") else v for k, v in result.items()}


@flow(name="ddtune-backfill")
def backfill_flow(
    root: str,
    home: str,
    lake: str,
    store_url: str,
    pattern: str = FLEET_GLOB,
    spec: str | None = None,
    aircraft_id: str | None = None,
) -> dict:
    """{"ingested", "skipped", "duplicates", "failed", "runs"}: the JSON of ``ddtune backfill``.

    ``root`` is a folder or an fsspec URL (``s3://bucket/prefix``: mirrored first, see :func:`ingest_fleet`).

    Every distinct file is ingested once (a file whose bytes the lake has is ``skipped``; the same
    bytes met again under another path, in this run or an earlier one, are a ``duplicate`` and
    not read again) and every flight log's experiments are tuned — a log or dataset finished by
    an earlier, interrupted backfill returns what was stored. A file that cannot be ingested is
    quarantined in the store with its reason and listed under ``failed``; nothing stops the
    flow; each aircraft's retune watermark moves to its latest log tuned. The ingest tasks run on
    the flow's own task runner too (``backfill_flow.with_options(task_runner=...)``: threads,
    processes or a Dask cluster).
    """
    options = {"aircraft_id": aircraft_id, "spec": spec}
    done, again, mirror = ingest_fleet(root, pattern, home, lake, store_url, options)
    duplicates = [{"path": str(p), "same_as": str(q)} for p, q in again]
    ingested, skipped = [], []
    for report in done["ingested"]:
        if not report["already_ingested"]:
            ingested.append(report)
            continue
        first = read_log_meta(lake, report["log_id"]).source_path
        entry = {"path": report["path"], "log_id": report["log_id"]}
        if Path(first).resolve() == Path(report["path"]).resolve():
            skipped.append(entry)
        else:  # read once before under another path: the lake keeps that one
            duplicates.append({**entry, "same_as": first})
    by_path = {d["path"]: d["log_id"] for d in done["ingested"]}
    for d in duplicates:
        d.setdefault("log_id", by_path.get(d["same_as"]))
    # every distinct flight log once, with the spec of the path it was first met under in this run (a
    # duplicate of a log an interrupted earlier backfill ingested but never tuned is still tuned)
    flights: dict[str, str | None] = {}
    for d in done["ingested"]:
        if d["format"] in FLIGHT_FORMATS and d["log_id"] not in flights:
            flights[d["log_id"]] = work.spec_path_for(d["path"], spec)
    runs, failed = tune_logs(list(flights.items()), lake, home, store_url)
    try:
        _advance_watermarks(lake, home, store_url, list(flights))
        named = work.with_names(store_url, home, runs, done["failed"] + failed)
    except work.STORE_UNREACHABLE as exc:  # gone after the tasks: what they stored stands, the rest is a re-run
        gone = work.store_failure(store_url, exc, "the retune watermarks were not moved")
        named = {"runs": runs, "failed": [*done["failed"], *failed, gone]}
    return named_by_url({"ingested": ingested, "skipped": skipped, "duplicates": duplicates, **named}, mirror)
