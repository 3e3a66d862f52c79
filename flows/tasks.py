"""Prefect tasks: each wraps one plain function of ``flows.steps`` or ``flows.work`` (one task per log or dataset).

Retries are for transient errors only (a locked or unreachable store, a dropped connection), with
a growing delay (:data:`RETRY_TRANSIENT`);
results are JSON (ids, paths, numbers: never pickled); cache keys come from content — the log's
sha256, the experiment spec's hash, ddtune's version and the store and lake they were written
to — so a re-run of the same log with the same spec and code returns the stored run.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from ingest.location import folder

from . import experiments, steps, work
from ._prefect import exponential_backoff, task
from .config import Settings
from .spec import experiment_from_dict, load_spec, parse_spec

__all__ = [
    "RETRY_TRANSIENT",
    "check_task",
    "experiments_task",
    "export_task",
    "ingest_task",
    "mirror_task",
    "report_task",
    "simulate_task",
    "tune_task",
]


def _transient(task, task_run, state) -> bool:
    """Retry only what another attempt can fix: store locks, dropped connections, timeouts."""
    try:
        state.result()
    except Exception as exc:  # the task's own exception, re-raised by Prefect
        text = f"{type(exc).__name__}: {exc}".lower()
        return any(word in text for word in ("locked", "busy", "timeout", "connection", "serializ", "deadlock"))
    return False


# Transient failures are retried three times after 1, 2 and 4 s (± half, so that a fleet's tasks that
# met the same locked store do not all come back at once); deterministic ones fail at once.
RETRY_TRANSIENT = {
    "retries": 3,
    "retry_delay_seconds": exponential_backoff(backoff_factor=1),
    "retry_jitter_factor": 0.5,
    "retry_condition_fn": _transient,
}


@lru_cache(maxsize=8)
def _engine(store_url: str, default_store: bool):
    import store

    return store.open_engine(store_url, create_parent=default_store)


def _settings(home: str, lake: str, store_url: str) -> Settings:
    return Settings(Path(home), folder(lake), store_url, store_url == Settings.resolve(home=home).store_url)


def _key(*parts: object) -> str:
    from store.writes import canonical_digest

    return canonical_digest(list(parts))


def _store_identity(store_url: str) -> object:
    """The store's URL and, for a SQLite file, its inode: a store deleted and created anew is another store."""
    if store_url.startswith("sqlite:///"):
        path = Path(store_url.removeprefix("sqlite:///"))
        return store_url, path.stat().st_ino if path.exists() else None
    return store_url


def _tune_key(context, parameters: dict) -> str:
    return _key(
        "tune",
        parameters["sha256"],
        parameters["experiment"],
        steps.code_version(),
        _store_identity(parameters["store_url"]),
        parameters["lake"],
    )


@task(name="simulate flight", result_serializer="json", retries=0)
def simulate_task(scenario: str, out_dir: str, seed: int, options: dict) -> dict:
    """One simulated flight written as files (``simulate.logs.write_scenario``): their paths."""
    from datetime import datetime

    from simulate.logs import write_scenario
    from simulate.scenarios import SYSTEMID_SCENARIOS

    if isinstance(options.get("start_utc"), str):
        options = {**options, "start_utc": datetime.fromisoformat(options["start_utc"])}
    if scenario in SYSTEMID_SCENARIOS:
        from simulate.arducopter import write_systemid_log

        # ArduPilot parameters (upper case) override the simulator's; the rest are its options
        parameters = {k: v for k, v in options.items() if k.isupper()}
        rest = {k: v for k, v in options.items() if not k.isupper()}
        log, truth = write_systemid_log(
            scenario, out_dir, seed=seed, parameters=parameters, board_id=rest.get("sys_uuid"),
            start_utc=rest.get("start_utc"), lead=rest.get("lead", 3.0),
        )  # fmt: skip
        return {"ulog": None, "dataflash": str(log), "mcap": None, "truth": str(truth)}
    logs = write_scenario(scenario, out_dir, seed=seed, **options)
    return {"ulog": str(logs.ulog), "mcap": str(logs.mcap) if logs.mcap else None, "truth": str(logs.truth)}


@task(name="mirror fleet folder", result_serializer="json", **RETRY_TRANSIENT)
def mirror_task(url: str, pattern: str, home: str) -> dict:
    """A remote fleet folder brought to ``<home>/mirror`` (``ingest.remote.mirror_folder``): {"root", "fetched"}."""
    from ingest.remote import mirror_folder

    mirror = mirror_folder(url, pattern, Path(home) / "mirror")
    return {"root": str(mirror.root), "fetched": list(mirror.fetched)}


@task(name="ingest log", result_serializer="json", **RETRY_TRANSIENT)
def ingest_task(path: str, home: str, lake: str, store_url: str, options: dict, pair_with: str | None = None) -> dict:
    """One file through ``flows.work.ingest_paths``: {"ingested": [...], "failed": [...]}."""
    s = _settings(home, lake, store_url)
    engine = _engine(store_url, s.default_store)
    done, failed = work.ingest_paths([path], s.lake, engine, pair_with=pair_with, **options)
    return {"ingested": done, "failed": failed}


@task(name="field check", result_serializer="json", **RETRY_TRANSIENT)
def check_task(log_id: str, home: str, lake: str, store_url: str) -> list[dict]:
    """One flight's field checks (``flows.field_check.check_log``), stored; a log it cannot read checks nothing."""
    from ingest.datasets import DatasetError

    from .field_check import check_log, store_checks

    s = _settings(home, lake, store_url)
    engine = _engine(store_url, s.default_store)
    try:
        checks = check_log(log_id, s.lake, engine)
    except DatasetError:
        return []
    store_checks(engine, s.lake, checks)
    return checks


@task(name="find experiments", result_serializer="json", **RETRY_TRANSIENT)
def experiments_task(log_id: str, lake: str, spec: dict | None) -> dict:
    """The log's experiments (``flows.experiments.survey``), as spec dicts the tune tasks take."""
    loaded = parse_spec(spec) if spec is not None else None
    return experiments.survey(folder(lake), log_id, loaded).document()


@task(
    name="tune dataset",
    result_serializer="json",
    persist_result=True,
    cache_key_fn=_tune_key,
    **RETRY_TRANSIENT,
)
def tune_task(
    log_id: str,
    sha256: str,
    experiment: dict,
    home: str,
    lake: str,
    store_url: str,
    chosen: str | None = None,
    detected: list | None = None,
) -> dict:
    """One dataset through ``flows.work.tune_experiment``: {"run": entry} or {"failed": entry}.

    ``detected``: the (window, reasons) ``experiments_task`` found for this loop (JSON lists).
    """
    from ingest.meta import read_log_meta

    s = _settings(home, lake, store_url)
    found = (tuple(detected[0]), tuple(detected[1])) if detected else None
    meta = read_log_meta(s.lake, log_id)
    engine = _engine(store_url, s.default_store)
    return work.tune_experiment(s.lake, engine, meta, experiment_from_dict(experiment), chosen, found)


@task(name="export params", result_serializer="json", **RETRY_TRANSIENT)
def export_task(run_id: int, out: str, home: str, lake: str, store_url: str) -> str:
    """A recommended run's parameter file in its autopilot's format (``store.export``: QGroundControl's
    .params, ArduPilot's .parm), written whole; its path."""
    from ingest.lake import write_text_atomic
    from store import export

    s = _settings(home, lake, store_url)
    engine = _engine(store_url, s.default_store)
    text = export.export_run(engine, run_id, export.default_format(engine, run_id, out))
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, text)
    return str(path)


@task(name="write report", result_serializer="json", **RETRY_TRANSIENT)
def report_task(run_id: int | None, out: str, home: str, lake: str, store_url: str) -> str:
    """A run's HTML report (``report.run_report``), or the fleet's page for ``run_id`` None; its path."""
    from ingest.lake import write_text_atomic
    from report import fleet_report, run_report

    s = _settings(home, lake, store_url)
    engine = _engine(store_url, s.default_store)
    text = fleet_report(engine) if run_id is None else run_report(engine, s.lake, run_id)
    write_text_atomic(Path(out), text)  # its folder made when missing
    return str(out)


def spec_document(path: str | None) -> dict | None:
    """A spec file as the plain TOML document the tasks pass around (validated here, once)."""
    if path is None:
        return None
    import tomllib

    load_spec(path)  # raises SpecError naming every problem
    return tomllib.loads(Path(path).read_text(encoding="utf-8"))
