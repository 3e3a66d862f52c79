"""Tune flow: ingest what is not in the lake, find each log's experiments, tune each dataset (one task each)."""

from __future__ import annotations

from pathlib import Path

from ingest import lake as lake_io

from . import progress, work
from ._prefect import flow
from .ingest_flow import ingest_flow
from .tasks import experiments_task, spec_document, tune_task

__all__ = ["tune_flow"]


@flow(name="ddtune-tune")
def tune_flow(
    logs: list[str],
    home: str,
    lake: str,
    store_url: str,
    spec: str | None = None,
    aircraft_id: str | None = None,
) -> dict:
    """The same work as ``flows.work.tune_paths``, recorded by Prefect: {"runs", "failed"}."""
    paths = [x for x in logs if Path(x).exists()]
    ids = [x for x in logs if not Path(x).exists()]
    failed: list[dict] = []
    targets: list[tuple[str, str | None]] = []  # (log id, spec file)
    if paths:
        ingested = ingest_flow(paths, home, lake, store_url, {"aircraft_id": aircraft_id, "spec": spec})
        failed += ingested["failed"]
        flights = [d for d in ingested["ingested"] if d["format"] == "ulog"]
        targets += [(d["log_id"], work.spec_path_for(d["path"], spec)) for d in flights]
    for ref in ids:
        log_id = work.log_id_or_failure(Path(lake), ref, failed)
        if log_id is not None:
            targets.append((log_id, spec))
        elif not any(f.get("path") == ref for f in failed):
            failed.append({"path": ref, "reason": "no such file, and no log with that id in the lake"})
    found = [(log_id, experiments_task.submit(log_id, lake, spec_document(path))) for log_id, path in targets]
    jobs = []
    for log_id, future in found:
        result = future.result()
        if not result["experiments"]:
            failed.append(work.nothing_to_tune(log_id, result))
        sha = lake_io.read_meta(lake, log_id)["sha256"]
        jobs += [
            tune_task.submit(
                log_id,
                sha,
                e,
                home,
                lake,
                store_url,
                result["chosen"].get(e["loop"]),
                result["detected"].get(e["loop"]),
            )
            for e in result["experiments"]
        ]
    runs = []
    for number, job in enumerate(jobs):
        progress.report("tuning", number, len(jobs), "datasets: tune, certify, store")
        result = job.result()
        if "run" in result:
            runs.append(result["run"])
        else:
            failed.append(result["failed"])
    progress.report("tuning", len(jobs), len(jobs))
    return work.with_names(store_url, home, runs, failed)
