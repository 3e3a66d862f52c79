"""From a log in the lake to a tuning dataset: one experiment's channels on one uniform grid."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NamedTuple

import numpy as np

from . import lake
from .meta import LogMeta, read_log_meta
from .ulog import IngestError

__all__ = [
    "CHANNELS",
    "Dataset",
    "DatasetError",
    "DetectedWindow",
    "ExperimentKind",
    "KindFinding",
    "LakeLog",
    "autotune_windows",
    "detect_windows",
    "extract",
    "find_kind",
    "parameters_in_force",
    "span",
]


class DatasetError(ValueError):
    """A window that cannot make a dataset; the message says what the log lacks and what to do.

    ``cause`` sorts the refusals a per-log summary groups: ``"logging"`` (a channel logged too
    coarsely, or not by this firmware), ``"no experiment"`` (nothing in the log excites the
    loop: an ordinary flight), ``"channels"`` (a channel the loop needs is absent), ``"data"``.
    """

    def __init__(self, message: str, cause: str = "data") -> None:
        super().__init__(message)
        self.cause = cause


class ExperimentKind(StrEnum):
    """How an experiment excited a loop pair, which decides the instrument it is tuned with."""

    OPEN_LOOP = "open-loop"  # the loops were off: the torque setpoint was the input
    CLOSED_LOOP_INPUT = "closed-loop-input"  # loops closed, the excitation added at the plant input
    CLOSED_LOOP_REFERENCE = "closed-loop-reference"  # loops closed, the excitation on the rate setpoint

    @property
    def evidence(self) -> str:
        """What in a log shows this kind (the sentence a survey prints)."""
        return _KIND_EVIDENCE[self]


_KIND_EVIDENCE = {
    ExperimentKind.OPEN_LOOP: "no rate setpoint in the log (absent, or NaN: the loops were off)",
    ExperimentKind.CLOSED_LOOP_REFERENCE: "PX4's autotuner logged an excitation on the rate setpoint",
    ExperimentKind.CLOSED_LOOP_INPUT: "the loops were closed and ū = τ − C_d(r, ω, ω̇) is rich",
}


class KindFinding(NamedTuple):
    """The kind of experiment a log holds for a loop pair, or None with why not (``note``, ``cause``)."""

    kind: ExperimentKind | None
    note: str = ""
    cause: str | None = None  # a DatasetError cause when kind is None


@dataclass(frozen=True)
class LakeLog:
    """A log in the lake, by its lake folder and log id."""

    lake: str | os.PathLike
    log_id: str


# loop pair → role → (group, column, "measurement" (interpolated) or "command" (held))
CHANNELS: dict[str, dict[str, tuple[str, str, str]]] = {
    f"{axis}-attitude": {
        "u": ("torque_setpoint", f"tau_{tau}", "command"),
        "y_inner": ("angular_velocity", rate, "measurement"),
        "y_outer": ("attitude", axis, "measurement"),
        "r_inner": ("rates_setpoint", f"{rate}_sp", "command"),
        "r_outer": ("attitude_setpoint", f"{axis}_sp", "command"),
        "y_inner_dot": ("angular_velocity", f"{rate}_dot", "measurement"),
        "excitation": ("autotune_status", f"rate_sp_{tau}", "command"),
        "input_excitation": ("system_id", f"tau_{tau}", "command"),
        "attitude_excitation": ("system_id", f"{axis}_sp", "command"),
    }
    for axis, rate, tau in (("roll", "p", "x"), ("pitch", "q", "y"), ("yaw", "r", "z"))
}
# where a log has a role's channel under an older topic (v1.11–v1.13 angular acceleration)
_ALTERNATIVES = {
    **{("angular_velocity", f"{rate}_dot"): ("angular_acceleration", f"{rate}_dot") for rate in ("p", "q", "r")},
    # ArduPilot's SYSTEMID chirp on the rate target (SID_AXIS 7–9) is the rate-setpoint excitation
    **{("autotune_status", f"rate_sp_{tau}"): ("system_id", f"rate_sp_{tau}") for tau in ("x", "y", "z")},
}
CHANNELS.update(
    {
        f"{axis}-position": {
            "u": (group, column, "command"),
            "y_inner": ("local_position", f"v{axis}", "measurement"),
            "y_outer": ("local_position", axis, "measurement"),
            "r_inner": ("local_position_setpoint", f"v{axis}_sp", "command"),
            "r_outer": ("local_position_setpoint", f"{axis}_sp", "command"),
            "y_inner_dot": ("local_position", f"a{axis}", "measurement"),
        }
        for axis, group, column in (
            ("x", "attitude_setpoint", "pitch_sp"),
            ("y", "attitude_setpoint", "roll_sp"),
            ("z", "thrust_setpoint", "thrust_z"),
        )
    }
)
# what each experiment kind needs beyond u, y_inner, y_outer
_KIND_NEEDS = {"open-loop": (), "closed-loop-input": (), "closed-loop-reference": ("r_inner",)}
# the logging profile bits that log each group at full rate (REFERENCES.md section 2)
_PROFILE_HINT = {
    "angular_velocity": "SYSTEM_IDENTIFICATION (bit 8) or HIGH_RATE (bit 16)",
    "torque_setpoint": "SYSTEM_IDENTIFICATION (bit 8) or HIGH_RATE (bit 16)",
    "rates_setpoint": "HIGH_RATE (bit 16)",
    "attitude": "HIGH_RATE (bit 16)",
    "attitude_setpoint": "HIGH_RATE (bit 16)",
}


@dataclass(frozen=True)
class Dataset:
    """One tuning experiment: channels resampled onto ``t`` (uniform, ``sample_time`` apart).

    ``signals`` has ``u``, ``y_inner``, ``y_outer`` and, where logged finely enough, ``r_inner``,
    ``r_outer``, ``y_inner_dot`` and (closed-loop-reference) ``excitation``: the
    rate-setpoint excitation PX4's autotuner logged (``autotune_status``) or ArduPilot's SYSTEMID
    chirp on the rate target (``system_id``), or ``attitude_excitation``, its chirp on the
    attitude target; (closed-loop-input) ``input_excitation``: an injection at the plant input
    the log carries (SYSTEMID's mixer chirp).
    """

    log_id: str
    loop: str
    kind: str
    window: tuple[float, float]
    sample_time: float
    t: np.ndarray
    signals: dict[str, np.ndarray]
    gains_in_force: dict[str, float] = field(default_factory=dict)  # every parameter in force at the window's end
    gaps: tuple[tuple[str, float, float], ...] = ()
    warnings: tuple[str, ...] = ()
    detection: tuple[str, ...] = ()  # how the window was found, when it was not given


def extract(
    log: LakeLog,
    loop: str,
    kind: str,
    *,
    window: tuple[float, float] | None = None,
    sample_time: float | None = None,
    gap_limit: float | None = None,
    source: str = "px4",
    mocap: str | None = None,
    excitation: tuple[np.ndarray, np.ndarray] | None = None,
) -> Dataset:
    """The dataset of one experiment in a log: its window resampled onto one grid, never upsampled.

    Measurements (rates, angles, velocities, positions) are interpolated linearly; commands and
    setpoints are held (zero-order hold, the value in force at each grid time). A channel logged
    more coarsely than the grid (median interval > 1.5 × ``sample_time``) refuses the window
    with the ``SDLOG_PROFILE`` bits that would log it at full rate. Gaps (intervals > 3 ×
    ``sample_time``) and the logger's dropouts inside the window are reported; one longer than
    ``gap_limit`` (default 10 × ``sample_time``) refuses the window. The gains in force are the
    log's initial parameters plus every change before the window ends (C_d for closed-loop
    tuning). ``window`` is in seconds of the log's ``t``; without it the longest window
    :func:`detect_windows` finds is used, and ``detection`` says why. ``sample_time`` defaults to
    the median interval of the loop's command channel.

    ``source="mocap"`` (position loops) takes the position from the motion-capture stream paired
    with this log (:func:`ingest.pairing.pair_mocap`; ``mocap`` names it when there are several)
    and the velocity from its central differences, instead of PX4's estimate.

    Datasets also carry ``y_inner_dot`` where the log has it: the derivative PX4's D term acts on
    (``vehicle_angular_velocity.xyz_derivative`` from v1.14, ``vehicle_angular_acceleration`` on
    v1.11–v1.13; the estimated acceleration for position loops), which
    :func:`tuning.px4.reconstruct_excitation` and a velocity loop's certificate need.
    ``excitation`` = (t, values) is handed to :func:`detect_windows` when the window is found
    automatically.
    """
    if loop not in CHANNELS:
        raise DatasetError(f"unknown loop {loop!r}; expected one of {', '.join(CHANNELS)}")
    if kind not in _KIND_NEEDS:
        raise DatasetError(f"unknown experiment kind {kind!r}; expected one of {', '.join(_KIND_NEEDS)}")
    detection: tuple[str, ...] = ()
    if window is None:
        found = detect_windows(log, loop, kind, excitation=excitation)
        best = max(found, key=lambda w: w.end - w.start)
        window = (best.start, best.end)
        detection = (*best.reasons, f"chose the longest of {len(found)} window(s): {best.start:.2f}–{best.end:.2f} s")
    t0, t1 = (float(w) for w in window)
    if not t1 > t0:
        raise DatasetError(f"window {window!r}: the end must come after the start")
    if source not in ("px4", "mocap"):
        raise DatasetError(f"unknown source {source!r}; expected 'px4' (the log's estimate) or 'mocap'")
    if source == "mocap" and not loop.endswith("-position"):
        raise DatasetError(f"source 'mocap' is for position loops; {loop} takes its signals from the flight log")
    meta = read_log_meta(log.lake, log.log_id)
    if meta is None:
        raise DatasetError(f"log {log.log_id} is not in the lake at {log.lake}: ingest it first")
    roles = ["u", "y_inner", "y_outer", *_KIND_NEEDS[kind]]
    optional = [r for r in ("r_inner", "r_outer") if r not in roles]
    optional.append("y_inner_dot")
    if kind == "closed-loop-reference" and "excitation" in CHANNELS[loop]:
        optional += ["excitation", "attitude_excitation"]
    if kind == "closed-loop-input" and "input_excitation" in CHANNELS[loop]:
        optional.append("input_excitation")  # an injection the log carries (ArduPilot's SYSTEMID mixer chirp)
    frames = {}
    channels = dict(CHANNELS[loop])
    if source == "mocap":
        frames.update(_mocap_frames(log, loop, mocap))
        axis = loop.split("-")[0]
        channels["y_inner"] = ("mocap_pose", f"v{axis}", "measurement")
        channels["y_outer"] = ("mocap_pose", axis, "measurement")
    for role in roles + optional:
        group, column, _ = channels[role]
        if role in frames:
            continue
        values = _column(log, group, column)
        if values is None and (group, column) in _ALTERNATIVES:
            group, column = _ALTERNATIVES[(group, column)]
            channels[role] = (group, column, channels[role][2])
            values = _column(log, group, column)
        if values is None:
            if role in roles:
                raise DatasetError(
                    f"log {log.log_id} has no {group}.{column} for the {role} of {loop} ({kind})", cause="channels"
                )
            continue
        frames[role] = values
    if sample_time is None:
        sample_time = float(np.median(np.diff(frames["u"].t)))
    Ts = float(sample_time)
    limit = 10 * Ts if gap_limit is None else float(gap_limit)
    grid = t0 + Ts * np.arange(int(np.floor((t1 - t0) / Ts + 1e-9)) + 1)
    signals, gaps, warnings = {}, [], []
    for role, (t, v) in frames.items():
        group, column, nature = channels[role]
        inside = (t >= t0) & (t <= t1)
        back = np.flatnonzero((np.diff(t) < 0) & (inside[:-1] | inside[1:]))
        # a held setpoint stays in force past its last publication: one published a tick before the
        # window's end covers it (PX4 stamps the rate setpoint a tick before the sample that uses it)
        end = t1 - 1.5 * Ts if nature == "command" else t1
        if inside.sum() < 2 or t.min() > t0 or t.max() < end or back.size:
            # a long log's times can go backwards (a clock reset, an appended segment): name it, never
            # print a "logged 5488–5232 s" span
            span = f"logged {t.min():.3f}–{t.max():.3f} s"
            message = f"{group}.{column} does not cover the window {t0:g}–{t1:g} s ({span})"
            if back.size:
                message = (
                    f"{group}.{column}'s times go backwards {back.size} times (first at {t[back[0]]:.3f} → "
                    f"{t[back[0] + 1]:.3f} s): a clock reset or appended data; give a window inside one stretch"
                )
            if role in roles:
                raise DatasetError(message)
            warnings.append(message + f": {role} left out")
            continue
        dt = np.diff(t[inside])
        median = float(np.median(dt))
        if median > 1.5 * Ts and nature == "command" and _logged_as_published(meta, group):
            # a setpoint published more slowly than the grid is held by the loop it feeds between
            # publications: where every publication is logged, holding it is what the loop saw
            warnings.append(
                f"{group}.{column} is published every {1e3 * median:.1f} ms and logged at every publication "
                f"(SDLOG_PROFILE HIGH_RATE): held between publications, as the loop it feeds holds it"
            )
        elif median > 1.5 * Ts:
            message = (
                f"{group}.{column}{_source(meta, group)} is logged every {1e3 * median:.1f} ms, coarser than the "
                f"{1e3 * Ts:.1f} ms grid: it cannot be upsampled; {_coarse_remedy(meta, group, median)}"
            )
            if role in roles:
                raise DatasetError(message, cause="logging")
            warnings.append(message + f" ({role} left out)")
            continue
        for k in np.flatnonzero(dt > 3 * Ts):
            start = float(t[inside][k])
            gaps.append((f"{group}.{column}", start, start + float(dt[k])))
        if nature == "measurement":
            signals[role] = np.interp(grid, t, v)
        elif role == "r_inner" and meta.format == "ulog":
            # PX4's rate controller runs on each gyro sample, before the estimator and the attitude
            # controller of that tick publish the next rate setpoint: a setpoint stamped at a sample's
            # time (a lockstep simulator's clock ticks all topics alike) is first used at the next one
            signals[role] = v[np.clip(np.searchsorted(t, grid - 0.5e-6, side="left") - 1, 0, len(v) - 1)]
        else:
            # held: the last value logged at or before each grid time; clocks tick in µs, so a value
            # stamped within half a µs of a grid time is in force there (float rounding of t)
            signals[role] = v[np.clip(np.searchsorted(t, grid + 0.5e-6, side="right") - 1, 0, len(v) - 1)]
    start_us = meta.start_timestamp_us
    for d in meta.dropouts:
        ts = (d["timestamp_us"] - start_us) / 1e6
        if t0 <= ts <= t1:
            gaps.append(("logger dropout", ts, ts + d["duration_ms"] / 1e3))
    worst = max((b - a for _, a, b in gaps), default=0.0)
    if worst > limit:
        where = next(g for g in gaps if g[2] - g[1] == worst)
        raise DatasetError(
            f"a {1e3 * worst:.0f} ms gap in {where[0]} at {where[1]:.3f} s exceeds the "
            f"{1e3 * limit:.0f} ms limit: choose a window around it or raise gap_limit"
        )
    return Dataset(
        log.log_id,
        loop,
        kind,
        (t0, t1),
        Ts,
        grid,
        signals,
        parameters_in_force(meta, t1),
        tuple(gaps),
        tuple(warnings),
        detection,
    )


# setpoint groups PX4's logger writes at every publication when SDLOG_PROFILE has HIGH_RATE (bit 16)
_HIGH_RATE_SETPOINTS = ("attitude_setpoint", "rates_setpoint", "torque_setpoint", "thrust_setpoint")


def _logged_as_published(meta: LogMeta, group: str) -> bool:
    """Whether the log holds every publication of a setpoint group (PX4's HIGH_RATE logging profile)."""
    profile = meta.parameters.get("SDLOG_PROFILE")
    return (
        meta.format == "ulog"
        and group in _HIGH_RATE_SETPOINTS
        and isinstance(profile, int | float)
        and bool(int(profile) & 16)
    )


def _source(meta: LogMeta, group: str) -> str:
    """" (from ATT)": the message or topic a group was read from, where the log's meta.json names it."""
    source = meta.groups.get(group)
    return f" (from {source})" if source and source != group else ""


def _coarse_remedy(meta: LogMeta, group: str, median: float) -> str:
    """What logs a group at the loop rate, on the log's autopilot."""
    if group == "mocap_pose":
        return f"give a sample_time of at least {1e3 * median:.1f} ms (a mocap stream is as fine as its cameras)"
    if group == "autotune_status":
        return (
            "PX4 logs its autotuner's status at about 10 Hz whatever the profile: the excitation is recovered as "
            "r − K_P·(θ_sp − θ) from the rate and attitude setpoints instead"
        )
    if meta.format == "dataflash":
        if meta.groups.get(group) == "ATT":
            return (
                "ArduCopter 4.5 and later log the loop-rate attitude as ANG and ATT at 10 Hz; set LOG_BITMASK's "
                "ATTITUDE_FAST bit (1) so that ANG is logged (older firmware: ATT follows ATTITUDE_FAST)"
            )
        return "log at the loop rate: LOG_BITMASK with ATTITUDE_FAST (bit value 1) and PID (4096)"
    return f"log with SDLOG_PROFILE {_PROFILE_HINT.get(group, 'HIGH_RATE')}"


def span(log: LakeLog, loop: str, kind: str, also: tuple[str, ...] = ()) -> tuple[float, float]:
    """(first, last) seconds that every channel of ``kind``'s dataset covers: the widest window to extract.

    Closed-loop kinds include the rate setpoint and the logged derivative (what reconstructing
    the excitation needs) when the log has them, and ``also`` the further roles named (a field
    check's attitude setpoint, ``r_outer``), where the log has them.
    """
    if loop not in CHANNELS or kind not in _KIND_NEEDS:
        raise DatasetError(f"unknown loop {loop!r} or kind {kind!r}")
    roles = ["u", "y_inner", "y_outer", *_KIND_NEEDS[kind]]
    if kind != "open-loop":
        roles += ["r_inner", "y_inner_dot"]
    roles += list(also)
    first, last = -np.inf, np.inf
    for role in dict.fromkeys(roles):
        group, column, _ = CHANNELS[loop][role]
        frame = _column(log, group, column)
        if frame is None and (group, column) in _ALTERNATIVES:
            frame = _column(log, *_ALTERNATIVES[(group, column)])
        if frame is None:
            if role in ("u", "y_inner", "y_outer", *_KIND_NEEDS[kind]):
                raise DatasetError(f"log {log.log_id} has no {group}.{column} for the {role} of {loop} ({kind})")
            continue
        first, last = max(first, float(frame.t.min())), min(last, float(frame.t.max()))
    if not last > first:
        raise DatasetError(f"log {log.log_id}: the channels of {loop} ({kind}) never overlap in time")
    return first, last


@dataclass(frozen=True)
class DetectedWindow:
    """A stretch of a log where the aircraft was airborne and the excitation channel was rich."""

    start: float
    end: float
    reasons: tuple[str, ...]


def detect_windows(
    log: LakeLog,
    loop: str,
    kind: str,
    *,
    excitation: tuple[np.ndarray, np.ndarray] | None = None,
    floor: float = 1e-3,
    segment: float = 2.0,
    min_duration: float = 5.0,
    relative_level: float = 0.25,
    min_bins: int = 5,
    settle: float = 0.5,
) -> list[DetectedWindow]:
    """Windows where an experiment ran: airborne, and the excitation rich enough.

    The signal judged is the experiment's *excitation* where the log has it on its own: the
    torque (the loop's ``u``) for ``open-loop`` data; PX4's autotuner's ``rate_sp`` for
    ``closed-loop-reference`` data (canonical group ``autotune_status``), else the rate
    setpoint; or ``excitation`` = (t, values) computed by the caller — for ``closed-loop-input``
    data the reconstructed ū = τ − C_d(…) (:func:`tuning.px4.reconstruct_excitation` on a dataset
    of the whole log), which is ≈ 0 in an unexcited hover however busy the torque is. Without
    it, closed-loop-input data are judged on the torque, relatively only (below).

    The signal is cut into ``segment``-second pieces. A piece is *rich* when it excites several
    frequencies — at least ``min_bins`` bins of its periodogram (resolution 1/``segment`` Hz, DC
    excluded) lie within 40 dB of the peak, i.e. it is persistently exciting of order
    ≥ 2·``min_bins`` (PRBS and step trains pass, a constant offset or a slow sinusoid does not)
    — and loud enough:

    * an excitation signal must have an RMS of at least ``floor`` (in its own units: normalised
      torque, rad/s, rad) — an absolute test, so a log that is experiment from end to end is one
      window, and a hover-only log has none;
    * where some pieces stand out (the 90th percentile of the pieces' RMS above 3 × the
      quietest), the RMS must also reach ``relative_level`` × that percentile; a signal that is
      not an excitation on its own (the closed-loop torque, a rate setpoint that carries the
      attitude loop's response) is judged by this relative test alone, and a log where nothing
      stands out then has no window.

    Airborne means ``vehicle_land_detected.landed`` is false where the log has it, else the
    thrust setpoint is above 10 %. Consecutive rich pieces inside airborne time make a window
    (one quiet piece between two rich ones is bridged: a PRBS may hold one level for a whole
    piece); a window that reaches the log's first or last sample loses ``settle`` seconds there
    (the logger's and the filters' start-up); windows shorter than ``min_duration`` are dropped.
    Edges are as precise as a piece; give the window explicitly to cut finer.

    Raises DatasetError when no window qualifies, with what was measured.
    """
    from scipy import signal as sp_signal

    if loop not in CHANNELS or kind not in _KIND_NEEDS:
        raise DatasetError(f"unknown loop {loop!r} or kind {kind!r}")
    if kind == "closed-loop-reference" and excitation is None:
        found = autotune_windows(log, loop)
        if found:
            return found
    name, t, v, absolute = _excitation_signal(log, loop, kind, excitation)
    airborne, how = _airborne(log, t)
    dt = float(np.median(np.diff(t)))
    per = max(8, round(segment / dt))
    starts = np.arange(0, len(t) - per + 1, per)
    if not starts.size:
        raise DatasetError(f"log {log.log_id}: {name} spans less than one {segment:g} s piece; give the window")
    rms = np.array([np.std(v[k : k + per]) for k in starts])
    bins = np.zeros(len(starts), int)
    for i, k in enumerate(starts):
        _, psd = sp_signal.periodogram(v[k : k + per], window="hann", detrend="constant")
        bins[i] = int(np.sum(psd[1:] > 1e-4 * psd.max())) if psd.max() > 0 else 0
    loud, quiet = float(np.percentile(rms, 90)), float(rms.min())
    contrast = loud > 3 * quiet
    rich = bins >= min_bins
    if absolute:
        rich &= rms >= floor
    if contrast:
        rich &= rms >= relative_level * loud
    elif not absolute:
        rich[:] = False  # nothing stands out and the signal is no excitation on its own: no verdict
    flying = np.array([airborne[k : k + per].all() for k in starts])
    # one quiet piece between rich ones is part of the experiment (a PRBS can hold a level for a piece)
    bridge = np.zeros_like(rich)
    bridge[1:-1] = rich[:-2] & rich[2:]
    rich = (rich | bridge) & flying
    level = f"RMS ≥ {floor:g}" if absolute else "RMS"
    if contrast:
        level += f"{' and' if absolute else ''} ≥ {relative_level:g} × {loud:.3g} (quietest {quiet:.3g})"
    elif absolute:
        level += " (no piece stands out: judged on the absolute level alone)"
    windows, k = [], 0
    while k < len(starts):
        if not rich[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(starts) and rich[j + 1]:
            j += 1
        a, b = float(t[starts[k]]), float(t[min(starts[j] + per, len(t) - 1)])
        edges = []
        if k == 0:
            a, edges = a + settle, [*edges, "start"]
        if j == len(starts) - 1:
            b, edges = float(t[-1]) - settle, [*edges, "end"]
        if b - a >= min_duration:
            reasons = [
                f"airborne ({how})",
                f"{name} rich {a:.2f}–{b:.2f} s: {level}, ≥ {min_bins} periodogram bins within 40 dB of the peak, "
                f"in {segment:g} s pieces",
            ]
            if edges:
                reasons.append(f"the experiment reaches the log's {' and '.join(edges)}: {settle:g} s left out there")
            windows.append(DetectedWindow(a, b, tuple(reasons)))
        k = j + 1
    if not windows:
        hint = (
            "; pass the reconstructed excitation ū (tuning.px4.reconstruct_excitation) to judge it absolutely"
            if not absolute and not contrast
            else ""
        )
        measured = f"loudest pieces RMS {loud:.3g}, quietest {quiet:.3g}" + (f", floor {floor:g}" if absolute else "")
        raise DatasetError(
            f"no {kind} experiment found in log {log.log_id}: no {min_duration:g} s stretch of {name} while "
            f"airborne ({how}) is rich ({measured}){hint}",
            cause="no experiment",
        )
    return windows


AUTOTUNE_MIN_SECONDS = 3.0  # PX4's autotuner excites roll and pitch ≈ 5 s each, yaw ≈ 15 s


def autotune_windows(log: LakeLog, loop: str) -> list[DetectedWindow]:
    """The spans in which PX4's autotuner excited ``loop``'s axis, from its status topic's ``state``.

    ``autotune_attitude_control_status`` is logged at about 10 Hz, too coarse to carry the
    excitation itself, but each of its states holds for seconds: a span of one state in which the
    status's ``rate_sp`` on this axis is not zero is the axis's experiment (PX4's mc_att_control adds
    ``rate_sp`` to the rate setpoint while the state is ROLL, PITCH, YAW or TEST). The axis is read
    from ``rate_sp`` rather than from the state's number, which differs between PX4 versions. The
    span runs from the state's first status sample to the next state's. Empty when the log has no
    such status, or the autotuner never excited this axis for ``AUTOTUNE_MIN_SECONDS``.
    """
    if not loop.endswith("-attitude"):
        return []
    letter = {"roll": "x", "pitch": "y", "yaw": "z"}[loop.split("-")[0]]
    state = lake.read_column(log.lake, "autotune_status", log.log_id, "state")
    excited = lake.read_column(log.lake, "autotune_status", log.log_id, f"rate_sp_{letter}")
    if state is None or excited is None or state[0].size < 2 or state[0].size != excited[0].size:
        return []
    order = np.argsort(state[0], kind="stable")
    t, number, rate_sp = state[0][order], state[1][order], excited[1][order]
    edges = np.flatnonzero(np.diff(number) != 0) + 1
    out = []
    for a, b in zip(np.r_[0, edges], np.r_[edges, t.size], strict=True):
        if not np.any(rate_sp[a:b] != 0):
            continue
        start, end = float(t[a]), float(t[b]) if b < t.size else float(t[-1])
        airborne, how = _airborne(log, np.linspace(start, end, 50))
        if end - start < AUTOTUNE_MIN_SECONDS or not airborne.all():
            continue
        reasons = (
            f"airborne ({how})",
            f"PX4's autotuner excited the {loop.split('-')[0]} axis {start:.2f}–{end:.2f} s "
            f"(autotune_attitude_control_status.state {int(number[a])}, rate_sp[{'xyz'.index(letter)}] not zero)",
        )
        out.append(DetectedWindow(start, end, reasons))
    return out


def _excitation_signal(
    log: LakeLog, loop: str, kind: str, excitation: tuple[np.ndarray, np.ndarray] | None
) -> tuple[str, np.ndarray, np.ndarray, bool]:
    """(name, t, values, is it an excitation on its own) of the signal that shows the experiment."""
    if excitation is not None:
        t, v = (np.asarray(x, float) for x in excitation)
        if t.shape != v.shape or t.ndim != 1 or t.size < 2:
            raise DatasetError("excitation must be (t, values): two 1-D arrays of the same length")
        order = np.argsort(t)
        return "the given excitation", t[order], v[order], True
    axis = loop.split("-")[0]
    if kind == "closed-loop-reference" and loop.endswith("-attitude"):
        letter = {"roll": "x", "pitch": "y", "yaw": "z"}[axis]
        frame = _column(log, "autotune_status", f"rate_sp_{letter}")
        if frame is not None:
            return f"autotune_status.rate_sp_{letter}", *frame.sorted(), True
    role = "r_inner" if kind == "closed-loop-reference" else "u"
    group, column, _ = CHANNELS[loop][role]
    frame = _column(log, group, column)
    if frame is None:
        raise DatasetError(f"log {log.log_id} has no {group}.{column} to find the {kind} experiment in")
    return f"{group}.{column}", *frame.sorted(), kind == "open-loop"


def _airborne(log: LakeLog, t: np.ndarray) -> tuple[np.ndarray, str]:
    """Whether the aircraft was airborne at each time, and from which signal."""
    landed = _column(log, "vehicle_land_detected", "landed", raw=True)
    if landed is not None:
        t_landed, is_landed = landed.sorted()
        idx = np.clip(np.searchsorted(t_landed, t, side="right") - 1, 0, len(t_landed) - 1)
        return ~is_landed.astype(bool)[idx], "vehicle_land_detected.landed"
    thrust = lake.read_column(log.lake, "thrust_setpoint", log.log_id, "thrust_z", keep_nan=True)
    if thrust is None or not thrust[0].size:
        return np.ones(len(t), bool), "no land detector or thrust in the log: assumed"
    t_thrust, level = _Column(*thrust).sorted()
    level = np.abs(np.interp(t, t_thrust, np.nan_to_num(level, nan=0.0)))  # no thrust set: on the ground
    return level > 0.1, "thrust setpoint above 10 %"


def find_kind(log: LakeLog, loop: str, groups: set[str]) -> KindFinding:
    """The experiment kind a log holds for ``loop``, from which setpoints it logged (``groups``: its channel groups).

    No rate setpoint (absent, or NaN: the loops were off) → open-loop; the autotuner's excitation
    logged → closed-loop-reference; else closed-loop-input (whether ū is rich is the window
    detection's question). A position pair is open-loop only: with a velocity setpoint logged the
    velocity loop was on.
    """
    channels = CHANNELS[loop]
    needed = {channels[r][0] for r in ("u", "y_inner", "y_outer")}
    if not needed <= groups:
        return KindFinding(None, f"the log has no {', '.join(sorted(needed - groups))}", "channels")
    r_group, r_column, _ = channels["r_inner"]
    if loop.endswith("-position"):
        if _has_values(log, r_group, r_column):
            note = "the velocity loop was on (a velocity setpoint is logged): no open-loop experiment"
            return KindFinding(None, note, "no experiment")
        return KindFinding(ExperimentKind.OPEN_LOOP)
    if not _has_values(log, r_group, r_column):
        return KindFinding(ExperimentKind.OPEN_LOOP)
    if "excitation" in channels and _has_values(log, *channels["excitation"][:2], nonzero=True):
        return KindFinding(ExperimentKind.CLOSED_LOOP_REFERENCE)
    return KindFinding(ExperimentKind.CLOSED_LOOP_INPUT)


def _has_values(log: LakeLog, group: str, column: str, nonzero: bool = False) -> bool:
    found = _column(log, group, column)
    if found is None:
        return False
    values = found.values[np.isfinite(found.values)]
    return bool(values.size and (np.any(values != 0) if nonzero else True))


class _Column(NamedTuple):
    """One logged signal: its times and float64 values in logged order (times may go backwards)."""

    t: np.ndarray
    values: np.ndarray

    def sorted(self) -> tuple[np.ndarray, np.ndarray]:
        order = np.argsort(self.t, kind="stable")
        return self.t[order], self.values[order]


def _column(log: LakeLog, group: str, column: str, raw: bool = False) -> _Column | None:
    """``t`` and one column of a log's group, NaN rows dropped; None when absent or never set."""
    found = lake.read_column(log.lake, group, log.log_id, column, raw=raw)
    if found is None or not found[0].size:
        return None  # empty: never set (NaN setpoints of a disabled loop)
    return _Column(*found)


def _mocap_frames(log: LakeLog, loop: str, name: str | None) -> dict[str, _Column]:
    """Position and velocity (central differences) of the loop's axis from the paired mocap stream."""
    axis = loop.split("-")[0]
    try:
        from .pairing import aligned_poses  # pandas and the pairing maths, only for mocap datasets

        pose = aligned_poses(log.lake, log.log_id, name)
    except IngestError as exc:
        raise DatasetError(str(exc)) from exc
    t = pose["t"].to_numpy()
    position = pose[axis].to_numpy(dtype=float)
    velocity = np.gradient(position, t)
    return {"y_outer": _Column(t, position), "y_inner": _Column(t, velocity)}


def parameters_in_force(meta: LogMeta, t_end: float) -> dict[str, float]:
    """Every numeric parameter in force when the window ends (the log's, with its changes up to ``t_end``).

    Which of them are gains, filters or thrust is the tuning's knowledge, not the lake's.
    """
    params = dict(meta.parameters)
    start_us = meta.start_timestamp_us
    for ts, name, value in meta.changed_parameters:
        if (ts - start_us) / 1e6 <= t_end:
            params[name] = value
    return {k: float(v) for k, v in sorted(params.items()) if isinstance(v, int | float) and not isinstance(v, bool)}
