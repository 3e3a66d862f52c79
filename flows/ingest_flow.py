"""Ingest flow: every log under the given paths into the lake and the store, one task per file."""

from __future__ import annotations

from ingest import discover
from ingest.discover import FLIGHT_SUFFIXES

from . import progress, work
from ._prefect import flow
from .tasks import ingest_task

__all__ = ["ingest_flow"]


@flow(name="ddtune-ingest")
def ingest_flow(paths: list[str], home: str, lake: str, store_url: str, options: dict | None = None) -> dict:
    """Flight logs first (in parallel), then mocap files, each paired with its flight log by name."""
    found, refused = discover(paths)
    found = work.with_mocap_beside(found)
    failed = [{"path": str(p), "reason": why} for p, why in refused]
    done: list[dict] = []
    flights = [p for p in found if p.suffix.lower() in FLIGHT_SUFFIXES]
    mocap = [p for p in found if p.suffix.lower() not in FLIGHT_SUFFIXES]
    count = 0
    # the flights' tasks leave their mocap files to the mocap batch, so each is ingested and paired once
    for batch, extra in ((flights, {"beside": False}), (mocap, {})):
        futures = [(p, ingest_task.submit(str(p), home, lake, store_url, {**(options or {}), **extra})) for p in batch]
        for path, future in futures:
            progress.report("ingesting", count, len(found), path.name)
            try:
                result = future.result()
            except Exception as exc:  # failed past its retries (the store unreachable): this file only
                result = {"ingested": [], "failed": [{"path": str(path), "reason": work.gave_up(exc)}]}
            done += result["ingested"]
            failed += result["failed"]
            count += 1
    progress.report("ingesting", count, len(found))
    return {"ingested": done, "failed": failed}
