"""A log's experiments: which loop pairs it can tune and why not, their windows, and their datasets.

:func:`experiments_for` looks at every loop pair (:mod:`tuning.loops`) and says, for each, what
experiment the log holds or why none (a :class:`Survey`); :func:`survey` keeps that beside the
log's meta.json; :func:`datasets_for` extracts an experiment's dataset on its window.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ingest import lake as lake_io
from ingest.datasets import (
    Dataset,
    DatasetError,
    ExperimentKind,
    LakeLog,
    detect_windows,
    extract,
    find_kind,
    span,
)
from ingest.location import Folder
from ingest.meta import LogMeta, read_log_meta
from tuning.loops import ATTITUDE_PAIRS, POSITION_PAIRS, loop_pair

from .config import code_version
from .spec import ExperimentSpec, Spec

__all__ = ["MOCAP_SAMPLE_TIME", "Detected", "Survey", "datasets_for", "experiment_key", "experiments_for", "survey"]

MOCAP_SAMPLE_TIME = 0.01  # s: position experiments tuned on a paired mocap stream


Detected = tuple[tuple[float, float], tuple[str, ...]]  # (window, the reasons it was chosen)


@dataclass(frozen=True)
class Survey:
    """What was looked for in one log: the experiments to tune, and for every loop pair why or why not.

    ``notes`` say, per loop pair, what was found or why nothing was; ``causes`` sorts the loop
    pairs left untuned (:class:`ingest.datasets.DatasetError` causes: "logging", "no experiment",
    "channels", "data"); ``refused`` is set when the log is not one ddtune tunes at all (not a
    multirotor). Serialisable as JSON (:meth:`document`) for a flow's task result.
    """

    experiments: list[ExperimentSpec]
    notes: dict[str, str]  # loop pair → one sentence
    detected: dict[str, Detected] = field(default_factory=dict)
    causes: dict[str, str] = field(default_factory=dict)
    refused: str | None = None
    chosen: dict[str, str] = field(default_factory=dict)  # loop → why the log decided its kind
    autopilot: str = "px4"  # whose experiments the log was searched for: "px4" | "ardupilot"

    def document(self) -> dict:
        return {
            "experiments": [asdict(e) for e in self.experiments],
            "notes": list(self.notes.items()),  # pairs: the loop table's order survives sorted-key JSON
            "detected": self.detected,
            "causes": self.causes,
            "refused": self.refused,
            "chosen": self.chosen,
            "autopilot": self.autopilot,
        }

    @classmethod
    def from_document(cls, d: dict) -> Survey:
        from .spec import experiment_from_dict

        detected = {k: (tuple(v[0]), tuple(v[1])) for k, v in d.get("detected", {}).items()}
        return cls(
            [experiment_from_dict(e) for e in d.get("experiments", [])],
            {loop: note for loop, note in d.get("notes", [])},
            detected,
            dict(d.get("causes", {})),
            d.get("refused"),
            dict(d.get("chosen", {})),
            d.get("autopilot", "px4"),
        )

    def why_nothing(self) -> str:
        """One line for a log with no experiment: refused, an ordinary flight, or what the log lacks."""
        if self.autopilot == "ardupilot":
            from tuning.ardupilot import EXPERIMENTS_TO_FLY
        else:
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


def survey(lake: Folder, log_id: str, spec: Spec | None) -> Survey:
    """:func:`experiments_for`, kept beside the log in the lake for the same meta.json, spec and code.

    Finding the experiments reads every channel and replays PX4's rate law (seconds); a log tuned
    again unchanged should cost a lookup. The key covers meta.json's bytes (a reconfigured or
    re-read log is surveyed again), the spec's experiments and ddtune's version.
    """
    from store.writes import canonical_digest

    meta_file = lake_io.meta_path(lake, log_id)
    if not meta_file.is_file():
        return experiments_for(lake, log_id, spec)
    experiments = [asdict(e) for e in spec.experiments] if spec is not None else None
    key = canonical_digest([meta_file.read_text(encoding="utf-8"), experiments, code_version()])[:24]
    cached = lake_io.derived_path(lake, log_id, f"survey-{key}.json")
    if cached.is_file():
        try:
            return Survey.from_document(json.loads(cached.read_text(encoding="utf-8")))
        except (ValueError, KeyError, TypeError):
            pass  # a damaged cache is recomputed
    found = experiments_for(lake, log_id, spec)
    lake_io.write_json_atomic(cached, found.document())
    return found


def experiments_for(lake: Folder, log_id: str, spec: Spec | None) -> Survey:
    """The experiments to tune in a log, why each loop pair was taken or left, and the windows found.

    With a spec that lists experiments, those (a missing kind is found from the log). Without:
    every loop pair the log carries whose experiment is detected — the kind from the log: no rate
    setpoint (absent, or NaN: loops off) → open-loop; the autotuner's rate_sp exciting →
    closed-loop-reference; else closed-loop-input when the reconstructed ū is rich. The windows
    found on the way (loop → (window, reasons)) go to :func:`datasets_for`, which need not
    detect them again. A log whose ``MAV_TYPE`` (or airframe) is not a multirotor is refused.
    """
    from tuning.px4_vehicle import not_tuned, vehicle_type

    log = LakeLog(lake, log_id)
    meta = read_log_meta(lake, log_id)
    if meta is not None and meta.format == "dataflash":
        return _systemid_survey(meta, spec)
    refused = not_tuned(vehicle_type(meta.parameters if meta else {}))
    if refused is not None:
        return Survey([], {}, refused=refused)
    notes: dict[str, str] = {}
    causes: dict[str, str] = {}
    if spec is not None and spec.experiments:
        out = []
        for e in spec.experiments:
            kind = e.kind or _kind_of(log, meta, e.loop, notes, causes)
            if kind is not None:
                out.append(replace(e, kind=kind))
        return Survey(out, notes, {}, causes)
    out, detected, chosen = [], {}, {}
    for loop in ATTITUDE_PAIRS + POSITION_PAIRS:
        kind = _kind_of(log, meta, loop, notes, causes)
        if kind is None:
            continue
        try:
            detected[loop] = _window(log, loop, kind, ExperimentSpec(loop, kind))
        except DatasetError as exc:
            notes[loop] = f"no {kind} experiment ({str(exc).removeprefix(f'{loop}: ')})"
            causes[loop] = exc.cause
            continue
        out.append(ExperimentSpec(loop, kind))
        notes[loop] = f"{kind} experiment found ({ExperimentKind(kind).evidence})"
        chosen[loop] = f"{loop}: {notes[loop]}"
    return Survey(out, notes, detected, causes, chosen=chosen)


MIN_SYSTEMID_SECONDS = 10.0  # a sweep stopped sooner has not reached the frequencies tuning needs


def _systemid_survey(meta: LogMeta, spec: Spec | None) -> Survey:
    """An ArduPilot log's experiments: its SYSTEMID runs (``SIDS``), each on the axis and kind ``SID_AXIS`` says.

    The window is the chirp's: from the mode's start plus SYSTEM_ID_DELAY for ``SID_T_REC`` seconds,
    cut where the mode ended; a loop pair with several runs takes the longest. A log of another
    vehicle than ArduCopter is refused.
    """
    from tuning.ardupilot import SID_AXES, SYSTEM_ID_DELAY

    vehicle = str(meta.details.get("firmware") or "").split(" ")[0]
    if vehicle and vehicle != "ArduCopter":
        return Survey([], {}, refused=f"{vehicle} logs are not tuned: ddtune tunes multirotors (ArduCopter)",
                      autopilot="ardupilot")  # fmt: skip
    found: dict[str, list[tuple[tuple[float, float], tuple[str, ...], str]]] = {}
    notes: dict[str, str] = {}
    causes: dict[str, str] = {}
    for run in meta.details.get("systemid", []):
        sid = SID_AXES.get(int(run["axis"]))
        if sid is None or sid.tuned_kind is None:
            what = f"{sid.where} on {sid.axis}" if sid else "not an axis ddtune knows"
            note = f"SYSTEMID with SID_AXIS {run['axis']} ({what}) is not tuned: fly SID_AXIS 7–12"
            notes.setdefault("yaw-attitude" if sid and sid.axis == "yaw" else "pitch-attitude", note)
            continue
        loop = f"{sid.axis}-attitude"
        t0 = (run["start_us"] - meta.start_timestamp_us) / 1e6 + SYSTEM_ID_DELAY
        t1 = min(t0 + run["t_record"], (run["end_us"] - meta.start_timestamp_us) / 1e6)
        if t1 - t0 < MIN_SYSTEMID_SECONDS:
            notes[loop] = (
                f"SYSTEMID on SID_AXIS {run['axis']} stopped {max(t1 - t0, 0.0):.1f} s into its sweep (the mode was "
                f"left, or it stopped on a lean limit): at least {MIN_SYSTEMID_SECONDS:g} s are needed"
            )
            causes[loop] = "no experiment"
            continue
        reasons = (
            f"SYSTEMID SID_AXIS {run['axis']}: a chirp at the {sid.where}, {run['magnitude']:g} {sid.units}, "
            f"{run['f_start']:g}–{run['f_stop']:g} Hz",
            f"the chirp's {t0:.2f}–{t1:.2f} s (the mode's start + {SYSTEM_ID_DELAY:g} s, SID_T_REC "
            f"{run['t_record']:g} s)",
        )
        found.setdefault(loop, []).append(((t0, t1), reasons, sid.tuned_kind))
    wanted = [e.loop for e in spec.experiments] if spec is not None and spec.experiments else list(ATTITUDE_PAIRS)
    for loop in wanted:
        if loop not in found:
            notes.setdefault(loop, "no SYSTEMID flight on this axis")
            causes.setdefault(loop, "no experiment")
    # every SYSTEMID run is an experiment of its own, its window the chirp's (several on one axis: one run each)
    segments = [(ExperimentSpec(loop, kind, window=window), reasons) for loop, runs in found.items()
                for window, reasons, kind in runs]  # fmt: skip
    if spec is not None and spec.experiments:
        out = []
        for e in spec.experiments:
            mine = [x for x, _ in segments if x.loop == e.loop]
            if e.window is not None or not mine:
                if e.kind or mine:
                    out.append(replace(e, kind=e.kind or mine[0].kind))
                continue
            out += [replace(e, kind=e.kind or x.kind, window=x.window) for x in mine]
    else:
        out = [e for e, _ in segments]
    detected: dict[str, Detected] = {}
    chosen: dict[str, str] = {}
    for e, reasons in segments:
        several = len(found[e.loop]) > 1
        notes[e.loop] = (
            f"{len(found[e.loop])} SYSTEMID runs on this axis, each an experiment of its own"
            if several
            else f"{e.kind} experiment found ({reasons[0]})"
        )
        detected[experiment_key(e.loop, e.window)] = (e.window, reasons)
        chosen[experiment_key(e.loop, e.window)] = f"{e.loop}: {e.kind} experiment found ({reasons[0]})"
    return Survey(out, notes, detected, causes, chosen=chosen, autopilot="ardupilot")


def experiment_key(loop: str, window: tuple[float, float] | list[float] | None = None) -> str:
    """The key of an experiment in a survey's ``detected`` and ``chosen``: its loop pair, and its window if it has one.

    >>> experiment_key("roll-attitude"), experiment_key("roll-attitude", (12.5, 42.5))
    ('roll-attitude', 'roll-attitude@12.500-42.500')
    """
    return loop if window is None else f"{loop}@{float(window[0]):.3f}-{float(window[1]):.3f}"


def _kind_of(
    log: LakeLog, meta: LogMeta | None, loop: str, notes: dict[str, str], causes: dict[str, str]
) -> str | None:
    found = find_kind(log, loop, set(meta.groups) if meta else set())
    if found.kind is None:
        notes[loop], causes[loop] = found.note, found.cause
        return None
    return found.kind.value


def _window(log: LakeLog, loop: str, kind: str, e: ExperimentSpec) -> tuple[tuple[float, float], tuple[str, ...]]:
    """The experiment's window: the spec's, or detected on its excitation (ū for closed-loop-input)."""
    if e.window is not None:
        return e.window, ()
    excitation = None
    if kind == "closed-loop-input":
        whole = extract(log, loop, kind, window=span(log, loop, kind), sample_time=e.sample_time)
        excitation = (whole.t, _input_excitation(whole))
    # a position experiment's PRBS holds each level ~0.5 s, so a 2 s piece can hold one level throughout
    segment = 3.0 if loop in POSITION_PAIRS else 2.0
    found = detect_windows(log, loop, kind, excitation=excitation, segment=segment)
    best = max(found, key=lambda w: w.end - w.start)
    return (best.start, best.end), best.reasons


def _input_excitation(data: Dataset) -> np.ndarray:
    """ū of an input-excited flight (:func:`tuning.px4_cascade.input_excitation`); a signal the log lacks
    is refused with what to log, or with what to fly where the firmware does not log it."""
    from tuning.px4_cascade import MissingSignalsError, input_excitation

    try:
        return input_excitation(data.signals, loop_pair(data.loop).axis, data.gains_in_force, data.sample_time)
    except MissingSignalsError as exc:
        coarse = any(w.endswith(f"({r} left out)") for r in exc.signals for w in data.warnings)
        remedy = (
            "log with SDLOG_PROFILE HIGH_RATE (bit 16)"
            if coarse
            else "the log has no topic with it (vehicle_angular_acceleration on PX4 v1.11–v1.13, "
            "vehicle_angular_velocity.xyz_derivative from v1.14; older firmware logs none): on such firmware fly "
            "PX4's autotuner or an open-loop test bed instead"
        )
        raise DatasetError(f"{data.loop}: {exc}: {remedy}", cause="logging") from None


def datasets_for(lake: Folder, log_id: str, experiment: ExperimentSpec, detected: Detected | None = None) -> Dataset:
    """The experiment's dataset: window from the spec, ``detected`` by :func:`experiments_for`, or detected
    here (on ū for input-excited flights)."""
    log = LakeLog(lake, log_id)
    if experiment.source == "mocap" and experiment.sample_time is None:
        # a 100–250 Hz camera system cannot feed a 250 Hz grid; the position loops are slow enough for 100 Hz
        experiment = replace(experiment, sample_time=MOCAP_SAMPLE_TIME)
    if detected is not None and (experiment.window is None or tuple(experiment.window) == tuple(detected[0])):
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
