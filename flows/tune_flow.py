"""Tune flow: ingest what is not in the lake, find each log's experiments, tune each dataset (one task each)."""

from __future__ import annotations

from ingest.discover import FLIGHT_FORMATS
from ingest.location import folder
from ingest.meta import read_log_meta

from . import progress, work
from ._prefect import flow
from .experiments import experiment_key
from .ingest_flow import ingest_flow
from .tasks import experiments_task, spec_document, tune_task

__all__ = ["tune_flow", "tune_logs"]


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
    files, log_ids, failed = work.split_refs(logs, folder(lake))
    targets: list[tuple[str, str | None]] = [(log_id, spec) for log_id in log_ids]  # (log id, spec file)
    if files:
        options = {"aircraft_id": aircraft_id, "spec": spec}
        ingested = ingest_flow([str(p) for p in files], home, lake, store_url, options)
        failed += ingested["failed"]
        flights = [d for d in ingested["ingested"] if d["format"] in FLIGHT_FORMATS]
        targets = [(d["log_id"], work.spec_path_for(d["path"], spec)) for d in flights] + targets
    runs, bad = tune_logs(targets, lake, home, store_url)
    return work.with_names(store_url, home, runs, failed + bad)


def tune_logs(targets: list[tuple[str, str | None]], lake: str, home: str, store_url: str) -> tuple[list, list]:
    """(runs, failures) of the logs in the lake ``targets`` names, with their spec files: one task per log and dataset.

    Called inside a flow (the tune flow's and the backfill's second half): a survey task per log,
    then a tune task per experiment found; a dataset tuned before with the same spec and code
    returns its stored run.
    """
    failed: list[dict] = []
    found = [(log_id, experiments_task.submit(log_id, lake, spec_document(path))) for log_id, path in targets]
    jobs = []
    for log_id, future in found:
        try:
            result = future.result()
        except Exception as exc:  # failed past its retries: this log only, the others go on
            failed.append({"log_id": log_id, "reason": work.gave_up(exc)})
            continue
        if not result["experiments"]:
            failed.append(work.nothing_to_tune(log_id, result))
        sha = read_log_meta(lake, log_id).sha256
        for e in result["experiments"]:
            key = experiment_key(e["loop"], e.get("window"))
            where = (result["chosen"].get(key, result["chosen"].get(e["loop"])), result["detected"].get(key))
            jobs.append((log_id, e["loop"], tune_task.submit(log_id, sha, e, home, lake, store_url, *where)))
    results = []
    for number, (log_id, loop, job) in enumerate(jobs):
        progress.report("tuning", number, len(jobs), "datasets: tune, certify, store")
        try:
            results.append(job.result())
        except Exception as exc:  # the store unreachable past the retries: a failure of this dataset, not the flow's
            results.append({"failed": {"log_id": log_id, "loop": loop, "reason": work.gave_up(exc)}})
    progress.report("tuning", len(jobs), len(jobs))
    runs, bad = work.outcomes(results)
    return runs, failed + bad
