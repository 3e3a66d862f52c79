"""Plain functions that join two stages (no Prefect): ingest and register a log, find its experiments,
tune a dataset, record the run. The CLI calls them directly; the flows wrap them in tasks.

Method per experiment kind (the documented defaults; a spec overrides them):

* ``open-loop`` — cascade VRFT with the OE(5,5) instrument (Steiglitz–McBride; ARX is biased
  under output noise, benchmarks/README.md).
* ``closed-loop-input`` — ū = τ − C_d(r, ω, ω̇) from :func:`tuning.px4.reconstruct_excitation`
  with the gains in force, then the closed-loop instrument (thesis (4.5), PBSID) with the
  excitation at the plant input; C_d is both loops as flown (rate law with the log's
  ``IMU_DGYRO_CUTOFF`` D-term filter, attitude P).
* ``closed-loop-reference`` — the closed-loop instrument with the excitation at the rate
  setpoint: PX4's autotuner's logged ``rate_sp`` where the log has it, else
  r − K_P·(θ_sp − θ) (the attitude law for small angles).
* position loops (``x-position``, ``y-position``; open-loop only) — the thesis's velocity PID
  (D on the measurement) and position P (section 6.3), certified on pitch → acceleration with
  the integrator moved into the controller; gains in PX4's m/s² per m/s.

Automatic reference models (no spec, or ``wn = "auto"``): a second-order model with the plant's
input delay (estimated from the data), ζ = 0.5 (attitude) or 0.7 with a zero at 1.4·ω_n
(velocity); ω_n is ``AUTO_FRACTION`` of the largest ω_n in the bounds whose cascade passes both
certificates (:func:`tuning.reference.search_bandwidth`), and the outer model has ω_n,o =
``AUTO_OUTER_RATIO``·ω_n,i with ζ = 0.7. The search counts an ω_n whose gains exceed a PX4
maximum (:mod:`tuning.px4_ranges`) as too fast.

PX4 attitude cascades tuned by VRFT are refined on the data's plant model
(``cascade.tune(refine=True)``; the spec's ``refine = false`` turns it off). A certified run is
"recommended" unless its rate loop crosses over below ``KEEP_CURRENT_CROSSOVER`` of the flown
one's ("keep current") or a gain lies outside PX4's documented range ("out of range").
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ingest import IngestError, ingest_file
from ingest import lake as lake_io
from ingest.datasets import CHANNELS, Dataset, DatasetError, LakeLog, detect_windows, extract, span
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

from .config import code_version
from .spec import ExperimentSpec, Reference, Spec, TuningSpec, Weight

__all__ = [
    "AUTO_FRACTION",
    "AUTO_OUTER_RATIO",
    "Survey",
    "TunedRun",
    "code_version",
    "datasets_for",
    "experiments_for",
    "ingest_and_register",
    "log_record",
    "record_tuned_run",
    "stored_run",
    "survey",
    "tune_dataset",
]

AUTO_FRACTION = 0.7  # of the certified bandwidth limit: margin for what one experiment cannot show
AUTO_OUTER_RATIO = 0.5
# position: thesis 6.3 flew 1.3 rad/s; models matched faster on a simple plant destabilised the real aircraft
AUTO_BOUNDS = {"attitude": (10.0, 150.0), "position": (0.5, 2.0)}
ATTITUDE_LOOPS = ("roll-attitude", "pitch-attitude", "yaw-attitude")
POSITION_LOOPS = ("x-position", "y-position")
MOCAP_SAMPLE_TIME = 0.01  # s: position experiments tuned on a paired mocap stream


# --------------------------------------------------------------------------- ingest
def log_record(meta: dict, aircraft_name: str | None = None) -> LogRecord:
    """The store's record of a log, from its meta.json (flight logs and mocap files alike)."""
    start = datetime.fromisoformat(meta["start_utc"]) if meta.get("start_utc") else None
    config = meta.get("configuration")
    return LogRecord(
        meta["sha256"],
        meta["aircraft_id"],
        start,
        meta.get("start_utc_source"),
        aircraft_name=aircraft_name,
        configuration=ConfigurationRecord(config["fingerprint"], config["attributes"], start)
        if config and start
        else None,
        lake_path=str(Path("logs") / meta["log_id"]),
        px4_version=meta.get("px4_version"),
        format=meta.get("format"),
        quality=meta.get("quality", {}),
    )


def ingest_and_register(
    path: str | Path,
    lake: Path,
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
    flight = lake_io.read_meta(lake, pair_with) if pair_with else None
    if pair_with and flight is None:
        raise IngestError(f"no log {pair_with!r} in the lake at {lake} to pair {p} with: ingest the flight log first")
    try:
        res = ingest_file(
            p,
            lake,
            aircraft_id=flight["aircraft_id"] if flight else aircraft_id,
            attributes=attributes,
            units=units,
            up=up,
            decoder=decoder,
        )
    except (IngestError, OSError) as exc:
        if p.is_file():
            from ingest.ulog import file_sha256

            record_quarantine(engine, str(p), file_sha256(p), str(exc))
        raise IngestError(str(exc)) from exc
    meta = lake_io.read_meta(lake, res.log_id)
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
        "start_utc_source": meta.get("start_utc_source"),
    }
    if flight is not None:
        from ingest.pairing import pair_mocap

        pairing = pair_mocap(lake, flight["log_id"], res.log_id, body=body)
        report["paired"] = {
            "flight_log_id": pairing.flight_log_id,
            "source": pairing.source,
            "offset_s": pairing.alignment.offset,
            "quality": pairing.alignment.quality,
            "checks": pairing.checks,
        }
    return report


# --------------------------------------------------------------------------- experiments
Detected = tuple[tuple[float, float], tuple[str, ...]]  # (window, the reasons it was chosen)


@dataclass(frozen=True)
class Survey:
    """What was looked for in one log: the experiments to tune, and for every loop pair why or why not.

    ``notes`` are one sentence per loop pair ("pitch-attitude: …"); ``causes`` sorts the loop
    pairs left untuned (:class:`ingest.datasets.DatasetError` causes: "logging", "no experiment",
    "channels", "data"); ``refused`` is set when the log is not one ddtune tunes at all (not a
    multirotor). Serialisable as JSON (:meth:`document`) for a flow's task result.
    """

    experiments: list[ExperimentSpec]
    notes: list[str]
    detected: dict[str, Detected] = field(default_factory=dict)
    causes: dict[str, str] = field(default_factory=dict)
    refused: str | None = None

    def document(self) -> dict:
        return {
            "experiments": [asdict(e) for e in self.experiments],
            "notes": self.notes,
            "detected": self.detected,
            "causes": self.causes,
            "refused": self.refused,
        }

    @classmethod
    def from_document(cls, d: dict) -> Survey:
        from .spec import experiment_from_dict

        detected = {k: (tuple(v[0]), tuple(v[1])) for k, v in d.get("detected", {}).items()}
        return cls(
            [experiment_from_dict(e) for e in d["experiments"]],
            list(d["notes"]),
            detected,
            dict(d.get("causes", {})),
            d.get("refused"),
        )

    def why_nothing(self) -> str:
        """One line for a log with no experiment: refused, an ordinary flight, or what the log lacks."""
        from tuning.px4_vehicle import EXPERIMENTS_TO_FLY

        if self.refused:
            return self.refused
        causes = set(self.causes.values())
        if causes and causes <= {"no experiment", "channels"} and "no experiment" in causes:
            head = "ordinary flight: no experiment found (nothing in the log excites a loop pair)"
        elif "logging" in causes:
            head = "no experiment can be found: the log does not record what tuning needs at the loop rate"
        else:
            head = "no experiment found"
        return f"{head}; {EXPERIMENTS_TO_FLY}"


def survey(lake: Path, log_id: str, spec: Spec | None) -> Survey:
    """:func:`experiments_for`, kept beside the log in the lake for the same meta.json, spec and code.

    Finding the experiments reads every channel and replays PX4's rate law (seconds); a log tuned
    again unchanged should cost a lookup. The key covers meta.json's bytes (a reconfigured or
    re-read log is surveyed again), the spec's experiments and ddtune's version.
    """
    import hashlib
    import json

    meta_file = lake_io.meta_path(lake, log_id)
    if not meta_file.is_file():
        return experiments_for(lake, log_id, spec)
    experiments = [asdict(e) for e in spec.experiments] if spec is not None else None
    key = hashlib.blake2b(digest_size=12)
    for part in (meta_file.read_bytes(), json.dumps(experiments, sort_keys=True).encode(), code_version().encode()):
        key.update(part)
        key.update(b"\0")
    cached = lake_io.derived_path(lake, log_id, f"survey-{key.hexdigest()}.json")
    if cached.is_file():
        try:
            return Survey.from_document(json.loads(cached.read_text(encoding="utf-8")))
        except (ValueError, KeyError, TypeError):
            pass  # a damaged cache is recomputed
    found = experiments_for(lake, log_id, spec)
    lake_io.write_json_atomic(cached, found.document())
    return found


def experiments_for(lake: Path, log_id: str, spec: Spec | None) -> Survey:
    """The experiments to tune in a log, why each loop pair was taken or left, and the windows found.

    With a spec that lists experiments, those (a missing kind is found from the log). Without:
    every loop pair the log carries whose experiment is detected — the kind from the log: no rate
    setpoint (absent, or NaN: loops off) → open-loop; the autotuner's rate_sp exciting →
    closed-loop-reference; else closed-loop-input when the reconstructed ū is rich. The windows
    found on the way (loop → (window, reasons)) go to :func:`datasets_for`, which need not
    detect them again. A log whose ``MAV_TYPE`` (or airframe) is not a multirotor is refused.
    """
    from tuning.px4_vehicle import vehicle_type

    log = LakeLog(lake, log_id)
    meta = lake_io.read_meta(lake, log_id) or {}
    vehicle = vehicle_type(meta.get("parameters", {}))
    if vehicle.multirotor is False:
        refused = (
            f"not a multirotor: the log's {vehicle.evidence} is a {vehicle.name}; ddtune tunes PX4's multirotor "
            "rate, attitude and position loops (MC_*, MPC_*) only"
        )
        return Survey([], [refused], refused=refused)
    notes: list[str] = []
    causes: dict[str, str] = {}
    if spec is not None and spec.experiments:
        out = []
        for e in spec.experiments:
            kind = e.kind or _kind_of(log, e.loop, notes, causes)
            if kind is not None:
                out.append(replace(e, kind=kind))
        return Survey(out, notes, {}, causes)
    out, detected = [], {}
    for loop in ATTITUDE_LOOPS + POSITION_LOOPS:
        kind = _kind_of(log, loop, notes, causes)
        if kind is None:
            continue
        try:
            detected[loop] = _window(log, loop, kind, ExperimentSpec(loop, kind))
        except DatasetError as exc:
            notes.append(f"{loop}: no {kind} experiment ({str(exc).removeprefix(f'{loop}: ')})")
            causes[loop] = exc.cause
            continue
        out.append(ExperimentSpec(loop, kind))
        notes.append(f"{loop}: {kind} experiment found ({_KIND_REASONS[kind]})")
    return Survey(out, notes, detected, causes)


_KIND_REASONS = {
    "open-loop": "no rate setpoint in the log (absent, or NaN: the loops were off)",
    "closed-loop-reference": "PX4's autotuner logged an excitation on the rate setpoint",
    "closed-loop-input": "the loops were closed and ū = τ − C_d(r, ω, ω̇) is rich",
}


def _kind_of(log: LakeLog, loop: str, notes: list[str], causes: dict[str, str]) -> str | None:
    meta = lake_io.read_meta(log.lake, log.log_id) or {}
    groups = set(meta.get("groups", {}))
    channels = CHANNELS[loop]
    needed = {channels[r][0] for r in ("u", "y_inner", "y_outer")}
    if not needed <= groups:
        notes.append(f"{loop}: the log has no {', '.join(sorted(needed - groups))}")
        causes[loop] = "channels"
        return None
    r_group, r_column, _ = channels["r_inner"]
    if loop in POSITION_LOOPS:
        # position loops off: no velocity setpoint; the experiment is the attitude setpoint's
        if _has_values(log, r_group, r_column):
            notes.append(f"{loop}: the velocity loop was on (a velocity setpoint is logged): no open-loop experiment")
            causes[loop] = "no experiment"
            return None
        return "open-loop"
    if not _has_values(log, r_group, r_column):
        return "open-loop"
    if "excitation" in channels and _has_values(log, *channels["excitation"][:2], nonzero=True):
        return "closed-loop-reference"
    return "closed-loop-input"


def _has_values(log: LakeLog, group: str, column: str, nonzero: bool = False) -> bool:
    try:
        frame = lake_io.read_channel(log.lake, group, log.log_id)
    except FileNotFoundError:
        return False
    if column not in frame:
        return False
    values = frame[column].to_numpy(dtype=float)
    values = values[np.isfinite(values)]
    return bool(values.size and (np.any(values != 0) if nonzero else True))


def _window(log: LakeLog, loop: str, kind: str, e: ExperimentSpec) -> tuple[tuple[float, float], tuple[str, ...]]:
    """The experiment's window: the spec's, or detected on its excitation (ū for closed-loop-input)."""
    if e.window is not None:
        return e.window, ()
    excitation = None
    if kind == "closed-loop-input":
        whole = extract(log, loop, kind, window=span(log, loop, kind), sample_time=e.sample_time)
        excitation = (whole.t, _input_excitation(whole))
    # a position experiment's PRBS holds each level ~0.5 s, so a 2 s piece can hold one level throughout
    segment = 3.0 if loop in POSITION_LOOPS else 2.0
    found = detect_windows(log, loop, kind, excitation=excitation, segment=segment)
    best = max(found, key=lambda w: w.end - w.start)
    return (best.start, best.end), best.reasons


def datasets_for(lake: Path, log_id: str, experiment: ExperimentSpec, detected: Detected | None = None) -> Dataset:
    """The experiment's dataset: window from the spec, ``detected`` by :func:`experiments_for`, or detected
    here (on ū for input-excited flights)."""
    log = LakeLog(lake, log_id)
    if experiment.source == "mocap" and experiment.sample_time is None:
        # a 100–250 Hz camera system cannot feed a 250 Hz grid; the position loops are slow enough for 100 Hz
        experiment = replace(experiment, sample_time=MOCAP_SAMPLE_TIME)
    if experiment.window is None and detected is not None:
        window, reasons = detected
    else:
        window, reasons = _window(log, experiment.loop, experiment.kind, experiment)
    data = extract(
        log,
        experiment.loop,
        experiment.kind,
        window=window,
        sample_time=experiment.sample_time,
        source=experiment.source,
    )
    return replace(data, detection=reasons)


# --------------------------------------------------------------------------- tuning
@dataclass(frozen=True)
class TunedRun:
    """One (log, loop pair) tuned: what the store records and what ``ddtune tune --json`` prints."""

    log_id: str
    sha256: str
    aircraft_id: str
    loop: str
    kind: str
    window: tuple[float, float]
    sample_time: float
    method: str
    status: str
    reason: str
    gains: dict[str, float] = field(default_factory=dict)
    previous: dict[str, float | None] = field(default_factory=dict)
    certificate: dict[str, object] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    metrics: dict[str, float] = field(default_factory=dict)
    artefacts: dict[str, object] = field(default_factory=dict)
    spec: dict[str, object] = field(default_factory=dict)
    gain_loops: dict[str, str] = field(default_factory=dict)  # PX4 name → the loop it belongs to


def tune_dataset(data: Dataset, experiment: ExperimentSpec, meta: dict, chosen: str | None = None) -> TunedRun:
    """Tune one dataset's loop pair as the experiment says; a failure is a run with status "failed".

    ``chosen``: why the experiment's kind was chosen when the log decided it (kept in the artefacts).
    """
    from tuning import NonMinimumPhaseError, TuningInputError

    started = time.perf_counter()
    base = dict(
        log_id=meta["log_id"],
        sha256=meta["sha256"],
        aircraft_id=meta["aircraft_id"],
        loop=data.loop,
        kind=data.kind,
        window=data.window,
        sample_time=data.sample_time,
        spec=_spec_dict(experiment),
    )
    try:
        plan = _plan(data, experiment, meta)
        result, models, trace = _tune_cascade(data, plan)
    except (TuningInputError, NonMinimumPhaseError, DatasetError, ValueError) as exc:
        return TunedRun(method=experiment.tuning.method, status="failed", reason=str(exc), **base)
    run = _outcome(base, data, plan, result, models, trace, time.perf_counter() - started)
    return replace(run, artefacts={**run.artefacts, "kind_chosen": chosen}) if chosen else run


@dataclass(frozen=True)
class _Plan:
    """What tuning a dataset takes: families, instrument, reference settings and PX4 mapping."""

    axis: str
    position: bool
    inner: object
    outer: object
    instrument: object
    instrument_name: str
    tuning: TuningSpec
    delay: int
    version: str
    params: dict[str, float]


def _plan(data: Dataset, e: ExperimentSpec, meta: dict) -> _Plan:
    from tuning import controllers, identify, px4, vrft
    from tuning.exceptions import TuningInputError

    t = e.tuning
    axis = data.loop.split("-")[0]
    position = data.loop in POSITION_LOOPS
    params = dict(data.gains_in_force)
    version = meta.get("px4_version") or "v1.14.0"
    Ts = data.sample_time
    s = data.signals
    if position and data.kind != "open-loop":
        raise TuningInputError(f"{data.loop}: only open-loop position experiments are tuned so far, not {data.kind}")
    if t.structure == "pid":
        inner = controllers.pid(Ts)
    elif position:
        inner = controllers.px4_rate(Ts)
    else:
        # the family the aircraft flies: PX4's D term on the IMU_DGYRO_CUTOFF-filtered derivative
        inner = controllers.px4_rate(Ts, feedforward=t.feedforward, d_filter=_d_filter(params, Ts))
    outer = controllers.proportional()
    nk = identify.estimate_delay(s["u"], s["y_inner"], 5, 5)
    choice = t.instrument or ("oe" if data.kind == "open-loop" else "closed-loop")
    if choice == "closed-loop" and data.kind == "open-loop":
        raise TuningInputError("instrument 'closed-loop' is for closed-loop data; this experiment is open-loop")
    if choice in ("oe", "arx", "none") and data.kind != "open-loop":
        raise TuningInputError(
            f"instrument {choice!r} on {data.kind} data is biased by the fed-back noise: use 'closed-loop'"
        )
    if choice == "oe":
        instrument = vrft.OE(*t.oe)
    elif choice == "arx":
        instrument = vrft.ARX(t.arx[0], t.arx[1])
    elif choice == "none":
        instrument = None
    else:
        rate_loop = f"{axis}-rate"
        flown = px4.gains_from_parameters(rate_loop, params, version=version)
        missing = {"kp", "ki", "kd"} - set(flown)
        if missing:
            raise TuningInputError(f"the log lacks the rate gains in force ({sorted(missing)}) that C_d needs")
        cd_family = controllers.px4_rate(Ts, d_filter=_d_filter(params, Ts))
        att_p = float(params.get(f"MC_{axis.upper()}_P", 0.0))
        theta_d = [flown["kp"], flown["ki"], flown["kd"]]
        cd = ((cd_family, theta_d), (outer, [att_p])) if att_p > 0 else (cd_family, theta_d)
        if data.kind == "closed-loop-input":
            excitation, where = _input_excitation(data), "input"
        else:
            excitation, where = _reference_excitation(data, att_p), "reference"
        instrument = vrft.ClosedLoop(excitation, cd, where=where, delay=max(nk - 1, 0))
    name = choice if instrument is None else instrument.describe()
    return _Plan(axis, position, inner, outer, instrument, name, t, max(nk - 1, 0), version, params)


def _d_filter(params: dict, Ts: float) -> float | None:
    cutoff = params.get("IMU_DGYRO_CUTOFF")
    return float(cutoff) if cutoff and 0 < float(cutoff) < 0.5 / Ts else None


def _input_excitation(data: Dataset) -> np.ndarray:
    """ū = τ − C_d(r, ω, ω̇): PX4's rate law replayed with the gains in force (tuning.px4)."""
    from tuning import px4

    s, params = data.signals, data.gains_in_force
    axis = data.loop.split("-")[0]
    missing = [r for r in ("r_inner", "y_inner_dot") if r not in s]
    if missing:
        coarse = any(w.endswith(f"({r} left out)") for r in missing for w in data.warnings)
        what = " and ".join({"r_inner": "rate setpoint", "y_inner_dot": "rate derivative"}[r] for r in missing)
        remedy = (
            "log with SDLOG_PROFILE HIGH_RATE (bit 16)"
            if coarse
            else "the log has no topic with it (vehicle_angular_acceleration on PX4 v1.11–v1.13, "
            "vehicle_angular_velocity.xyz_derivative from v1.14; older firmware logs none): on such firmware fly "
            "PX4's autotuner or an open-loop test bed instead"
        )
        raise DatasetError(
            f"{data.loop}: reconstructing the excitation ū = τ − C_d(r, ω, ω̇) needs the logged {what}: {remedy}",
            cause="logging",
        )
    name = {"roll": "ROLL", "pitch": "PITCH", "yaw": "YAW"}[axis]
    gains = px4.RateGains(
        p=float(params.get(f"MC_{name}RATE_P", 0.0)),
        i=float(params.get(f"MC_{name}RATE_I", 0.0)),
        d=float(params.get(f"MC_{name}RATE_D", 0.0)),
        ff=float(params.get(f"MC_{name}RATE_FF", 0.0)),
        k=float(params.get(f"MC_{name}RATE_K", 1.0)),
        int_lim=float(params.get(f"MC_{name[0]}R_INT_LIM", 0.3)),
    )
    return px4.reconstruct_excitation(
        s["u"], s["r_inner"], s["y_inner"], s["y_inner_dot"], gains, data.sample_time, integral0="zero-mean"
    )


def _reference_excitation(data: Dataset, att_p: float) -> np.ndarray:
    """The rate-setpoint excitation: the autotuner's logged rate_sp, else r − K_P·(θ_sp − θ)."""
    s = data.signals
    if "excitation" in s:
        return s["excitation"]
    if "r_outer" not in s or "r_inner" not in s:
        raise DatasetError(f"{data.loop}: no autotune rate_sp, and no rate and attitude setpoints to recover it")
    return s["r_inner"] - att_p * (s["r_outer"] - s["y_outer"])


def _tune_cascade(data: Dataset, plan: _Plan):
    """Cascade VRFT (or CbT) at the spec's reference models, or at the automatic ones."""
    from tuning import cascade, reference

    Ts = data.sample_time
    s = data.signals
    t = plan.tuning
    kind = "position" if plan.position else "attitude"

    def models(ref_i: Reference, ref_o: Reference, wn_i: float, wn_o: float):
        Mi = _model(ref_i, wn_i, Ts, plan.delay)
        Mo = _model(ref_o, wn_o, Ts, plan.delay)
        return Mi, Mo

    def run(Mi, Mo):
        kwargs = dict(
            inner=plan.inner,
            outer=plan.outer,
            Wi=_weight(t.inner.weight, Ts),
            Wo=_weight(t.outer.weight, Ts) if t.outer.weight else _default_outer_weight(kind, Ts),
            method=t.method,
            certify=t.certify,
        )
        if t.method == "vrft":
            kwargs["instrument"] = plan.instrument
            # PX4's filtered D term keeps VRFT's criterion off J_MR: close the gap on the data's model
            kwargs["refine"] = t.refine and plan.inner.px4_flyable and not plan.position
        if plan.position:
            kwargs.update(inner_plant_integrates=True, inner_output_rate=s.get("y_inner_dot"))
        return cascade.tune(s["u"], s["y_inner"], s["y_outer"], Mi, Mo, **kwargs)

    ref_i = t.inner.reference or _auto_reference(kind, "inner")
    ref_o = t.outer.reference or _auto_reference(kind, "outer")
    trace = ()
    if ref_i.wn == "auto":
        lo, hi = ref_i.bounds or AUTO_BOUNDS[kind]

        def attempt(M):
            # the search proposes ω_n through M; the models (a zero that scales with ω_n, the outer
            # loop's ω_n) are rebuilt from it
            wn = _natural_frequency(M, Ts)
            result = run(_model(ref_i, wn, Ts, plan.delay), _model(ref_o, _outer_wn(ref_o, wn), Ts, plan.delay))
            _within_ranges_above(result, plan)
            return result

        from . import progress

        made = iter(range(1, 100))
        expected = 2 + int(np.ceil(np.log2(np.log(hi / lo) / np.log(1.05))))  # the bisection's steps

        def shown(step) -> None:
            progress.report("bandwidth search", next(made), expected, f"ω_n {step.wn:.3g} rad/s: {step.status}")

        search = reference.search_bandwidth(
            attempt, ref_i.zeta, Ts, bounds=(lo, hi), delay=plan.delay, rtol=0.05, on_step=shown
        )
        trace = search.trace
        if search.wn is None:
            raise ValueError(_nothing_certified(search.trace, lo, hi))
        wn_i = AUTO_FRACTION * search.wn
    else:
        wn_i = float(ref_i.wn)
    wn_o = _outer_wn(ref_o, wn_i)
    Mi, Mo = models(ref_i, ref_o, wn_i, wn_o)
    return run(Mi, Mo), {"inner": (ref_i, wn_i), "outer": (ref_o, wn_o)}, trace


def _nothing_certified(trace, lo: float, hi: float) -> str:
    """Why the search found no ω_n: the verdict at the slowest ω_n tried, and what would change it."""
    slowest = min(trace, key=lambda s: s.wn) if trace else None
    if slowest is None:
        return f"no ω_n in {lo:g}–{hi:g} rad/s was tried: give the reference models in a spec"
    why = slowest.reason or slowest.status
    if "resolve" in why or "below" in why:
        advice = "a longer experiment, or more low-frequency excitation (a longer PRBS hold)"
    elif "crossover" in why or "fewer than three" in why:
        advice = "excitation up to the loop's crossover (a shorter PRBS hold) and a longer experiment"
    elif "PX4's documented range" in why:
        advice = "a reference model that needs gains inside PX4's ranges (a spec with its ω_n)"
    else:
        advice = "a longer experiment with more low-frequency excitation, or reference models in a spec"
    return (
        f"no ω_n in {lo:g}–{hi:g} rad/s gives a cascade that passes both certificates; at the slowest tried, "
        f"ω_n = {slowest.wn:.3g} rad/s: {why}. What would change it: {advice}; or give the reference models in "
        "a spec ([experiment.tuning] inner.reference = { wn = …, zeta = … })"
    )


def _within_ranges_above(result, plan: _Plan) -> None:
    """Raise ValueError when a gain exceeds PX4's documented maximum (the search then counts ω_n as too fast).

    Only the upper bounds: gains grow with ω_n, so an attempt above a maximum is too fast, while one
    below a minimum is left to the run's status (the bisection needs "fails above, passes below").
    """
    from tuning import px4_ranges

    if not result.inner.family.px4_flyable:
        return
    gains, _ = _px4_gains(result, plan)
    above = [
        v for v in px4_ranges.violations(gains, plan.version) if v.range.high is not None and v.value > v.range.high
    ]
    if above:
        raise ValueError("; ".join(v.describe() for v in above))


def _auto_reference(kind: str, which: str) -> Reference:
    if which == "outer":
        return Reference("auto", 0.7)
    if kind == "position":
        return Reference("auto", 0.7, zero=-1.0)  # zero −1: at 1.4·ω_n (resolved in _zero)
    return Reference("auto", 0.5)


def _outer_wn(ref_o: Reference, wn_i: float) -> float:
    return AUTO_OUTER_RATIO * wn_i if ref_o.wn == "auto" else float(ref_o.wn)


def _zero(ref: Reference, wn: float | None) -> float | None:
    if ref.zero is None or ref.zero > 0:
        return ref.zero
    return None if wn is None else 1.4 * wn


def _natural_frequency(M, Ts: float) -> float:
    # the ω_n search_bandwidth chose, back from M's poles (the slowest complex pair)
    poles = np.roots(np.asarray(M.den[0][0], float))
    poles = poles[np.abs(poles) > 1e-9]
    s = np.log(poles) / Ts
    return float(np.max(np.abs(s)))


def _model(ref: Reference, wn: float, Ts: float, delay: int):
    from tuning import reference

    d = delay if ref.delay is None else round(ref.delay / Ts)
    return reference.second_order(wn, ref.zeta, Ts, delay=d, pole=ref.pole, zero=_zero(ref, wn))


def _weight(w: Weight | None, Ts: float):
    from tuning import reference

    return None if w is None else reference.butterworth(w.butterworth_order, w.cutoff, Ts)


def _default_outer_weight(kind: str, Ts: float):
    """Thesis tables 6.1 and 6.9: W_o a 9th-order Butterworth at 200 rad/s (attitude), 80 rad/s (position)."""
    from tuning import reference

    return reference.butterworth(9, 200.0 if kind == "attitude" else 80.0, Ts)


def _outcome(base: dict, data: Dataset, plan: _Plan, result, models, trace, seconds: float) -> TunedRun:
    from tuning import px4_ranges

    params = plan.params
    certs = {"inner": result.inner.certificate, "outer": result.outer.certificate}
    statuses = {c.status for c in certs.values()}
    flyable = result.inner.family.px4_flyable
    if not flyable:
        status = "comparison only"
        reason = "the SISO PID differentiates the setpoint: stock PX4 cannot fly it"
    elif statuses == {"pass"}:
        status, reason = "recommended", "both loops certified: " + "; ".join(c.reason for c in certs.values())
    elif "fail" in statuses:
        status = "rejected"
        reason = "; ".join(f"{k}: {c.reason}" for k, c in certs.items() if c.status == "fail")
    else:
        status = "uncertified"
        reason = "; ".join(f"{k}: {c.reason}" for k, c in certs.items() if c.status != "pass")
    gains, gain_loops = _px4_gains(result, plan) if flyable else ({}, {})
    figures = _against_flown(result, plan) if status == "recommended" else None
    if figures is not None and figures["slower"]:
        status, reason = "keep current", _keep_current_reason(figures, models, certs["inner"])
    out_of_range = px4_ranges.violations(gains, plan.version)
    if status == "recommended" and out_of_range:
        status = "out of range"
        reason = (
            "; ".join(v.describe() for v in out_of_range)
            + ": both loops certified, but PX4 does not accept the value as documented (export refuses it "
            "unless --force); give a slower or faster reference model in a spec"
        )
    previous = {name: (float(params[name]) if name in params else None) for name in gains}
    passed = [c for c in certs.values() if c.status == "pass"]
    margins = [float(c.margin) for c in certs.values() if np.isfinite(c.margin)]
    deltas = [float(c.delta) for c in certs.values() if np.isfinite(c.delta)]
    certificate = {
        "status": "pass" if statuses == {"pass"} else ("fail" if "fail" in statuses else "uncertified"),
        "passed": len(passed) == 2,
        "margin": min(margins) if margins else None,
        "delta": max(deltas) if deltas else None,
    }
    metrics = {"cost_inner": result.inner.cost, "cost_outer": result.outer.cost, "seconds": seconds}
    model = _model_document(result.plant_model)
    predicted = _predicted_cost(result, models, data.sample_time, plan)
    if predicted is not None:
        metrics["predicted_jmr_inner"] = predicted
    for k, c in certs.items():
        if np.isfinite(c.delta):
            metrics[f"certificate_delta_{k}"] = float(c.delta)
            metrics[f"certificate_margin_{k}"] = float(c.margin)
    for k, (_, wn) in models.items():
        metrics[f"wn_{k}"] = float(wn)
    if figures is not None:
        metrics.update({k: v for k, v in figures.items() if k != "slower" and np.isfinite(v)})
    warnings = tuple(f"inner: {w}" for w in result.inner.warnings) + tuple(f"outer: {w}" for w in result.outer.warnings)
    artefacts = {
        "warnings": list(warnings),
        "certificates": {
            k: {
                "status": c.status,
                "reason": c.reason,
                "assumptions": list(c.assumptions),
                "delta": _finite(c.delta),
                "margin": _finite(c.margin),
                "band": [_finite(x) for x in c.band],
                "binding_frequency": _finite(c.binding_frequency),
            }
            for k, c in certs.items()
        },
        "reference_models": {
            k: {
                "wn": wn,
                "zeta": ref.zeta,
                "delay_s": plan.delay * data.sample_time if ref.delay is None else ref.delay,
                "zero": _zero(ref, wn),
                "pole": ref.pole,
            }
            for k, (ref, wn) in models.items()
        },
        "instrument": plan.instrument_name,
        "plant_model": model,
        "detection": list(data.detection),
        "dataset_warnings": list(data.warnings),
        "gains_tuned": {"inner": result.inner.gains, "outer": result.outer.gains},
        "bandwidth_search": [
            {"wn": s.wn, "passed": s.passed, "status": s.status, "margin": _finite(s.margin), "reason": s.reason}
            for s in trace
        ],
    }
    return TunedRun(
        method=f"{plan.tuning.method} ({plan.instrument_name})",
        status=status,
        reason=reason,
        gains=gains,
        previous=previous,
        certificate=certificate,
        warnings=warnings,
        metrics=metrics,
        artefacts=artefacts,
        gain_loops=gain_loops,
        **base,
    )


# A recommendation must not make the aircraft slower than what it flies: the tuned rate loop may
# not cross over below this fraction of the flown one's, while the flown loop is this well damped.
KEEP_CURRENT_CROSSOVER = 0.5
KEEP_CURRENT_PHASE_MARGIN = 30.0  # degrees


def _against_flown(result, plan: _Plan) -> dict | None:
    """The tuned and the flown rate loop on the certificates' model: crossovers, phase margins, "slower"."""
    from tuning import px4, validate

    model = result.plant_model
    if model is None or plan.position:
        return None
    flown = px4.gains_from_parameters(f"{plan.axis}-rate", plan.params, version=plan.version)
    family = result.inner.family
    if not {"kp", "ki", "kd"} <= set(flown):
        return None
    theta_flown = family.theta({"kff": 0.0, **flown})
    new = validate.loop_figures(model, family, result.inner.theta)
    old = validate.loop_figures(model, family, theta_flown)
    slower = (
        old.stable
        and old.phase_margin >= KEEP_CURRENT_PHASE_MARGIN
        and new.crossover < KEEP_CURRENT_CROSSOVER * old.crossover
    )
    return {
        "crossover_inner": new.crossover,
        "phase_margin_inner": new.phase_margin,
        "crossover_inner_flown": old.crossover,
        "phase_margin_inner_flown": old.phase_margin,
        "slower": bool(slower),
    }


def _keep_current_reason(figures: dict, models: dict, inner_certificate) -> str:
    wn_i = models["inner"][1]
    reach = inner_certificate.band[1]
    return (
        f"the tuned rate loop crosses over at {figures['crossover_inner']:.3g} rad/s (phase margin "
        f"{figures['phase_margin_inner']:.0f}°), the gains in force at {figures['crossover_inner_flown']:.3g} rad/s "
        f"({figures['phase_margin_inner_flown']:.0f}°) on the data's model: the new gains would make the aircraft "
        f"slower, so keep the current ones. These data certified ω_n = {wn_i:.3g} rad/s and excite up to "
        f"{reach:.3g} rad/s; an experiment exciting up to {2 * figures['crossover_inner_flown']:.3g} rad/s (shorter "
        "steps or PRBS hold, more amplitude, a longer record) would allow gains at least as fast"
    )


def _px4_gains(result, plan: _Plan) -> tuple[dict[str, float], dict[str, str]]:
    """The tuned cascade as PX4 parameters {name: value}, and the loop each belongs to."""
    from tuning import px4

    inner_loop = f"{plan.axis}-{'velocity' if plan.position else 'rate'}"
    outer_loop = f"{plan.axis}-{'position' if plan.position else 'attitude'}"
    params = plan.params
    gains: dict[str, float] = {}
    inner_gains = {k: v for k, v in result.inner.gains.items() if k in ("kp", "ki", "kd", "kff")}
    if plan.position:
        # x and y: the thesis's tilt units (pitch for x, roll for y: tilt_from_acceleration's a_y = +g·φ)
        units = "pitch" if plan.axis in ("x", "y") else "acceleration"
        gains.update(
            px4.parameters(
                inner_loop,
                inner_gains,
                version=plan.version,
                units=units,
                hover_thrust=float(params.get("MPC_THR_HOVER", 0.5)),
            )
        )
    else:
        rate_k = float(params.get(f"MC_{plan.axis.upper()}RATE_K", 1.0))
        gains.update(px4.parameters(inner_loop, inner_gains, version=plan.version, rate_k=rate_k))
    gain_loops = dict.fromkeys(gains, inner_loop)
    outer_gains = px4.parameters(outer_loop, {"kp": result.outer.gains["kp"]}, version=plan.version)
    gains.update(outer_gains)
    gain_loops.update(dict.fromkeys(outer_gains, outer_loop))
    return gains, gain_loops


def _model_document(model) -> dict | None:
    """The certificates' plant model u → y_i as JSON: (num, den) of a transfer function, or (A, B, C, D)
    of a state-space one (a velocity loop's acceleration model followed by its integrator)."""
    import control

    if model is None:
        return None
    if isinstance(model, control.TransferFunction):
        return {
            "num": np.asarray(model.num[0][0], float).tolist(),
            "den": np.asarray(model.den[0][0], float).tolist(),
            "dt": float(model.dt),
            "structure": getattr(model, "structure", None),
        }
    return {"state_space": [np.asarray(m, float).tolist() for m in (model.A, model.B, model.C, model.D)]}


def _predicted_cost(result, models, Ts: float, plan: _Plan) -> float | None:
    """J_MR of the tuned inner loop on the certificates' model against M_i (mean |T − M|², uniform grid)."""
    import control

    from tuning import validate

    model = result.plant_model
    if not isinstance(model, control.TransferFunction):
        return None
    ref, wn = models["inner"]
    T = validate.closed_loop(model, result.inner.family, result.inner.theta)
    if not validate.is_stable(T):
        return None
    return float(validate.model_matching_cost(T, _model(ref, wn, Ts, plan.delay)))


def _finite(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _spec_dict(e: ExperimentSpec) -> dict:
    from dataclasses import asdict

    return asdict(e)


# --------------------------------------------------------------------------- store
def stored_run(engine, meta: dict, experiment: ExperimentSpec, detected: Detected | None) -> int | None:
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
        engine, meta["sha256"], experiment.loop, experiment.kind, window, spec_hash(_spec_dict(experiment)),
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
            method=run.method[:40],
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
