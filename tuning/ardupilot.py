"""ArduCopter's attitude control laws as step functions, and their ``ATC_*`` parameters with documented ranges.

The laws follow ArduPilot's ``AC_PID::update_all`` and ``update_i`` (libraries/AC_PID) and
``AC_AttitudeControl_Multi::rate_controller_run``; the ranges are the ``@Range`` of each
parameter's definition. A rate PID here is a different family from PX4's: D acts on the
error's derivative (not the measurement's), the target and the error are low-passed, and the
integral uses the current error. Units are ArduPilot's internal ones: rad/s in, the normalised
roll/pitch/yaw output (−1..1) out, so ``ATC_RAT_*_P`` is in s/rad and ``ATC_ANG_*_P`` in 1/s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .controllers import ControllerFamily, ac_pid
from .exceptions import TuningInputError
from .ranges import ParameterRange, Violation

__all__ = [
    "EXPERIMENTS_TO_FLY",
    "SID_AXES",
    "SYSTEM_ID_DELAY",
    "RateGains",
    "RateState",
    "SidAxis",
    "attitude_gain",
    "filter_alpha",
    "gains_from_parameters",
    "loop_sample_time",
    "parameter_range",
    "parameters",
    "rate_family",
    "rate_feedforward",
    "rate_step",
    "systemid_waveform",
    "violations",
]

_AXIS = {"roll": "RLL", "pitch": "PIT", "yaw": "YAW"}
# ArduCopter's AC_AttitudeControl_Multi defaults: roll and pitch share them; yaw filters its error at 2.5 Hz
_DEFAULTS = {
    "roll": dict(p=0.135, i=0.135, d=0.0036, ff=0.0, imax=0.5, fltt=20.0, flte=0.0, fltd=20.0),
    "pitch": dict(p=0.135, i=0.135, d=0.0036, ff=0.0, imax=0.5, fltt=20.0, flte=0.0, fltd=20.0),
    "yaw": dict(p=0.18, i=0.018, d=0.0, ff=0.0, imax=0.5, fltt=20.0, flte=2.5, fltd=0.0),
}
_TERMS = {"kp": "P", "ki": "I", "kd": "D", "kff": "FF"}


def filter_alpha(cutoff_hz: float, dt: float) -> float:
    """AP_Math's ``calc_lowpass_alpha_dt``: α = dt/(dt + 1/(2π·f_c)); 1 (no filter) for a cutoff of 0.

    Examples
    --------
    >>> from tuning import ardupilot
    >>> round(ardupilot.filter_alpha(20.0, 0.0025), 6), ardupilot.filter_alpha(0.0, 0.0025)
    (0.239057, 1.0)
    """
    if cutoff_hz <= 0:
        return 1.0
    return dt / (dt + 1.0 / (2.0 * np.pi * cutoff_hz))


@dataclass(frozen=True)
class RateGains:
    """One axis of ArduCopter's rate PID: ``ATC_RAT_<AXIS>_{P,I,D,FF,IMAX,FLTT,FLTE,FLTD}``."""

    p: float
    i: float
    d: float
    ff: float = 0.0
    imax: float = 0.5
    fltt: float = 20.0
    flte: float = 0.0
    fltd: float = 20.0

    @classmethod
    def from_parameters(cls, axis: str, params: Mapping[str, float]) -> RateGains:
        """The axis's rate PID as a parameter set stores it (ArduCopter's defaults for what it lacks).

        Examples
        --------
        >>> from tuning import ardupilot
        >>> ardupilot.RateGains.from_parameters("pitch", {"ATC_RAT_PIT_P": 0.1, "ATC_RAT_PIT_FLTD": 10})
        RateGains(p=0.1, i=0.135, d=0.0036, ff=0.0, imax=0.5, fltt=20.0, flte=0.0, fltd=10.0)
        """
        base = _prefix(axis)
        return cls(**{k: float(params.get(f"{base}{k.upper()}", v)) for k, v in _DEFAULTS[axis].items()})

    def theta(self, names: tuple[str, ...]) -> list[float]:
        """The gains in the order of a family's θ (``kp``, ``ki``, ``kd``, ``kff``)."""
        return [getattr(self, _TERMS[n].lower()) for n in names]


@dataclass(frozen=True)
class RateState:
    """AC_PID's memory: the filtered target and error, the filtered derivative, the integrator; None: not started."""

    target: float | None = None
    error: float = 0.0
    derivative: float = 0.0
    integrator: float = 0.0


def rate_step(
    state: RateState, target: float, measurement: float, gains: RateGains, dt: float, *, limit: bool = False
) -> tuple[float, RateState]:
    """One step of AC_PID with its feed-forward: returns (output, next state).

        r_T,k = r_T,k−1 + α_T·(r_k − r_T,k−1)
        e_k   = e_k−1 + α_E·((r_T,k − y_k) − e_k−1)
        d_k   = d_k−1 + α_D·((e_k − e_k−1)/dt − d_k−1)
        ι_k   = clamp(ι_k−1 + I·e_k·dt, ±IMAX)        (held while ``limit`` and e pushes ι outwards)
        u_k   = P·e_k + ι_k + D·d_k + FF·r_T,k

    The first call starts the filters at the target (``_reset_filter``: no derivative kick).
    SMAX's slew limiter and PDMX are off (0, their defaults).

    Examples
    --------
    >>> from tuning import ardupilot
    >>> g = ardupilot.RateGains(p=0.1, i=0.2, d=0.0, fltt=0.0, fltd=0.0)
    >>> u, s = ardupilot.rate_step(ardupilot.RateState(), 1.0, 0.0, g, 0.0025)
    >>> round(u, 6), round(s.integrator, 6)
    (0.1005, 0.0005)
    """
    if state.target is None:
        r_t, error, derivative = target, target - measurement, 0.0
    else:
        r_t = state.target + filter_alpha(gains.fltt, dt) * (target - state.target)
        error = state.error + filter_alpha(gains.flte, dt) * ((r_t - measurement) - state.error)
        derivative = state.derivative + filter_alpha(gains.fltd, dt) * ((error - state.error) / dt - state.derivative)
    integrator = state.integrator
    if gains.i != 0 and (not limit or integrator * error < 0):
        integrator = float(np.clip(integrator + gains.i * error * dt, -gains.imax, gains.imax))
    elif gains.i == 0:
        integrator = 0.0
    output = gains.p * error + integrator + gains.d * derivative + gains.ff * r_t
    return float(output), RateState(float(r_t), float(error), float(derivative), integrator)


def rate_family(axis: str, params: Mapping[str, float], Ts: float, feedforward: bool = False) -> ControllerFamily:
    """The AC_PID family an axis flies, with the log's filters: :func:`tuning.controllers.ac_pid`.

    Examples
    --------
    >>> from tuning import ardupilot
    >>> ardupilot.rate_family("pitch", {}, 0.0025).kind
    'ac_pid'
    """
    g = RateGains.from_parameters(axis, params)
    return ac_pid(Ts, g.fltt, g.flte, g.fltd, feedforward=feedforward)


def attitude_gain(params: Mapping[str, float], axis: str) -> float:
    """The angle P of ``axis`` (``ATC_ANG_<AXIS>_P``, ArduCopter's default 4.5): the square-root
    controller's slope in its linear region, rate target = P·(angle error)."""
    return float(params.get(f"ATC_ANG_{_AXIS[axis]}_P", 4.5))


def rate_feedforward(params: Mapping[str, float]) -> bool:
    """Whether the attitude controller feeds the shaped target's rate forward (``ATC_RATE_FF_ENAB``, on by default).

    With it on, the attitude loop a pilot flies is the P law plus that feed-forward: its response
    to the (shaped) target is faster than the P law's alone. SYSTEMID's angle and recovery axes fly
    without it, as ddtune's attitude model does.

    Examples
    --------
    >>> from tuning import ardupilot
    >>> ardupilot.rate_feedforward({"ATC_RATE_FF_ENAB": 1.0}), ardupilot.rate_feedforward({"ATC_RATE_FF_ENAB": 0})
    (True, False)
    """
    return bool(params.get("ATC_RATE_FF_ENAB", 1.0))


def loop_sample_time(params: Mapping[str, float]) -> float:
    """The main loop's period in seconds, 1/``SCHED_LOOP_RATE`` (ArduCopter's default 400 Hz).

    Examples
    --------
    >>> from tuning import ardupilot
    >>> ardupilot.loop_sample_time({"SCHED_LOOP_RATE": 250})
    0.004
    """
    rate = float(params.get("SCHED_LOOP_RATE", 400.0))
    if not rate > 0:
        raise TuningInputError(f"SCHED_LOOP_RATE must be > 0 Hz, got {rate!r}")
    return 1.0 / rate


def parameters(loop: str, gains: Mapping[str, float]) -> dict[str, float]:
    """ArduPilot parameters {name: value} that fly the tuned ``gains`` of ``loop``.

    ``"<axis>-rate"`` takes ``kp``, ``ki``, ``kd``, ``kff`` (``ATC_RAT_<AXIS>_{P,I,D,FF}``, the
    effective gains: AC_PID has no K multiplier); ``"<axis>-attitude"`` takes ``kp``
    (``ATC_ANG_<AXIS>_P``).

    Examples
    --------
    >>> from tuning import ardupilot
    >>> ardupilot.parameters("pitch-rate", {"kp": 0.1, "ki": 0.2, "kd": 0.003})
    {'ATC_RAT_PIT_P': 0.1, 'ATC_RAT_PIT_I': 0.2, 'ATC_RAT_PIT_D': 0.003}
    >>> ardupilot.parameters("pitch-attitude", {"kp": 6.0})
    {'ATC_ANG_PIT_P': 6.0}
    """
    names = _names(loop)
    unknown = sorted(set(gains) - set(names))
    if unknown:
        raise TuningInputError(f"gains {unknown} do not exist for ArduPilot's {loop!r}; expected {sorted(names)}")
    out = {}
    for g, name in names.items():
        if g in gains:
            if not np.isfinite(gains[g]):
                raise TuningInputError(f"gain {g} of loop {loop!r} is {gains[g]!r}")
            out[name] = float(gains[g])
    return out


def gains_from_parameters(loop: str, params: Mapping[str, float]) -> dict[str, float]:
    """Inverse of :func:`parameters`: the gains a parameter set flies (only those it has).

    Examples
    --------
    >>> from tuning import ardupilot
    >>> ardupilot.gains_from_parameters("roll-rate", {"ATC_RAT_RLL_P": 0.12, "ATC_RAT_RLL_D": 0.004})
    {'kp': 0.12, 'kd': 0.004}
    """
    return {g: float(params[name]) for g, name in _names(loop).items() if name in params}


def _names(loop: str) -> dict[str, str]:
    axis, _, kind = loop.partition("-")
    if axis not in _AXIS or kind not in ("rate", "attitude"):
        raise TuningInputError(f"ArduPilot loop {loop!r}: expected <roll|pitch|yaw>-<rate|attitude>")
    if kind == "attitude":
        return {"kp": f"ATC_ANG_{_AXIS[axis]}_P"}
    return {g: f"{_prefix(axis)}{term}" for g, term in _TERMS.items()}


def _prefix(axis: str) -> str:
    if axis not in _AXIS:
        raise TuningInputError(f"axis must be one of {', '.join(_AXIS)}, got {axis!r}")
    return f"ATC_RAT_{_AXIS[axis]}_"


def _ranges(*rows: tuple[str, float, float, int]) -> dict[str, ParameterRange]:
    return {n: ParameterRange(n, lo, hi, dec, "ArduPilot") for n, lo, hi, dec in rows}


# ``@Range`` of AC_AttitudeControl_Multi.cpp and AC_AttitudeControl.cpp
_RANGES = _ranges(
    *((f"ATC_RAT_{a}_P", 0.01, 0.5, 3) for a in ("RLL", "PIT")),
    *((f"ATC_RAT_{a}_I", 0.01, 2.0, 2) for a in ("RLL", "PIT")),
    *((f"ATC_RAT_{a}_D", 0.0, 0.05, 4) for a in ("RLL", "PIT")),
    *((f"ATC_RAT_{a}_FF", 0.0, 0.5, 3) for a in ("RLL", "PIT", "YAW")),
    ("ATC_RAT_YAW_P", 0.1, 2.5, 3),
    ("ATC_RAT_YAW_I", 0.01, 1.0, 3),
    ("ATC_RAT_YAW_D", 0.0, 0.02, 4),
    *((f"ATC_ANG_{a}_P", 3.0, 12.0, 2) for a in ("RLL", "PIT", "YAW")),
)


def parameter_range(name: str) -> ParameterRange | None:
    """The documented range of ``name`` (None when ddtune has none for it).

    Examples
    --------
    >>> from tuning import ardupilot
    >>> ardupilot.parameter_range("ATC_ANG_PIT_P").describe()
    '[3, 12]'
    """
    return _RANGES.get(name)


def violations(params: Mapping[str, float]) -> list[Violation]:
    """Every value in ``params`` outside its documented range, in the order given.

    Examples
    --------
    >>> from tuning import ardupilot
    >>> [v.describe() for v in ardupilot.violations({"ATC_RAT_PIT_D": 0.06, "ATC_ANG_PIT_P": 5.0})]
    ["ATC_RAT_PIT_D = 0.06 is above ArduPilot's documented range [0, 0.05]"]
    """
    return [Violation(r, float(v)) for n, v in params.items() if (r := _RANGES.get(n)) and not r.contains(float(v))]


@dataclass(frozen=True)
class SidAxis:
    """One ``SID_AXIS`` value of ArduCopter's SYSTEMID mode: the body axis, where the chirp enters, its units."""

    value: int
    axis: str
    where: str  # "attitude target" | "rate target" | "mixer" | "yaw rate input" (not tuned)
    units: str  # of SID_MAGNITUDE and SIDD.Targ: "deg", "deg/s" or "normalised"

    @property
    def tuned_kind(self) -> str | None:
        """The experiment kind ddtune tunes it as: the excitation at the rate setpoint or at the plant input."""
        return {
            "rate target": "closed-loop-reference",
            "attitude target": "closed-loop-reference",  # P·Targ at the rate setpoint
            "mixer": "closed-loop-input",
        }.get(self.where)


EXPERIMENTS_TO_FLY = (
    "to tune this ArduCopter, fly SYSTEMID (flight mode 25) in a steady hover, one axis per flight, with the "
    "attitude logged every loop (LOG_BITMASK with ATTITUDE_FAST): SID_AXIS 11 (pitch mixer; 10 roll, 12 yaw) "
    "with SID_MAGNITUDE 0.05–0.1, or 8 (pitch rate target; 7 roll, 9 yaw) with 20–40 deg/s; SID_F_START_HZ 0.2 "
    "(the closed loop's slow modes must lie inside the sweep), SID_F_STOP_HZ 40, SID_T_FADE_IN 5, SID_T_REC 70, "
    "SID_T_FADE_OUT 2; stay in the mode until the sweep ends"
)
# SID_AXIS (mode_systemid.cpp): 1–3 input angle (yaw: rate), 4–6 recovery angle, 7–9 rate, 10–12 mixer, 13 throttle
SID_AXES: dict[int, SidAxis] = {
    **{n: SidAxis(n, a, "attitude target", "deg") for n, a in ((1, "roll"), (2, "pitch"), (4, "roll"), (5, "pitch"))},
    **{n: SidAxis(n, "yaw", "yaw rate input", "deg/s") for n in (3, 6)},
    **{n: SidAxis(n, a, "rate target", "deg/s") for n, a in ((7, "roll"), (8, "pitch"), (9, "yaw"))},
    **{n: SidAxis(n, a, "mixer", "normalised") for n, a in ((10, "roll"), (11, "pitch"), (12, "yaw"))},
}


SYSTEM_ID_DELAY = 1.0  # s from entering SYSTEMID to the chirp's start (mode_systemid.cpp)


def systemid_waveform(
    time: np.ndarray,
    magnitude: float,
    f_start: float,
    f_stop: float,
    t_fade_in: float,
    t_record: float,
    t_fade_out: float,
) -> tuple[np.ndarray, np.ndarray]:
    """SYSTEMID's chirp at ``time`` seconds after its start: (sample, instantaneous frequency in Hz).

    Two cycles at ``f_start`` (t_c = 2/f_start), then an exponential sweep to ``f_stop`` ending at
    ``t_record``, under a raised-cosine window that fades in over ``t_fade_in`` and out over the
    last ``t_fade_out`` seconds (mode_systemid.cpp's ``waveform``):

        ω(t) = ω_min·exp(B·(t − t_c)/(t_rec − t_c)),  B = ln(ω_max/ω_min)
        x(t) = w(t)·A·sin(ω_min·(t_rec − t_c)/B·(exp(B·(t − t_c)/(t_rec − t_c)) − 1))   for t_c < t ≤ t_rec

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import ardupilot
    >>> x, f = ardupilot.systemid_waveform(np.array([0.0, 30.0, 71.0]), 0.1, 0.5, 40.0, 15.0, 70.0, 2.0)
    >>> [round(float(v), 4) for v in x], [round(float(v), 3) for v in f]
    ([0.0, -0.097, 0.0], [0.5, 2.81, 40.0])
    """
    t = np.asarray(time, dtype=float)
    w_min, w_max = 2 * np.pi * f_start, 2 * np.pi * f_stop
    t_const = 2.0 / f_start
    B = np.log(w_max / w_min)
    window = np.select(
        [t <= 0, t <= t_fade_in, t <= t_record - t_fade_out, t <= t_record],
        [
            0.0,
            0.5 - 0.5 * np.cos(np.pi * t / max(t_fade_in, 1e-12)),
            1.0,
            0.5 - 0.5 * np.cos(np.pi * (t - (t_record - t_fade_out)) / max(t_fade_out, 1e-12) + np.pi),
        ],
        0.0,
    )
    rising = np.exp(B * (t - t_const) / (t_record - t_const))
    sweep = np.sin(w_min * (t_record - t_const) / B * (rising - 1))
    steady = np.sin(w_min * t - w_min * t_const)
    sample = np.select(
        [t <= 0, t <= t_const, t <= t_record], [0.0, window * magnitude * steady, window * magnitude * sweep], 0.0
    )
    freq = np.select([t <= t_const, t <= t_record], [w_min, w_min * rising], w_max) / (2 * np.pi)
    return sample, freq
