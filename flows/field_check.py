"""The field check step: a flight's rate and attitude responses against the run whose gains it flies.

A plain function for ``ddtune check`` and the retune flow: it reads the lake (``ingest.datasets``)
and the store (``store.queries``), matches the gains in force to a recommended run, and hands the
numerics to :mod:`tuning.field`.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ingest.datasets import DatasetError, LakeLog, extract, span
from ingest.discover import FLIGHT_FORMATS
from ingest.location import Folder
from ingest.meta import read_log_meta
from tuning.loops import LOOP_PAIRS

__all__ = ["MIN_MOVEMENT", "check_log", "check_paths", "flown_run", "store_checks"]

# how much a setpoint must move in a window to count [its units]: 0.05 rad/s ≈ 3 °/s of rate, 0.02 rad ≈ 1° of angle
MIN_MOVEMENT = {"inner": 0.05, "outer": 0.02}
# the coarsest logging that resolves a loop's step: a rate loop rises in ≈ 30 ms, an attitude loop in ≈ 100 ms
FINEST_NEEDED = {"inner": 0.008, "outer": 0.025}
_ROLES = {"inner": ("r_inner", "y_inner"), "outer": ("r_outer", "y_outer")}


def flown_run(gains_in_force: dict[str, float], runs: list[dict], pair: str) -> dict | None:
    """The latest recommended run of ``pair`` whose every gain the log flies (equal as float32: PX4 stores floats)."""
    for run in runs:  # latest first
        if run["loop"] != pair or not run["gains"]:
            continue
        if all(
            name in gains_in_force and np.float32(gains_in_force[name]) == np.float32(value)
            for name, value in run["gains"].items()
        ):
            return run
    return None


def check_log(log_id: str, lake: Folder, engine) -> list[dict]:
    """Every attitude pair's field check on one flight: one entry per loop (``pitch-rate``, ``pitch-attitude``).

    Entries: ``log_id``, ``loop``, ``run_id`` (the recommended run whose gains the log flies, or
    None), ``verdict`` (``delivered``, ``deviates``, ``not enough excitation``, or ``no run`` when
    no recommended run flies these gains, ``no data`` when the log lacks the loop's signals),
    ``reason`` and the metrics of :meth:`tuning.field.FieldCheck.as_dict`. Pairs whose gains no
    run tuned and whose setpoint never moves are left out.
    """
    from store.queries import modelled_runs, recommended_runs
    from tuning.field import check_against_reference, estimate_step_response, response_metrics
    from tuning.px4_cascade import reference_from_document

    meta = read_log_meta(lake, log_id)
    if meta is None:
        raise DatasetError(f"log {log_id} is not in the lake at {lake}: ingest it first")
    runs = recommended_runs(engine, meta.aircraft_id)
    # an autopilot's plant model serves its own law only (one aircraft id may have flown both)
    models = [m for m in modelled_runs(engine, meta.aircraft_id) if m["format"] == meta.format]
    where, kind = LakeLog(lake, log_id), "closed-loop-reference"  # the kind whose dataset carries the setpoints
    out = []
    for pair in (p for p in LOOP_PAIRS.values() if p.family == "attitude" and p.tuned):
        coarse = _too_coarse(where, meta, pair.name)
        if len(coarse) == 2:  # neither loop is logged finely enough: said before any window is cut
            out += [_entry(log_id, name, None, "no data", coarse[role]) for role, name in (("inner", pair.inner),
                    ("outer", pair.outer))]  # fmt: skip
            continue
        try:
            window = span(where, pair.name, kind, also=("r_outer",))  # the attitude setpoint may stop sooner
            data = extract(where, pair.name, kind, window=window, gap_limit=1.0)
        except DatasetError as exc:
            tuned = any(r["loop"] == pair.name for r in runs)
            for role, name in (("inner", pair.inner), ("outer", pair.outer)):
                if role in coarse or tuned:
                    out.append(_entry(log_id, name, None, "no data", coarse.get(role, str(exc))))
            continue
        run = flown_run(data.gains_in_force, runs, pair.name)
        flown = None if run is not None else _flown_prediction(meta, pair.name, data.gains_in_force, models)
        for role, name in (("inner", pair.inner), ("outer", pair.outer)):
            setpoint, measured = _ROLES[role]
            if setpoint not in data.signals:
                if run is not None:  # a loop nobody tuned and the log cannot show: nothing to say
                    why = f"the log has no {setpoint} finely enough logged"
                    out.append(_entry(log_id, name, run, "no data", why))
                continue
            if data.sample_time > FINEST_NEEDED[role]:
                grid, needed = 1e3 * data.sample_time, 1e3 * FINEST_NEEDED[role]
                why = (
                    f"the log's {setpoint} and {measured} are on a {grid:.0f} ms grid, too coarse for this loop's "
                    f"step (≤ {needed:.0f} ms): {_finer_logging(meta)}"
                )
                out.append(_entry(log_id, name, run, "no data", why))
                continue
            promise = _promised(run, flown, role)
            length = _horizon(promise)
            # PID-Analyzer's 1.5 s windows for a 0.5 s response, shifted 0.2 s; a longer response, longer windows
            estimate = estimate_step_response(
                data.signals[setpoint], data.signals[measured], data.sample_time, min_movement=MIN_MOVEMENT[role],
                length=length, window=max(1.5, 2 * length), shift=max(0.2, length / 4),
            )  # fmt: skip
            if run is None and flown is not None and estimate.windows_used > 0 and flown[1][role] is not None:
                source, predicted = flown
                model = source["reference_models"].get(role)
                M = reference_from_document(model, data.sample_time) if model else predicted[role]
                check = check_against_reference(estimate, M, predicted=predicted[role])
                why = (
                    f"the gains in force (no run of ddtune's) predicted on the plant model of run {source['run_id']} "
                    f"({source['status']}): {check.reason}"
                )
                out.append(
                    {
                        **_entry(log_id, name, None, check.verdict, why),
                        **check.as_dict(),
                        "reason": why,
                        "model_run_id": source["run_id"],
                        "step": _curves(estimate, check),
                    }
                )
                continue
            if run is None:
                if estimate.windows_used == 0:
                    continue  # a loop nobody tuned, never moved: nothing to say
                found = response_metrics(estimate.t, estimate.mean)
                why = _why_no_run(pair.name, role, flown, models, meta)
                # NaN is not JSON: a figure the estimate cannot give is null
                metrics = {f"estimated_{k}": float(v) if np.isfinite(v) else None for k, v in asdict(found).items()}
                out.append(
                    {**_entry(log_id, name, None, "no run", why), "windows_used": estimate.windows_used, **metrics}
                )
                continue
            model = run["reference_models"].get(role)
            if not model:
                out.append(_entry(log_id, name, run, "no data", f"run {run['run_id']} kept no {role} reference model"))
                continue
            M = reference_from_document(model, data.sample_time)
            check = check_against_reference(estimate, M, predicted=promise)  # the run's prediction, read once above
            out.append(
                {
                    **_entry(log_id, name, run, check.verdict, check.reason),
                    **check.as_dict(),
                    "step": _curves(estimate, check),
                }
            )
    return out


def _finer_logging(meta) -> str:
    """What logs a loop's setpoint and measurement finely enough, on the log's autopilot."""
    if meta.format == "dataflash":
        return "log RATE and the attitude (ANG on 4.5+, ATT before) every loop: LOG_BITMASK with ATTITUDE_FAST (1)"
    return "log with SDLOG_PROFILE HIGH_RATE (bit 16)"


def _too_coarse(where: LakeLog, meta, loop: str) -> dict[str, str]:
    """{role: why} for each loop whose setpoint or measurement the whole log records too coarsely for its step."""
    from ingest import lake as lake_io
    from ingest.datasets import CHANNELS

    out = {}
    for role, roles in _ROLES.items():
        for r in roles:
            group, column, _ = CHANNELS[loop][r]
            found = lake_io.read_column(where.lake, group, where.log_id, column)
            if found is None or found[0].size < 3:
                break
            interval = float(np.median(np.diff(np.sort(found[0]))))
            if interval > FINEST_NEEDED[role]:
                source = meta.groups.get(group, group)
                out[role] = (
                    f"{source} ({group}.{column}) is logged every {1e3 * interval:.0f} ms, too coarse for this loop's "
                    f"step (≤ {1e3 * FINEST_NEEDED[role]:.0f} ms): {_finer_logging(meta)}"
                )
                break
    return out


SHORTEST_HORIZON, LONGEST_HORIZON = 0.5, 2.0  # s of step response estimated: a rate loop's to a slow yaw's


def _promised(run: dict | None, flown, role: str):
    """The closed loop a check holds the flight to (a transfer function), or None."""
    from tuning.px4_cascade import model_from_document

    if run is not None:
        document = (run.get("predicted_closed_loop") or {}).get(role)
        return model_from_document(document) if document else None
    return flown[1][role] if flown is not None else None


def _horizon(promised) -> float:
    """How long a step response to estimate: four of the promised loop's rise times (0.5 s for a rate loop, ≤ 2 s).

    A slow loop (a yaw attitude loop rises in about half a second) compared over half a second
    would be held to the start of its rise, never to where it goes.
    """
    import control

    if promised is None:
        return SHORTEST_HORIZON
    t = float(promised.dt) * np.arange(int(LONGEST_HORIZON / float(promised.dt)) + 1)
    step = np.asarray(control.step_response(promised, T=t).outputs, float).ravel()
    if not np.all(np.isfinite(step)) or abs(step[-1]) < 1e-9:
        return SHORTEST_HORIZON
    rise = float(control.step_info(step, T=t)["RiseTime"])
    return float(np.clip(4 * rise, SHORTEST_HORIZON, LONGEST_HORIZON)) if np.isfinite(rise) else SHORTEST_HORIZON


def _why_no_run(loop: str, role: str, flown, models: list[dict], meta) -> str:
    """Why a loop's flight is held to nothing: what the store lacks, or what ddtune cannot predict of it."""
    if flown is not None and flown[1][role] is None:
        return (
            f"the attitude controller in this log feeds its target's rate forward (ATC_RATE_FF_ENAB 1), which ddtune's "
            f"attitude model (the P law, as SYSTEMID flies it) leaves out: run {flown[0]['run_id']}'s model predicts "
            "the rate loop only; the measured step is shown"
        )
    if not any(m["loop"] == loop for m in models):
        return (
            f"no run of this aircraft ({meta.aircraft_id}) has tuned {loop}: nothing to hold this flight to; "
            "the measured step is shown"
        )
    return "no recommended run of this aircraft flies the gains in force in this log"


def _flown_prediction(meta, loop: str, gains_in_force: dict[str, float], models: list[dict]):
    """(the latest run of ``loop`` with a plant model, the gains in force predicted on it), or None."""
    from tuning import ardupilot_cascade, px4_cascade

    cascade = ardupilot_cascade if meta.format == "dataflash" else px4_cascade
    version = meta.details.get("firmware") if meta.format == "dataflash" else meta.px4_version
    for source in models:
        if source["loop"] != loop:
            continue
        predicted = cascade.predict_flown(loop, gains_in_force, source["plant_model"], version)
        if predicted is not None:
            return source, predicted
    return None


def store_checks(engine, lake: Folder, checks: list[dict]) -> None:
    """The checks that matched a run, into the store's ``field_check`` table (a re-check keeps the first)."""
    from store.writes import FieldCheckRecord, record_field_checks

    keep = [c for c in checks if c["run_id"] is not None and c["verdict"] in _VERDICTS]
    shas = {log_id: read_log_meta(lake, log_id).sha256 for log_id in {c["log_id"] for c in keep}}
    records = []
    for c in keep:
        metrics = {
            k: v for k, v in c.items() if k.startswith(("estimated_", "expected_", "reference_", "against", "step"))
        }
        records.append(
            FieldCheckRecord(
                c["run_id"],
                shas[c["log_id"]],
                c["loop"],
                c["verdict"],
                c["reason"],
                c["matching_error"],
                c["windows_used"],
                metrics,
            )
        )
    record_field_checks(engine, records)


def check_paths(paths, settings, aircraft_id: str | None = None) -> dict:
    """``ddtune check``: {"checks", "failed"} — every flight log under ``paths`` ingested, checked and stored.

    ``aircraft_id`` names the aircraft of logs without ``sys_uuid`` (as ``ddtune tune --aircraft``).
    """
    from . import work

    engine = settings.engine()
    done, failed = work.ingest_paths(paths, settings.lake, engine, aircraft_id=aircraft_id)
    checks = []
    for d in done:
        if d["format"] not in FLIGHT_FORMATS:
            continue
        try:
            found = check_log(d["log_id"], settings.lake, engine)
        except DatasetError as exc:
            failed.append({"path": d["path"], "reason": str(exc)})
            continue
        store_checks(engine, settings.lake, found)
        checks += found
    return {"checks": checks, "failed": failed}


_VERDICTS = ("delivered", "deviates", "not enough excitation")


def _curves(estimate, check) -> dict:
    """The estimated step (mean, spread) and the expected one, for the reports (rounded: figures, not numerics)."""

    def rounded(values) -> list:
        return [None if not np.isfinite(v) else round(float(v), 4) for v in values]

    return {
        "dt": float(estimate.t[1] - estimate.t[0]),
        "estimated": rounded(estimate.mean),
        "spread": rounded(estimate.spread),
        "expected": rounded(check.expected_step) if check.expected_step is not None else [],
    }


def _entry(log_id: str, loop: str, run: dict | None, verdict: str, reason: str) -> dict:
    return {
        "log_id": log_id,
        "loop": loop,
        "run_id": run["run_id"] if run else None,
        "verdict": verdict,
        "reason": reason,
        "matching_error": None,
        "windows_used": 0,
    }
