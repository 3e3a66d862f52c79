"""Plain functions that join two stages (no Prefect): ingest and register a log, find its experiments,
tune a dataset, record the run. The CLI calls them directly; the flows wrap them in tasks.

How a PX4 loop pair is tuned — the instrument per experiment kind, C_d, the automatic reference
models and the bandwidth search, the status gate, the parameter units — is the tuning's
(:mod:`tuning.px4_cascade`); :func:`tune_dataset` is the adapter from a spec and a dataset to it,
and from its result to a run for the store.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ingest import IngestError, ingest_file
from ingest import lake as lake_io
from ingest.datasets import Dataset
from ingest.location import Folder
from ingest.meta import LogMeta, read_log_meta
from store.writes import (
    ConfigurationRecord,
    GainRecord,
    LogRecord,
    RunRecord,
    record_log,
    record_quarantine,
    record_run,
    resolve_quarantine,
)
from tuning.px4_cascade import CascadeTuning

from .config import code_version
from .experiments import Detected
from .spec import ExperimentSpec, Reference, TuningSpec, Weight

__all__ = [
    "TunedRun",
    "cascade_options",
    "code_version",
    "gain_drift",
    "ingest_and_register",
    "log_record",
    "record_tuned_run",
    "runs_drift",
    "stored_run",
    "tune_dataset",
]


# --------------------------------------------------------------------------- ingest
def log_record(meta: LogMeta, aircraft_name: str | None = None) -> LogRecord:
    """The store's record of a log, from its meta.json (flight logs and mocap files alike)."""
    config, start = meta.configuration, meta.start_utc
    return LogRecord(
        meta.sha256,
        meta.aircraft_id,
        start,
        meta.start_utc_source,
        aircraft_name=aircraft_name,
        configuration=ConfigurationRecord(config.fingerprint, config.attributes, start) if config and start else None,
        lake_path=lake_io.log_folder(meta.log_id),
        px4_version=meta.px4_version,
        format=meta.format,
        quality=meta.quality,
    )


def ingest_and_register(
    path: str | Path,
    lake: Folder,
    engine,
    *,
    aircraft_id: str | None = None,
    attributes: dict[str, object] | None = None,
    units: str | None = None,
    up: str | None = None,
    pair_with: str | None = None,
    body: str | None = None,
    aircraft_name: str | None = None,
    decoder: str = "auto",
) -> dict:
    """Ingest one log (any kind), register it in the store, pair a mocap file with ``pair_with``.

    Returns the ingest report (the JSON of ``ddtune ingest``). A file that cannot be ingested is
    quarantined with the reason and IngestError is raised; a success resolves an earlier
    quarantine of the same bytes. A mocap file paired with a flight log takes that log's aircraft.
    """
    p = Path(path)
    flight = read_log_meta(lake, pair_with) if pair_with else None
    if pair_with and flight is None:
        raise IngestError(f"no log {pair_with!r} in the lake at {lake} to pair {p} with: ingest the flight log first")
    try:
        res = ingest_file(
            p,
            lake,
            aircraft_id=flight.aircraft_id if flight else aircraft_id,
            attributes=attributes,
            units=units,
            up=up,
            decoder=decoder,
        )
    except lake_io.WriteError as exc:  # the lake's fault (disk full, no permission), not the file's: no quarantine
        raise IngestError(
            f"{exc}; nothing of the log was kept and it is not registered: free space (or fix the lake) and run again"
        ) from exc
    except (IngestError, OSError) as exc:
        if p.is_file():
            from ingest.ulog import file_sha256

            record_quarantine(engine, str(p), file_sha256(p), str(exc))
        raise IngestError(str(exc)) from exc
    meta = read_log_meta(lake, res.log_id)
    record_log(engine, log_record(meta, aircraft_name))
    resolve_quarantine(engine, res.sha256)
    report = {
        "path": str(p),
        "log_id": res.log_id,
        "aircraft_id": res.aircraft_id,
        "format": res.format,
        "groups": sorted(res.groups),
        "already_ingested": res.already_ingested,
        "decoder": res.decoder,
        "quality": res.quality,
        "start_utc_source": meta.start_utc_source,
    }
    if flight is not None:
        from ingest.pairing import pair_mocap

        pairing = pair_mocap(lake, flight.log_id, res.log_id, body=body)
        report["paired"] = {
            "flight_log_id": pairing.flight_log_id,
            "source": pairing.source,
            "offset_s": pairing.alignment.offset,
            "quality": pairing.alignment.quality,
            "checks": pairing.checks,
        }
    return report


# --------------------------------------------------------------------------- tuning
@dataclass(frozen=True, kw_only=True)
class TunedRun(CascadeTuning):
    """One (log, loop pair) tuned: the tuning's result with the dataset it came from (what the store records)."""

    log_id: str
    sha256: str
    aircraft_id: str
    loop: str
    kind: str
    window: tuple[float, float]
    sample_time: float
    spec: dict[str, object] = field(default_factory=dict)
    autopilot: str = "px4"  # whose log it tuned, and whose parameters the gains are: "px4" | "ardupilot"


def tune_dataset(data: Dataset, experiment: ExperimentSpec, meta: LogMeta, chosen: str | None = None) -> TunedRun:
    """Tune one dataset's loop pair as the experiment says, with its autopilot's law.

    :func:`tuning.px4_cascade.tune` for a PX4 log, :func:`tuning.ardupilot_cascade.tune` for an
    ArduPilot one (the same policy: :mod:`tuning.cascade_policy`). The adapter between the
    stages: the spec's tuning becomes the tuning's options, the dataset its record, and the
    result a run for the store, with the dataset's detection and warnings and ``chosen`` (why
    the log decided the experiment's kind) among the artefacts.
    """
    from tuning import ardupilot_cascade, px4_cascade

    from . import progress

    def shown(step: int, expected: int, at) -> None:
        progress.report("bandwidth search", step, expected, f"ω_n {at.wn:.3g} rad/s: {at.status}")

    ardupilot = meta.format == "dataflash"
    tuned = (ardupilot_cascade if ardupilot else px4_cascade).tune(
        data.loop,
        data.kind,
        data.signals,
        data.sample_time,
        data.gains_in_force,
        meta.details.get("firmware") if ardupilot else meta.px4_version,
        replace(cascade_options(experiment.tuning), on_search_step=shown),
    )
    artefacts = dict(tuned.artefacts)
    if tuned.status != "failed":
        artefacts.update(detection=list(data.detection), dataset_warnings=list(data.warnings))
        if chosen:
            artefacts["kind_chosen"] = chosen
    result = {f.name: getattr(tuned, f.name) for f in fields(CascadeTuning)}
    return TunedRun(
        **{**result, "artefacts": artefacts},
        log_id=meta.log_id,
        sha256=meta.sha256,
        aircraft_id=meta.aircraft_id,
        loop=data.loop,
        kind=data.kind,
        window=data.window,
        sample_time=data.sample_time,
        spec=_spec_dict(experiment),
        autopilot=meta.autopilot or "px4",
    )


def cascade_options(t: TuningSpec):
    """The spec's ``[experiment.tuning]`` as the tuning's :class:`tuning.px4_cascade.CascadeOptions`."""
    from tuning.px4_cascade import CascadeOptions

    return CascadeOptions(
        method=t.method,
        structure=t.structure,
        feedforward=t.feedforward,
        instrument=t.instrument,
        oe=tuple(t.oe),
        arx=tuple(t.arx),
        certify=t.certify,
        refine=t.refine,
        inner=_loop_reference(t.inner.reference),
        outer=_loop_reference(t.outer.reference),
        inner_weight=_weight(t.inner.weight),
        outer_weight=_weight(t.outer.weight),
    )


def _loop_reference(r: Reference | None):
    from tuning.px4_cascade import LoopReference

    if r is None:
        return None
    wn = None if r.wn == "auto" else float(r.wn)
    bounds = tuple(r.bounds) if r.bounds else None
    return LoopReference(wn, r.zeta, delay=r.delay, pole=r.pole, zero=r.zero, bounds=bounds)


def _weight(w: Weight | None) -> tuple[int, float] | None:
    return None if w is None else (w.butterworth_order, w.cutoff)


def _spec_dict(e: ExperimentSpec) -> dict:
    return asdict(e)


# --------------------------------------------------------------------------- store
def stored_run(engine, meta: LogMeta, experiment: ExperimentSpec, detected: Detected | None) -> int | None:
    """The id of the run this code already stored for this log, experiment and window (None: tune it).

    The run's identity is the store's (dataset, spec hash, code version); the dataset's sample
    time is left out, as it is only known once the dataset is extracted.
    """
    from store.queries import find_run
    from store.writes import spec_hash

    window = experiment.window if experiment.window is not None else (detected[0] if detected else None)
    if window is None:
        return None
    return find_run(
        engine, meta.sha256, experiment.loop, experiment.kind, window, spec_hash(_spec_dict(experiment)),
        code_version(),
    )  # fmt: skip


def record_tuned_run(engine, run: TunedRun) -> int:
    """Store a tuned run (dataset, gains with the log's values, metrics, artefacts); returns its id."""
    gains = tuple(
        GainRecord(run.gain_loops[name], name, value, run.previous.get(name)) for name, value in run.gains.items()
    )
    now = datetime.now(UTC)
    return record_run(
        engine,
        RunRecord(
            log_sha256=run.sha256,
            loop=run.loop,
            kind=run.kind,
            window=run.window,
            sample_time=run.sample_time,
            method=run.method,
            spec=run.spec,
            code_version=code_version(),
            status=run.status,
            reason=run.reason,
            gains=gains,
            metrics={k: v for k, v in run.metrics.items() if np.isfinite(v)},
            started_at=now,
            finished_at=now,
            artefacts={**run.artefacts, "method": run.method, "certificate": run.certificate},
        ),
    )


# --------------------------------------------------------------------------- retune
def gain_drift(previous: dict[str, float], new: dict[str, float], threshold: float) -> list[dict]:
    """Each gain of ``new`` with a previous value: {parameter, previous, new, change, drifted}.

    ``change`` is relative, (new − previous) / |previous|; ``drifted`` when its size exceeds
    ``threshold`` (0.25: a quarter). From a previous value of 0 ``change`` is None and any move drifts.

    >>> [d["drifted"] for d in gain_drift({"P": 0.1, "I": 0.2}, {"P": 0.13, "I": 0.21, "D": 1.0}, 0.25)]
    [True, False]
    """
    out = []
    for name, value in new.items():
        if name not in previous:
            continue
        before = previous[name]
        change = (value - before) / abs(before) if before else None  # None: from zero, no relative change
        drifted = value != before if change is None else abs(change) > threshold
        out.append({"parameter": name, "previous": before, "new": value, "change": change, "drifted": drifted})
    return out


def runs_drift(engine, runs: list[dict], thresholds: dict[str, float]) -> tuple[list[dict], dict[int, dict]]:
    """(the gains that drifted, each run's ``drift_<parameter>`` metrics) of the recommended ``runs``.

    Each run (a ``ddtune tune --json`` entry) is compared with the latest earlier recommended gains
    of its aircraft and configuration (``store.queries.previous_recommended``), at the threshold of
    its log (``thresholds``: log id → relative change).
    """
    from store.queries import previous_recommended

    drift, metrics = [], {}
    for run in runs:
        if run["status"] != "recommended":
            continue
        previous = previous_recommended(engine, run["run_id"])
        moved = gain_drift({k: v for k, (v, _) in previous.items()}, run["gains"], thresholds[run["log_id"]])
        metrics[run["run_id"]] = {f"drift_{m['parameter']}": m["change"] for m in moved if m["change"] is not None}
        drift += [
            {"aircraft": run["aircraft"], "run_id": run["run_id"], "previous_run": previous[m["parameter"]][1], **m}
            for m in moved
            if m["drifted"]
        ]
    return drift, metrics
