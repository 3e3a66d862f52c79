"""The flows' composition without Prefect: many inputs through the steps, failures recorded, the rest going on.

Single-log ``ddtune ingest`` and ``ddtune tune`` run these directly (no Prefect import, no
start-up cost); the Prefect flows compose the same steps as tasks.
"""

from __future__ import annotations

from pathlib import Path

from ingest import IngestError, discover
from ingest import lake as lake_io
from ingest.datasets import DatasetError
from ingest.discover import MOCAP_SUFFIXES, same_stem_flight_log

from . import steps
from .spec import Spec, SpecError, find_spec, load_spec

__all__ = ["flight_log_id", "ingest_paths", "run_entry", "tune_log", "tune_paths"]


def flight_log_id(ref: str, lake: Path, engine, aircraft_id: str | None = None) -> str:
    """The lake log id of a flight log given as a .ulg path (ingested if needed) or as a log id."""
    if Path(ref).suffix.lower() == ".ulg":
        return steps.ingest_and_register(ref, lake, engine, aircraft_id=aircraft_id)["log_id"]
    if lake_io.read_meta(lake, ref) is None:
        raise IngestError(
            f"no log {ref!r} in the lake at {lake}: give a .ulg path or the log id 'ddtune ingest' printed"
        )
    return ref


def ingest_paths(
    paths, lake: Path, engine, *, pair_with: str | None = None, attributes=None, **options
) -> tuple[list[dict], list[dict]]:
    """Ingest every log found under ``paths``: (reports, failures with ``path`` and ``reason``).

    A mocap file is paired with ``pair_with``, else with the flight log of the same stem given
    alongside or lying beside it (how ``ddtune simulate`` writes a flight and its bag); a mocap
    file with neither is ingested on its own when ``aircraft_id`` names its aircraft, else
    skipped with the instruction.
    """
    found, refused = discover(paths)
    done: list[dict] = []
    failed = [{"path": str(p), "reason": why} for p, why in refused]
    by_path: dict[Path, str] = {}
    for path in found:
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
            report = steps.ingest_and_register(path, lake, engine, pair_with=partner, attributes=attributes, **options)
        except (IngestError, OSError) as exc:
            failed.append({"path": str(path), "reason": str(exc)})
            continue
        by_path[path] = report["log_id"]
        done.append(report)
    return done, failed


def run_entry(run: steps.TunedRun, run_id: int | None, aircraft_name: str | None = None) -> dict:
    """One run as ``ddtune tune --json`` prints it (README: the JSON keys of every command)."""
    return {
        "run_id": run_id,
        "aircraft": run.aircraft_id,
        "aircraft_name": aircraft_name,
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
        "warnings": list(run.warnings),
    }


def tune_log(log_id: str, lake: Path, engine, spec: Spec | None) -> tuple[list[dict], list[dict]]:
    """Tune every experiment of one log in the lake: (run entries, failures with ``log_id`` and ``reason``)."""
    meta = lake_io.read_meta(lake, log_id)
    if meta is None:
        return [], [{"log_id": log_id, "reason": f"no log {log_id} in the lake at {lake}: ingest it first"}]
    experiments, notes = steps.experiments_for(lake, log_id, spec)
    if not experiments:
        why = "; ".join(notes) or "the log carries no loop pair ddtune tunes"
        return [], [{"log_id": log_id, "reason": f"no experiment found: {why}"}]
    runs, failed = [], []
    for experiment in experiments:
        try:
            data = steps.datasets_for(lake, log_id, experiment)
        except DatasetError as exc:
            failed.append({"log_id": log_id, "loop": experiment.loop, "reason": str(exc)})
            continue
        run = steps.tune_dataset(data, experiment, meta)
        run_id = steps.record_tuned_run(engine, run)
        if run.status == "failed":
            failed.append({"log_id": log_id, "loop": run.loop, "run_id": run_id, "reason": run.reason})
            continue
        runs.append(run_entry(run, run_id))
    return runs, failed


def tune_paths(paths, settings, *, spec: str | None = None, aircraft_id: str | None = None) -> dict:
    """``ddtune tune``: ingest what is not in the lake yet, tune every experiment, store the runs."""
    engine = settings.engine()
    runs: list[dict] = []
    failed: list[dict] = []
    for ref in paths:
        p = Path(ref)
        if p.exists():
            try:
                loaded = _spec_for(p if p.is_file() else p / "x.ulg", spec)
            except SpecError as exc:
                failed.append({"path": str(p), "reason": str(exc)})
                continue
            attributes = dict(loaded.attributes) if loaded else None
            done, bad = ingest_paths([p], settings.lake, engine, aircraft_id=aircraft_id, attributes=attributes)
            failed += bad
            flights = [d for d in done if d["format"] == "ulog"]
            for d in flights:
                log_spec = _spec_for(Path(d["path"]), spec) if p.is_dir() else loaded
                r, f = tune_log(d["log_id"], settings.lake, engine, log_spec)
                runs += r
                failed += [{"path": d["path"], **x} for x in f]
        elif lake_io.read_meta(settings.lake, str(ref)) is not None:
            try:
                loaded = load_spec(spec) if spec else None
            except SpecError as exc:
                failed.append({"log_id": str(ref), "reason": str(exc)})
                continue
            r, f = tune_log(str(ref), settings.lake, engine, loaded)
            runs += r
            failed += f
        else:
            failed.append({"path": str(ref), "reason": "no such file, and no log with that id in the lake"})
    _name_runs(engine, runs)
    return {"runs": runs, "failed": failed}


def _spec_for(log: Path, explicit: str | None) -> Spec | None:
    found = find_spec(log, explicit)
    return load_spec(found) if found else None


def _name_runs(engine, runs: list[dict]) -> None:
    import sqlalchemy as sa

    from store.schema import aircraft

    ids = sorted({r["aircraft"] for r in runs})
    if not ids:
        return
    with engine.connect() as conn:
        names = dict(conn.execute(sa.select(aircraft.c.id, aircraft.c.name).where(aircraft.c.id.in_(ids))).all())
    for r in runs:
        r["aircraft_name"] = names.get(r["aircraft"])
