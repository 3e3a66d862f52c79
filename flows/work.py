"""The flows' composition without Prefect: many inputs through the steps, failures recorded, the rest going on.

Single-log ``ddtune ingest`` and ``ddtune tune`` run these directly (no Prefect import, no
start-up cost); the Prefect flows compose the same steps as tasks.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import sqlalchemy as sa

from ingest import IngestError, discover
from ingest import lake as lake_io
from ingest.datasets import DatasetError
from ingest.discover import FLIGHT_FORMATS, FLIGHT_SUFFIXES, MOCAP_SUFFIXES, same_stem_flight_log
from ingest.location import Folder
from ingest.meta import LogMeta, read_log_meta
from store.errors import StoreSchemaError

from . import experiments, progress, steps
from .flight_stack import flight_stack_choice
from .spec import Spec, SpecError, find_spec, load_spec

__all__ = [
    "STORE_UNREACHABLE",
    "flight_log_id",
    "gave_up",
    "ingest_paths",
    "log_id_or_failure",
    "nothing_to_tune",
    "outcomes",
    "run_entry",
    "spec_path_for",
    "split_refs",
    "store_failure",
    "stored_entry",
    "tune_experiment",
    "tune_log",
    "tune_paths",
    "with_mocap_beside",
    "with_names",
]


STORE_UNREACHABLE = (StoreSchemaError, sa.exc.OperationalError)
"""What opening or writing the store raises when its server or file cannot be reached."""


def flight_log_id(ref: str, lake: Folder, engine, aircraft_id: str | None = None) -> str:
    """The lake log id of a flight log given as a .ulg or .bin path (ingested if needed) or as a log id."""
    if Path(ref).suffix.lower() in FLIGHT_SUFFIXES:
        return steps.ingest_and_register(ref, lake, engine, aircraft_id=aircraft_id)["log_id"]
    try:
        found = lake_io.resolve_log_id(lake, ref)
    except ValueError as exc:
        raise IngestError(str(exc)) from None
    if found is None:
        raise IngestError(
            f"no log {ref!r} in the lake at {lake}: give a .ulg path or the log id 'ddtune ingest' printed"
        )
    return found


def ingest_paths(
    paths,
    lake: Folder,
    engine,
    *,
    pair_with: str | None = None,
    spec: str | None = None,
    beside: bool = True,
    **options,
) -> tuple[list[dict], list[dict]]:
    """Ingest every log found under ``paths``: (reports, failures with ``path`` and ``reason``).

    A flight log's configuration attributes come from its spec's ``[aircraft]`` (``spec``, else
    the spec file found for the log). A mocap file is paired with ``pair_with``, else with the
    flight log of the same stem given alongside or lying beside it (how ``ddtune simulate``
    writes a flight and its bag), with the spec's ``[[mocap]]`` keys (body, units, up); a mocap
    file with neither is ingested on its own when ``aircraft_id`` names its aircraft, else
    skipped with the instruction. ``beside`` False leaves those mocap files to the caller (a flow
    that ingests them in a batch of their own).
    """
    found, refused = discover(paths)
    if beside:
        found = with_mocap_beside(found)
    done: list[dict] = []
    failed = [{"path": str(p), "reason": why} for p, why in refused]
    by_path: dict[Path, str] = {}
    for number, path in enumerate(found):
        progress.report("ingesting", number, len(found), path.name)
        partner = pair_with
        if path.suffix.lower() in MOCAP_SUFFIXES and partner is None:
            flight = same_stem_flight_log(path, found)
            partner = by_path.get(flight) if flight is not None else None
            if flight is not None and partner is None:
                try:
                    partner = flight_log_id(str(flight), lake, engine, options.get("aircraft_id"))
                except (IngestError, OSError) as exc:
                    failed.append({"path": str(path), "reason": f"its flight log {flight} did not ingest: {exc}"})
                    continue
            if partner is None and not options.get("aircraft_id"):
                failed.append(
                    {
                        "path": str(path),
                        "reason": "a mocap file carries no vehicle identity: give --pair-with LOG (or put it beside "
                        "the flight log of the same name), or --aircraft ID",
                    }
                )
                continue
        try:
            flight = path.suffix.lower() in FLIGHT_SUFFIXES
            found_spec = _spec_for(path if flight else path.with_suffix(".ulg"), spec)
            extra = _mocap_keys(found_spec, path) if path.suffix.lower() in MOCAP_SUFFIXES else {}
            flight_spec = found_spec if flight else None
            report = steps.ingest_and_register(
                path,
                lake,
                engine,
                pair_with=partner,
                attributes=dict(flight_spec.attributes) if flight_spec else None,
                aircraft_name=flight_spec.aircraft_name if flight_spec else None,
                **{**options, **extra},
            )
        except (IngestError, OSError, SpecError) as exc:
            # readers name the file in their messages; the report names it once
            failed.append({"path": str(path), "reason": str(exc).removeprefix(f"{path}: ")})
            continue
        by_path[path] = report["log_id"]
        done.append(report)
    progress.report("ingesting", len(found), len(found))
    return done, failed


def with_mocap_beside(found: list[Path]) -> list[Path]:
    """``found`` and the mocap files of a flight log's name lying beside it (a flight given on its own)."""
    partners = [
        q
        for p in found
        if p.suffix.lower() in FLIGHT_SUFFIXES
        for q in (p.with_suffix(s) for s in MOCAP_SUFFIXES)
        if q.is_file()
    ]
    return found + [q for q in partners if q not in found]


def run_entry(run: steps.TunedRun, run_id: int | None, aircraft_name: str | None = None) -> dict:
    """One run as ``ddtune tune --json`` prints it (README: the JSON keys of every command)."""
    return {
        "run_id": run_id,
        "aircraft": run.aircraft_id,
        "aircraft_name": aircraft_name,
        "autopilot": run.autopilot,
        "log_id": run.log_id,
        "loop": run.loop,
        "kind": run.kind,
        "window": list(run.window),
        "method": run.method,
        "status": run.status,
        "reason": run.reason,
        "gains": run.gains,
        "previous": run.previous,
        "certificate": run.certificate,
        "cost": {"inner": run.metrics.get("cost_inner"), "outer": run.metrics.get("cost_outer")},
        "wn": {"inner": run.metrics.get("wn_inner"), "outer": run.metrics.get("wn_outer")},
        "warnings": list(run.warnings),
        "flight_stack": run.artefacts.get("flight_stack"),
        "scorecard": run.artefacts.get("scorecard"),
    }


def tune_log(log_id: str, lake: Folder, engine, spec: Spec | None) -> tuple[list[dict], list[dict]]:
    """Tune every experiment of one log in the lake: (run entries, failures with ``log_id`` and ``reason``)."""
    meta = read_log_meta(lake, log_id)
    if meta is None:
        return [], [{"log_id": log_id, "reason": f"no log {log_id} in the lake at {lake}: ingest it first"}]
    survey = experiments.survey(lake, log_id, spec)
    if not survey.experiments:
        return [], [nothing_to_tune(log_id, survey.document())]
    results = []
    for number, experiment in enumerate(survey.experiments):
        progress.report("tuning", number, len(survey.experiments), f"log {log_id} {experiment.loop}")
        key = experiments.experiment_key(experiment.loop, experiment.window)
        chosen = survey.chosen.get(key, survey.chosen.get(experiment.loop))
        results.append(tune_experiment(lake, engine, meta, experiment, chosen, survey.detected.get(key)))
    return outcomes(results)


def tune_experiment(lake: Folder, engine, meta: LogMeta, experiment, chosen: str | None = None, detected=None) -> dict:
    """One dataset extracted, tuned, certified and stored: {"run": entry} or {"failed": {log_id, loop, reason}}."""
    log_id = meta.log_id
    stored = steps.stored_run(engine, meta, experiment, detected)
    if stored is not None:  # tuned before with this spec and code: the stored run is the answer
        return stored_entry(engine, stored, meta.sha256)
    try:
        data = experiments.datasets_for(lake, log_id, experiment, detected)
    except DatasetError as exc:
        return {"failed": {"log_id": log_id, "loop": experiment.loop, "reason": str(exc)}}
    run = steps.tune_dataset(data, experiment, meta, chosen=chosen)
    choice = flight_stack_choice(lake, meta, data, run.gains)
    if choice is not None:  # what the flight stack itself chose, beside ddtune's gains in every output
        run = replace(run, artefacts={**run.artefacts, "flight_stack": choice})
    return _result(run, steps.record_tuned_run(engine, run))


def _result(run: steps.TunedRun, run_id: int, aircraft_name: str | None = None) -> dict:
    if run.status == "failed":
        return {"failed": {"log_id": run.log_id, "loop": run.loop, "run_id": run_id, "reason": run.reason}}
    return {"run": run_entry(run, run_id, aircraft_name)}


def store_failure(store_url: str, exc: BaseException, what: str) -> dict:
    """The ``failed`` entry of a flow's closing step the store was not there for (``what`` was not done)."""
    return {"store": store_url, "reason": f"{gave_up(exc)}: {what}; run it again once the store is back"}


def gave_up(exc: BaseException) -> str:
    """The reason of a task that failed after its retries (the store unreachable past them), for a ``failed`` entry.

    ddtune's own errors read as they are; another library's name their type (one line, no traceback).

    Examples
    --------
    >>> gave_up(IngestError("not a ULog")), gave_up(KeyError("x"))
    ('not a ULog', "KeyError: 'x'")
    """
    lines = str(exc).strip().splitlines()
    text = " ".join(line.strip() for line in lines) or type(exc).__name__
    ours = type(exc).__module__.split(".")[0] in ("ingest", "store", "flows", "tuning", "report")
    return text if ours else f"{type(exc).__name__}: {text}"


def nothing_to_tune(log_id: str, survey: dict) -> dict:
    """The failure entry of a log with no experiment: the summary line, and each loop pair with why not.

    ``survey`` is :meth:`flows.experiments.Survey.document` (what a flow's task returns).
    """
    found = experiments.Survey.from_document(survey)
    return {"log_id": log_id, "reason": found.why_nothing(), "loops": {} if found.refused else found.notes}


def stored_entry(engine, run_id: int, sha256: str) -> dict:
    """A stored run as :func:`tune_experiment` returns it: {"run": entry} or, for a failed run, {"failed": …}."""
    from store.export import run_autopilot
    from store.queries import run_details

    d = run_details(engine, run_id)
    a = d["artefacts"]
    run = steps.TunedRun(
        method=a.get("method", d["method"]),  # the column holds its first 40 characters
        status=d["status"],
        reason=d["reason"],
        gains={g["parameter"]: g["value"] for g in d["gains"]},
        previous={g["parameter"]: g["log_value"] for g in d["gains"]},
        gain_loops={g["parameter"]: g["loop"] for g in d["gains"]},
        certificate=a.get("certificate", {}),
        warnings=tuple(a.get("warnings", [])),
        metrics=d["metrics"],
        artefacts=a,
        log_id=d["log_id"],
        sha256=sha256,
        aircraft_id=d["aircraft"],
        loop=d["loop"],
        kind=d["kind"],
        window=tuple(d["window"]),
        sample_time=d["sample_time"],
        spec=d["spec"],
        autopilot=run_autopilot(engine, run_id) or "px4",
    )
    return _result(run, run_id, d["aircraft_name"])


def tune_paths(paths, settings, *, spec: str | None = None, aircraft_id: str | None = None) -> dict:
    """``ddtune tune``: ingest what is not in the lake yet, tune every experiment, store the runs."""
    engine = settings.engine()
    files, log_ids, failed = split_refs(paths, settings.lake)
    runs: list[dict] = []
    targets: list[tuple[str, str | None, str | None]] = []  # (log id, the spec file, the path it came from)
    for p in files:
        done, bad = ingest_paths([p], settings.lake, engine, aircraft_id=aircraft_id, spec=spec)
        failed += bad
        flights = [d for d in done if d["format"] in FLIGHT_FORMATS]
        targets += [(d["log_id"], spec_path_for(d["path"], spec), d["path"]) for d in flights]
    targets += [(log_id, spec, None) for log_id in log_ids]
    for log_id, spec_file, path in targets:
        try:
            log_spec = load_spec(spec_file) if spec_file else None
        except SpecError as exc:
            failed.append({"path": path, "reason": str(exc)} if path else {"log_id": log_id, "reason": str(exc)})
            continue
        r, f = tune_log(log_id, settings.lake, engine, log_spec)
        runs += r
        failed += [{"path": path, **x} if path else x for x in f]
    _name_runs(engine, runs)
    return {"runs": runs, "failed": failed}


def split_refs(refs, lake: Folder) -> tuple[list[Path], list[str], list[dict]]:
    """What ``ddtune tune`` was given: (files and folders, lake log ids — a unique prefix will do —, failures)."""
    files, log_ids, failed = [], [], []
    for ref in refs:
        if Path(ref).exists():
            files.append(Path(ref))
        elif (log_id := log_id_or_failure(lake, str(ref), failed)) is not None:
            log_ids.append(log_id)
        elif not any(f.get("path") == str(ref) for f in failed):
            failed.append({"path": str(ref), "reason": "no such file, and no log with that id in the lake"})
    return files, log_ids, failed


def outcomes(results: list[dict]) -> tuple[list[dict], list[dict]]:
    """(runs, failures) of :func:`tune_experiment` results."""
    return [r["run"] for r in results if "run" in r], [r["failed"] for r in results if "failed" in r]


def log_id_or_failure(lake: Folder, ref: str, failed: list[dict]) -> str | None:
    """The lake log id ``ref`` names (a prefix of one will do); an ambiguous prefix is a failure entry."""
    try:
        return lake_io.resolve_log_id(lake, ref)
    except ValueError as exc:
        failed.append({"path": ref, "reason": str(exc)})
        return None


def spec_path_for(log: str | Path, explicit: str | None) -> str | None:
    """The spec file that applies to a log (``flows.spec.find_spec``), as a string, or None."""
    found = find_spec(log, explicit)
    return str(found) if found else None


def _spec_for(log: Path, explicit: str | None) -> Spec | None:
    found = spec_path_for(log, explicit)
    return load_spec(found) if found else None


def _mocap_keys(spec: Spec | None, path: Path) -> dict:
    """The spec's [[mocap]] pairing keys for this file (by name, or the entry without a file)."""
    if spec is None:
        return {}
    for m in spec.mocap:
        if m.file is None or Path(m.file).name == path.name:
            return {k: v for k, v in (("body", m.body), ("units", m.units), ("up", m.up)) if v is not None}
    return {}


def with_names(store_url: str, home: str, runs: list[dict], failed: list[dict]) -> dict:
    """{"runs", "failed"} with each run's aircraft name from the store (the flows' closing step)."""
    from .config import Settings

    settings = Settings.resolve(home=home, store=store_url)
    _name_runs(settings.engine(), runs)
    return {"runs": runs, "failed": failed}


def _name_runs(engine, runs: list[dict]) -> None:
    from store.queries import aircraft_names

    names = aircraft_names(engine, {r["aircraft"] for r in runs})
    for r in runs:
        r["aircraft_name"] = names.get(r["aircraft"])
