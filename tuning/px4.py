"""PX4's multicopter control laws as step functions, the thesis plant, and PX4 parameter names.

Control laws follow PX4-Autopilot (``rate_control.cpp``, ``AttitudeControl``,
``PositionControl``) as summarised in ddtune's REFERENCES.md section 1.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import control
import numpy as np

from ._lti import check_signals
from .exceptions import TuningInputError

__all__ = [
    "GRAVITY",
    "LOOPS",
    "RateGains",
    "RateState",
    "VelocityGains",
    "VelocityState",
    "attitude_gain",
    "attitude_step",
    "autotuner_parameters",
    "d_term_cutoff",
    "gains_from_parameters",
    "hover_thrust",
    "integrator",
    "output_cutoff",
    "parameters",
    "parse_version",
    "position_step",
    "rate_step",
    "reconstruct_excitation",
    "thesis_pitch_plant",
    "tilt_from_acceleration",
    "velocity_step",
]

GRAVITY = 9.80665  # m/s², PX4's CONSTANTS_ONE_G

# The iterm factor's scale: PX4 divides the rate error by radians(400) = 6.98 rad/s.
_ITERM_SCALE = np.radians(400.0)

LOOPS = (
    "roll-rate",
    "pitch-rate",
    "yaw-rate",
    "roll-attitude",
    "pitch-attitude",
    "yaw-attitude",
    "x-velocity",
    "y-velocity",
    "z-velocity",
    "x-position",
    "y-position",
    "z-position",
)


# --------------------------------------------------------------------------- rate loop
@dataclass(frozen=True)
class RateGains:
    """One axis of PX4's rate controller: ``MC_*RATE_{P,I,D,FF,K}`` and ``MC_*_INT_LIM``."""

    p: float
    i: float
    d: float
    ff: float = 0.0
    k: float = 1.0
    int_lim: float = 0.3
    output_cutoff: float = 0.0  # Hz, a first-order low-pass on the output (yaw: MC_YAW_TQ_CUTOFF); 0 off

    @classmethod
    def from_parameters(cls, axis: str, params: Mapping[str, float]) -> RateGains:
        """The axis's rate law as a parameter set stores it (PX4's defaults for what it lacks: K 1, INT_LIM 0.3).

        Examples
        --------
        >>> from tuning import px4
        >>> px4.RateGains.from_parameters("pitch", {"MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2,
        ...                                          "MC_PITCHRATE_D": 0.003, "MC_PR_INT_LIM": 0.25})
        RateGains(p=0.15, i=0.2, d=0.003, ff=0.0, k=1.0, int_lim=0.25, output_cutoff=0.0)
        >>> px4.RateGains.from_parameters("yaw", {"MC_YAWRATE_P": 0.2, "MC_YAW_TQ_CUTOFF": 2.0}).output_cutoff
        2.0
        """
        name = _AXIS_RATE.get(axis)
        if name is None:
            raise TuningInputError(f"axis must be one of {', '.join(_AXIS_RATE)}, got {axis!r}")
        base = f"MC_{name}RATE_"
        return cls(
            p=float(params.get(f"{base}P", 0.0)),
            i=float(params.get(f"{base}I", 0.0)),
            d=float(params.get(f"{base}D", 0.0)),
            ff=float(params.get(f"{base}FF", 0.0)),
            k=float(params.get(f"{base}K", 1.0)),
            int_lim=float(params.get(f"MC_{name[0]}R_INT_LIM", 0.3)),
            # PX4 (v1.14+) low-passes the yaw torque setpoint of the rate controller at MC_YAW_TQ_CUTOFF
            output_cutoff=max(float(params.get("MC_YAW_TQ_CUTOFF", 0.0) or 0.0), 0.0) if axis == "yaw" else 0.0,
        )


def output_cutoff(params: Mapping[str, float], axis: str, Ts: float) -> float | None:
    """The low-pass PX4 puts on the rate controller's output of ``axis``, in Hz, or None when there is none.

    PX4 filters the yaw torque setpoint at ``MC_YAW_TQ_CUTOFF`` (a first-order AlphaFilter; v1.14
    and later, 2 Hz by default); roll and pitch are not filtered. A replayed or tuned yaw law
    without it is another controller: on PX4's SIH log, the unfiltered yaw law leaves 63 % of
    the logged yaw torque unexplained, the law filtered at 2 Hz 3 %.

    Examples
    --------
    >>> from tuning import px4
    >>> params = {"MC_YAW_TQ_CUTOFF": 2.0}
    >>> px4.output_cutoff(params, "yaw", 0.004), px4.output_cutoff(params, "roll", 0.004)
    (2.0, None)
    """
    cutoff = RateGains.from_parameters(axis, params).output_cutoff
    return cutoff if 0 < cutoff < 0.5 / Ts else None


def autotuner_parameters(axis: str, kc: float, ki: float, kd: float, att_p: float) -> dict[str, float]:
    """The parameters PX4's autotuner sets from the gains it computed for ``axis`` (its status topic's fields).

    ``mc_autotune_attitude_control`` saves P = kc, I = kc·ki, D = kc·kd, ``MC_*RATE_K`` = 1 and the
    attitude P = att_p (REFERENCES.md, PX4's autotuner).

    Examples
    --------
    >>> from tuning import px4
    >>> px4.autotuner_parameters("roll", 0.1047, 0.9437, 0.0, 6.5)
    {'MC_ROLLRATE_P': 0.1047, 'MC_ROLLRATE_I': 0.098805, 'MC_ROLLRATE_D': 0.0, 'MC_ROLLRATE_K': 1.0, 'MC_ROLL_P': 6.5}
    """
    name = _AXIS_RATE.get(axis)
    if name is None:
        raise TuningInputError(f"axis must be one of {', '.join(_AXIS_RATE)}, got {axis!r}")
    rate = f"MC_{name}RATE_"
    return {
        f"{rate}P": float(kc),
        f"{rate}I": round(float(kc * ki), 6),
        f"{rate}D": round(float(kc * kd), 6),
        f"{rate}K": 1.0,
        f"MC_{name}_P": float(att_p),
    }


def d_term_cutoff(params: Mapping[str, float], Ts: float) -> float | None:
    """The D-term low-pass cutoff PX4 applies, in Hz: ``IMU_DGYRO_CUTOFF``, or None when it is off.

    PX4's second-order low-pass disables itself for a cutoff ≤ 0 or at or above the Nyquist
    frequency, so such a value means no filter (not a clamped one).

    Examples
    --------
    >>> from tuning import px4
    >>> px4.d_term_cutoff({"IMU_DGYRO_CUTOFF": 30.0}, 0.004), px4.d_term_cutoff({"IMU_DGYRO_CUTOFF": 200.0}, 0.004)
    (30.0, None)
    """
    cutoff = float(params.get("IMU_DGYRO_CUTOFF", 0.0) or 0.0)
    return cutoff if 0 < cutoff < 0.5 / Ts else None


def attitude_gain(params: Mapping[str, float], axis: str) -> float:
    """The attitude P of ``axis`` (``MC_<AXIS>_P``), 0 when the log lacks it."""
    return float(params.get(f"MC_{_AXIS_RATE[axis]}_P", 0.0))


def hover_thrust(params: Mapping[str, float]) -> float:
    """``MPC_THR_HOVER``, the normalised hover thrust (PX4's default 0.5 when absent)."""
    return float(params.get("MPC_THR_HOVER", 0.5))


@dataclass(frozen=True)
class RateState:
    """The rate controller's memory: the integral ι (already multiplied by K·I)."""

    integral: float | np.ndarray = 0.0


def rate_step(
    state: RateState,
    rate_sp: float | np.ndarray,
    rate: float | np.ndarray,
    rate_dot: float | np.ndarray,
    gains: RateGains,
    Ts: float,
    *,
    saturated_positive: bool = False,
    saturated_negative: bool = False,
) -> tuple[float | np.ndarray, RateState]:
    """One step of PX4's rate law; returns (torque, next state).

        τ_k = K·P·e_k + ι_k − K·D·ω̇_k + FF·r_k,   e = r − ω
        ι_{k+1} = clamp(ι_k + φ(e_k)·K·I·e_k·Ts, ±INT_LIM),  φ(e) = max(0, 1 − (e/6.98)²)

    ``rate_dot`` is the filtered measured angular acceleration PX4 differentiates and low-passes
    at ``IMU_DGYRO_CUTOFF``. The integral used in τ_k is the one before this step's update (a
    one-sample lag, I·Ts/(z−1) in the linear model). While the allocator reports saturation in
    the error's direction the integral does not grow (PX4's anti-windup). Works per axis on
    floats or on arrays.

    Examples
    --------
    >>> from tuning import px4
    >>> g = px4.RateGains(p=0.15, i=0.2, d=0.003, ff=0.0, k=1.0)
    >>> tau, s = px4.rate_step(px4.RateState(), 1.0, 0.0, 0.0, g, 0.004)
    >>> round(tau, 6), round(s.integral, 8)
    (0.15, 0.00078359)
    """
    e = np.subtract(rate_sp, rate)
    torque = _rate_torque(e, state.integral, rate_dot, rate_sp, gains)
    step = _integral_step(e, gains, Ts, np.asarray(saturated_positive), np.asarray(saturated_negative))
    integral = np.clip(state.integral + step, -gains.int_lim, gains.int_lim)
    return _scalar(torque), RateState(_scalar(integral))


def _rate_torque(e, integral, rate_dot, rate_sp, gains: RateGains):
    """τ = K·P·e + ι − K·D·ω̇ + FF·r (the integral before this step's update)."""
    kp, kd = gains.k * gains.p, gains.k * gains.d
    return kp * e + integral - kd * np.asarray(rate_dot) + gains.ff * np.asarray(rate_sp)


def _integral_step(e, gains: RateGains, Ts: float, saturated_positive, saturated_negative):
    """φ(e)·K·I·e·Ts, none while the allocator saturates in the error's direction (PX4's anti-windup)."""
    ki = gains.k * gains.i
    factor = np.maximum(0.0, 1.0 - (e / _ITERM_SCALE) ** 2)
    grow = ~((saturated_positive & (e > 0)) | (saturated_negative & (e < 0)))
    return np.where(grow, factor * ki * e * Ts, 0.0)


def reconstruct_excitation(
    torque: np.ndarray,
    rate_sp: np.ndarray,
    rate: np.ndarray,
    rate_dot: np.ndarray,
    gains: RateGains,
    Ts: float,
    *,
    integral0: float | str = 0.0,
    saturated_positive: np.ndarray | None = None,
    saturated_negative: np.ndarray | None = None,
) -> np.ndarray:
    """Recover the excitation ū = τ − C_d(r, ω, ω̇) added to PX4's rate-loop output.

    Replays :func:`rate_step` over the logged rate setpoint, rate and filtered angular
    acceleration (``vehicle_angular_velocity.xyz_derivative``) with the log's gains — one-sample
    integral lag, FF outside K, the iterm factor φ, the integrator clamp — and subtracts the
    controller's torque from the logged total torque command. For logs of an input-excited
    experiment that did not record the excitation on its own.

    Assumptions, each a way this can be wrong:

    * the integrator state at the window start is ``integral0``; ``"zero-mean"`` estimates it as
      the constant that makes ū zero-mean, right for a PRBS or a symmetric step train;
    * the logged torque is the controller's output plus ū, before allocator saturation: while
      the allocator saturates, pass its flags (PX4 stops integrating in the saturated
      direction) or drop those samples;
    * the signals are the samples the controller actually used (``timestamp_sample`` paired, no
      dropouts), and ``gains`` are the effective ones in force (``MC_*RATE_K`` in ``k``).

    Parameters
    ----------
    torque, rate_sp, rate, rate_dot : array_like
        Logged torque setpoint (normalised), rate setpoint, measured rate [rad/s], filtered
        angular acceleration [rad/s²], one axis, same length.
    gains : RateGains
        The axis's gains as flown.
    Ts : float
        Rate-loop sample time [s].

    Returns
    -------
    ndarray
        ū, same length as the inputs.

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import px4
    >>> g = px4.RateGains(p=0.15, i=0.0, d=0.003)     # no I term: the sums are easy to check by hand
    >>> r, w, wd = np.zeros(3), np.array([0.1, 0.0, -0.1]), np.zeros(3)
    >>> tau = np.array([-0.015 + 0.02, 0.0 - 0.02, 0.015 + 0.02])   # controller + excitation
    >>> np.round(px4.reconstruct_excitation(tau, r, w, wd, g, 0.004), 6).tolist()
    [0.02, -0.02, 0.02]
    """
    sig = check_signals(torque=torque, rate_sp=rate_sp, rate=rate, rate_dot=rate_dot)
    tau, r, w, wd = sig["torque"], sig["rate_sp"], sig["rate"], sig["rate_dot"]
    n = tau.size
    sat_p = np.zeros(n, bool) if saturated_positive is None else np.asarray(saturated_positive, bool)
    sat_n = np.zeros(n, bool) if saturated_negative is None else np.asarray(saturated_negative, bool)
    start = 0.0 if isinstance(integral0, str) else float(integral0)
    if isinstance(integral0, str) and integral0 != "zero-mean":
        raise TuningInputError(f"integral0 is a number or 'zero-mean', got {integral0!r}")
    controller = _rate_law_unclamped(r, w, wd, gains, Ts, start, sat_p, sat_n)
    if controller is None:  # the integral reaches its clamp: step the law sample by sample
        controller = np.empty(n)
        state = RateState(start)
        for k in range(n):
            controller[k], state = rate_step(
                state, r[k], w[k], wd[k], gains, Ts,
                saturated_positive=bool(sat_p[k]), saturated_negative=bool(sat_n[k]),
            )  # fmt: skip
    if 0 < gains.output_cutoff < 0.5 / Ts:
        controller = _first_order_lowpass(controller, gains.output_cutoff, Ts, start=float(tau[0]))
    excitation = tau - controller
    if integral0 == "zero-mean":
        # The integral's initial value adds a constant to every sample of the controller's output
        # (while the clamp is not reached), so it is the mean that ū must not have.
        excitation -= np.mean(excitation)
    return excitation


def _first_order_lowpass(x: np.ndarray, cutoff_hz: float, Ts: float, start: float) -> np.ndarray:
    """PX4's AlphaFilter, y_k = y_{k−1} + α·(x_k − y_{k−1}) with α = Ts/(Ts + 1/(2π·f_c)), from ``start``."""
    from scipy import signal

    alpha = Ts / (Ts + 1.0 / (2.0 * np.pi * cutoff_hz))
    y, _ = signal.lfilter([alpha], [1.0, alpha - 1.0], x, zi=[(1.0 - alpha) * start])
    return y


def _rate_law_unclamped(
    r: np.ndarray,
    w: np.ndarray,
    wd: np.ndarray,
    gains: RateGains,
    Ts: float,
    start: float,
    sat_p: np.ndarray,
    sat_n: np.ndarray,
) -> np.ndarray | None:
    """:func:`rate_step` over a record at once, or None when the integral would reach ±INT_LIM.

    While the clamp is not reached the integral is a running sum, so the sample loop (seconds on
    a minute of 250 Hz data) is only needed when it is.
    """
    e = r - w
    integral = start + np.concatenate([[0.0], np.cumsum(_integral_step(e, gains, Ts, sat_p, sat_n))])
    if np.max(np.abs(integral), initial=0.0) > gains.int_lim:
        return None
    return _rate_torque(e, integral[:-1], wd, r, gains)


# --------------------------------------------------------------------------- attitude loop
def attitude_step(
    q: Sequence[float],
    q_sp: Sequence[float],
    gains: Sequence[float],
    rate_max: Sequence[float] | None = None,
) -> np.ndarray:
    """PX4's quaternion attitude P law: rate_sp = 2·imag(canonical(q⁻¹·q_sp)) ∘ (P_roll, P_pitch, P_yaw).

    ``q`` and ``q_sp`` are (w, x, y, z), body FRD → world NED. Clamped to ±``rate_max`` [rad/s]
    when given. PX4 additionally de-prioritises yaw by ``MC_YAW_WEIGHT``; with the yaw gain equal
    to the roll/pitch gain that weighting is the identity, which is the case modelled here. For
    small angles rate_sp ≈ K_P·(θ_sp − θ).

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import px4
    >>> half = np.radians(2.0) / 2
    >>> q_sp = [np.cos(half), 0.0, np.sin(half), 0.0]        # 2° nose up
    >>> np.round(px4.attitude_step([1, 0, 0, 0], q_sp, [6.5, 6.5, 2.8]), 6).tolist()
    [0.0, 0.226881, 0.0]
    """
    qe = _quat_mul(_quat_conj(np.asarray(q, float)), np.asarray(q_sp, float))
    if qe[0] < 0:  # canonical: the shorter rotation
        qe = -qe
    rate_sp = 2.0 * qe[1:] * np.asarray(gains, float)
    if rate_max is not None:
        lim = np.asarray(rate_max, float)
        rate_sp = np.clip(rate_sp, -lim, lim)
    return rate_sp


def _quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


# --------------------------------------------------------------------------- velocity and position
@dataclass(frozen=True)
class VelocityGains:
    """PX4's velocity PID in acceleration units (``MPC_*_VEL_{P,I,D}_ACC``, v1.11+)."""

    p: float
    i: float
    d: float


@dataclass(frozen=True)
class VelocityState:
    """The velocity controller's integral (m/s²)."""

    integral: float | np.ndarray = 0.0


def velocity_step(
    state: VelocityState,
    vel_sp: float | np.ndarray,
    vel: float | np.ndarray,
    vel_dot: float | np.ndarray,
    gains: VelocityGains,
    Ts: float,
    acc_ff: float | np.ndarray = 0.0,
) -> tuple[float | np.ndarray, VelocityState]:
    """One step of PX4's velocity law; returns (acceleration setpoint, next state).

        a_sp = a_ff + P·e_v + ι − D·v̇,   ι_{k+1} = ι_k + I·e_v·Ts

    D acts on the measured acceleration; the integral lags one sample as in the rate loop.
    There is no feed-forward gain (``acc_ff`` is a feed-forward *signal* from the trajectory).

    Examples
    --------
    >>> from tuning import px4
    >>> a, s = px4.velocity_step(px4.VelocityState(), 1.0, 0.0, 0.5, px4.VelocityGains(1.8, 0.4, 0.2), 0.02)
    >>> round(a, 6), round(s.integral, 6)
    (1.7, 0.008)
    """
    e = np.subtract(vel_sp, vel)
    acc = np.asarray(acc_ff) + gains.p * e + state.integral - gains.d * np.asarray(vel_dot)
    return _scalar(acc), VelocityState(_scalar(state.integral + gains.i * e * Ts))


def position_step(
    pos_sp: float | np.ndarray,
    pos: float | np.ndarray,
    gain_p: float,
    vel_ff: float | np.ndarray = 0.0,
    vel_max: float | None = None,
) -> float | np.ndarray:
    """PX4's position P law: v_sp = v_ff + P·(p_sp − p), clamped to ±``vel_max`` when given.

    Examples
    --------
    >>> from tuning import px4
    >>> px4.position_step(2.0, 0.0, 0.95)
    1.9
    """
    vel_sp = np.asarray(vel_ff) + gain_p * np.subtract(pos_sp, pos)
    if vel_max is not None:
        vel_sp = np.clip(vel_sp, -vel_max, vel_max)
    return _scalar(vel_sp)


def tilt_from_acceleration(ax: float, ay: float) -> tuple[float, float]:
    """(roll_sp, pitch_sp) [rad] at zero yaw that point the thrust to give (ax, ay) in NED.

    PX4 sets body_z = normalise(−a_x, −a_y, g); at zero yaw the third column of R = R_z R_y R_x
    is (sin θ cos φ, −sin φ, cos θ cos φ), so θ = atan2(−a_x, g) and φ = asin(a_y/‖·‖): near
    hover θ_sp ≈ −a_x/g and φ_sp ≈ a_y/g. This is the factor g, with a sign, between the
    thesis's velocity gains (pitch radians per m/s) and PX4's (m/s² per m/s).

    Examples
    --------
    >>> from tuning import px4
    >>> [round(v, 6) for v in px4.tilt_from_acceleration(-0.1, 0.0)]
    [0.0, 0.010197]
    """
    n = float(np.sqrt(ax * ax + ay * ay + GRAVITY * GRAVITY))
    return float(np.arcsin(ay / n)), float(np.arctan2(-ax, GRAVITY))


# --------------------------------------------------------------------------- plant models
def thesis_pitch_plant(Ts: float = 0.004) -> control.TransferFunction:
    """The identified ANT-1 pitch-rate plant (thesis (6.5)): pitching moment → pitch rate.

    P(z) = z⁻⁵(0.2858z² − 0.2068z − 0.0781)/(z³ − 2.82z² + 2.643z − 0.8228), DC gain ≈ 4.5,
    identified at Ts = 4 ms (other sample times are refused: the coefficients belong to 250 Hz).

    Examples
    --------
    >>> from tuning import px4
    >>> round(float(px4.thesis_pitch_plant().dcgain()), 2)
    4.5
    """
    if not np.isclose(Ts, 0.004):
        raise TuningInputError("plant (6.5) was identified at Ts = 0.004 s; resample the data to 250 Hz")
    num = [0.2858, -0.2068, -0.0781]
    den = np.polymul([1.0, -2.82, 2.643, -0.8228], [1, 0, 0, 0, 0, 0])
    return control.TransferFunction(num, den, Ts)


def integrator(Ts: float) -> control.TransferFunction:
    """Ts/(z − 1): the ZOH integrator from a rate to its angle (or velocity to position).

    Examples
    --------
    >>> from tuning import px4
    >>> px4.integrator(0.004).num[0][0].tolist()
    [0.004]
    """
    return control.TransferFunction([Ts], [1.0, -1.0], Ts)


# --------------------------------------------------------------------------- parameter names
_AXIS_RATE = {"roll": "ROLL", "pitch": "PITCH", "yaw": "YAW"}
_AXIS_POS = {"x": "XY", "y": "XY", "z": "Z"}


def parse_version(version: str | int | Sequence[int]) -> tuple[int, int, int]:
    """(major, minor, patch) from ``"v1.14.0"``, ``"1.11"``, a tuple, or ULog's ``ver_sw_release``.

    ``ver_sw_release`` packs (major<<24)|(minor<<16)|(patch<<8)|type.

    Examples
    --------
    >>> from tuning import px4
    >>> px4.parse_version("v1.14.0-rc1"), px4.parse_version(0x010B0200)
    ((1, 14, 0), (1, 11, 2))
    """
    if isinstance(version, (int, np.integer)) and not isinstance(version, bool):
        v = int(version)
        return (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF
    if isinstance(version, str):
        m = re.match(r"^\s*v?(\d+)\.(\d+)(?:\.(\d+))?", version)
        if not m:
            raise TuningInputError(f"cannot read a PX4 version from {version!r}; expected e.g. 'v1.14.0'")
        return int(m.group(1)), int(m.group(2)), int(m.group(3) or 0)
    parts = tuple(int(p) for p in version)
    if not 2 <= len(parts) <= 3:
        raise TuningInputError(f"a version tuple has 2 or 3 parts, got {version!r}")
    return (*parts, 0)[:3]  # type: ignore[return-value]


def _split_loop(loop: str) -> tuple[str, str]:
    # Accept "pitch-rate", "pitch_rate" or "Pitch rate": one loop, however it is typed.
    name = re.sub(r"[\s_]+", "-", str(loop).strip().lower())
    if name not in LOOPS:
        raise TuningInputError(f"unknown loop {loop!r}; expected one of {', '.join(LOOPS)}")
    axis, kind = name.split("-")
    return axis, kind


def _has_rate_k(v: tuple[int, int, int]) -> bool:
    # MC_*RATE_K arrived in 2019: present in v1.10+ logs, absent in v1.9.
    return v >= (1, 10, 0)


def _acc_units(v: tuple[int, int, int]) -> bool:
    # v1.11 moved the velocity loop to acceleration units (MPC_*_VEL_*_ACC).
    return v >= (1, 11, 0)


def _velocity_scale(axis: str, units: str, v: tuple[int, int, int], hover_thrust: float) -> float:
    """Factor from the tuned gains' units to the PX4 parameter's units (parameter = factor · gain)."""
    if units == "acceleration":
        to_acc = 1.0
    elif units == "pitch":
        if axis == "z":
            raise TuningInputError("units='pitch' applies to x/y velocity loops only; z gains are in m/s² per m/s")
        # θ_sp ≈ −a_x/g and φ_sp ≈ a_y/g (tilt_from_acceleration): a_x = −g·θ, a_y = +g·φ.
        to_acc = -GRAVITY if axis == "x" else GRAVITY
    else:
        raise TuningInputError(f"units must be 'acceleration' or 'pitch', got {units!r}")
    if _acc_units(v):
        return to_acc
    if not 0 < hover_thrust < 1:
        raise TuningInputError(f"hover_thrust must be in (0, 1), got {hover_thrust!r}")
    # Before v1.11 the gains were normalised thrust per m/s: a = (g / hover thrust)·thrust.
    return to_acc * hover_thrust / GRAVITY


def _names(loop: str, v: tuple[int, int, int]) -> dict[str, str]:
    axis, kind = _split_loop(loop)
    if kind == "rate":
        base = f"MC_{_AXIS_RATE[axis]}RATE_"
        return {"kp": base + "P", "ki": base + "I", "kd": base + "D", "kff": base + "FF"}
    if kind == "attitude":
        return {"kp": f"MC_{_AXIS_RATE[axis]}_P"}
    ax = _AXIS_POS[axis]
    if kind == "position":
        return {"kp": f"MPC_{ax}_P"}
    suffix = "_ACC" if _acc_units(v) else ""
    return {g: f"MPC_{ax}_VEL_{g[1].upper()}{suffix}" for g in ("kp", "ki", "kd")}


def parameters(
    loop: str,
    gains: Mapping[str, float],
    *,
    version: str | int | Sequence[int],
    rate_k: float = 1.0,
    units: str = "acceleration",
    hover_thrust: float = 0.5,
) -> dict[str, float]:
    """PX4 parameters {name: value} that fly the tuned ``gains`` on a given firmware version.

    Parameters
    ----------
    loop : str
        One of :data:`LOOPS`, e.g. ``"pitch-rate"``, ``"x-velocity"``.
    gains : mapping
        ``kp, ki, kd, kff`` as tuned (only those present are written). Rate gains are the
        effective gains of the linear law (normalised torque per rad/s, per rad, per rad/s²).
    version : str, int or tuple
        The firmware the parameters are for (see :func:`parse_version`).
    rate_k : float
        The log's ``MC_*RATE_K``. PX4 multiplies P, I and D (not FF) by K, so P, I, D are
        written divided by K and K is kept. Versions before v1.10 have no K (it must be 1).
    units : {"acceleration", "pitch"}
        Units of velocity-loop gains: PX4's m/s² per m/s, or the thesis's pitch (roll) radians per
        m/s, converted by a_x = −g·θ_sp (x) and a_y = +g·φ_sp (y) (:func:`tilt_from_acceleration`).
    hover_thrust : float
        ``MPC_THR_HOVER`` for pre-v1.11 velocity gains, which were normalised thrust per m/s.

    Examples
    --------
    >>> from tuning import px4
    >>> px4.parameters("pitch-rate", {"kp": 0.2, "ki": 0.4, "kd": 0.004}, version="v1.14", rate_k=2.0)
    {'MC_PITCHRATE_P': 0.1, 'MC_PITCHRATE_I': 0.2, 'MC_PITCHRATE_D': 0.002, 'MC_PITCHRATE_K': 2.0}
    >>> px4.parameters("x-velocity", {"kp": -0.1, "ki": -0.02, "kd": 0.0}, version="v1.14", units="pitch")
    {'MPC_XY_VEL_P_ACC': 0.980665, 'MPC_XY_VEL_I_ACC': 0.196133, 'MPC_XY_VEL_D_ACC': -0.0}
    """
    v = parse_version(version)
    axis, kind = _split_loop(loop)
    names = _names(loop, v)
    unknown = sorted(set(gains) - set(names))
    if unknown:
        extra = " (PX4's velocity loop has no feed-forward gain)" if "kff" in unknown and kind == "velocity" else ""
        raise TuningInputError(f"gains {unknown} do not exist for loop {loop!r}{extra}; expected {sorted(names)}")
    for g, value in gains.items():
        if not np.isfinite(value):
            raise TuningInputError(f"gain {g} of loop {loop!r} is {value!r}")
    out: dict[str, float] = {}
    if kind == "rate":
        if not (np.isfinite(rate_k) and rate_k > 0):
            raise TuningInputError(f"rate_k must be > 0, got {rate_k!r}")
        if not _has_rate_k(v) and rate_k != 1.0:
            raise TuningInputError(f"PX4 {'.'.join(map(str, v))} has no MC_*RATE_K: rate_k must be 1, got {rate_k}")
        for g in ("kp", "ki", "kd", "kff"):
            if g in gains:
                out[names[g]] = float(gains[g]) if g == "kff" else float(gains[g]) / rate_k
        if _has_rate_k(v):
            out[f"MC_{_AXIS_RATE[axis]}RATE_K"] = float(rate_k)
        return out
    scale = _velocity_scale(axis, units, v, hover_thrust) if kind == "velocity" else 1.0
    for g, name in names.items():
        if g in gains:
            out[name] = _round(scale * float(gains[g]))
    return out


def gains_from_parameters(
    loop: str,
    params: Mapping[str, float],
    *,
    version: str | int | Sequence[int],
    units: str = "acceleration",
    hover_thrust: float = 0.5,
) -> dict[str, float]:
    """Inverse of :func:`parameters`: the effective gains a parameter set flies.

    Rate loops read ``MC_*RATE_K`` (1 when absent) and return K·P, K·I, K·D and FF.

    Examples
    --------
    >>> from tuning import px4
    >>> p = {"MC_PITCHRATE_P": 0.1, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.002, "MC_PITCHRATE_K": 2.0}
    >>> px4.gains_from_parameters("pitch-rate", p, version="v1.14")
    {'kp': 0.2, 'ki': 0.4, 'kd': 0.004}
    """
    v = parse_version(version)
    axis, kind = _split_loop(loop)
    names = _names(loop, v)
    out: dict[str, float] = {}
    if kind == "rate":
        k = float(params.get(f"MC_{_AXIS_RATE[axis]}RATE_K", 1.0))
        for g in ("kp", "ki", "kd", "kff"):
            if names[g] in params:
                out[g] = float(params[names[g]]) if g == "kff" else _round(k * float(params[names[g]]))
        return out
    scale = _velocity_scale(axis, units, v, hover_thrust) if kind == "velocity" else 1.0
    for g, name in names.items():
        if name in params:
            out[g] = _round(float(params[name]) / scale)
    return out


def _round(x: float) -> float:
    # Strip the last-bit noise of unit conversions (15 significant digits) so round trips compare equal.
    return float(f"{x:.15g}")


def _scalar(x):
    a = np.asarray(x)
    return float(a) if a.ndim == 0 else a
