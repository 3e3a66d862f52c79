"""Synthetic flights: a plant model flown by PX4's control laws, sample by sample, with excitation and noise.

The pitch axis is simulated (roll and yaw stay level): torque → pitch rate through a discrete
plant (default the thesis's identified ANT-1 plant (6.5) at 4 ms), the ZOH integrator to the
pitch angle, and for the position scenario the first-principles longitudinal model of thesis
section 6.3.3, v̇ₓ = −g·tan θ − c·vₓ (c = 0 is the thesis's model; c > 0 adds linear drag).
The controllers are :mod:`tuning.px4`'s step laws: the attitude P law on quaternions and the
rate PID with its integrator clamp and D on the filtered derivative of the measured rate.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import control
import numpy as np
from scipy import signal

from tuning import px4

from .scenarios import SCENARIOS, Scenario

__all__ = ["SCENARIOS", "Flight", "Scenario", "prbs", "simulate_flight", "step_train"]

BOOT_US = 20_000_000  # the log starts 20 s after boot, as a real flight's would


# PX4 v1.15 defaults for a generic quad X and the thesis hover point (MPC_THR_HOVER 0.5), except the pitch
# gains: PX4's defaults (0.15, 0.2, 0.003; 6.5) and the thesis's table 6.8 gains both oscillate on plant (6.5)
# once D acts on the 30 Hz filtered derivative, so C_d here is a stable, conservative pitch tuning.
DEFAULT_PARAMETERS: dict[str, int | float] = {
    "SYS_AUTOSTART": 4001,
    "MAV_TYPE": 2,
    "CA_AIRFRAME": 0,
    "CA_ROTOR_COUNT": 4,
    "IMU_DGYRO_CUTOFF": 30.0,
    "IMU_GYRO_CUTOFF": 40.0,
    "SDLOG_PROFILE": 1 + 8 + 16,  # default + system identification + high rate
    "MC_ROLLRATE_P": 0.15,
    "MC_ROLLRATE_I": 0.2,
    "MC_ROLLRATE_D": 0.003,
    "MC_ROLLRATE_FF": 0.0,
    "MC_ROLLRATE_K": 1.0,
    "MC_PITCHRATE_P": 0.06,
    "MC_PITCHRATE_I": 0.08,
    "MC_PITCHRATE_D": 0.0015,
    "MC_PITCHRATE_FF": 0.0,
    "MC_PITCHRATE_K": 1.0,
    "MC_PR_INT_LIM": 0.3,
    "MC_YAWRATE_P": 0.2,
    "MC_YAWRATE_I": 0.1,
    "MC_YAWRATE_D": 0.0,
    "MC_YAWRATE_K": 1.0,
    "MC_ROLL_P": 6.5,
    "MC_PITCH_P": 5.0,
    "MC_YAW_P": 2.8,
    "MPC_XY_P": 0.95,
    "MPC_XY_VEL_P_ACC": 1.8,
    "MPC_XY_VEL_I_ACC": 0.4,
    "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_P": 1.0,
    "MPC_Z_VEL_P_ACC": 4.0,
    "MPC_Z_VEL_I_ACC": 2.0,
    "MPC_Z_VEL_D_ACC": 0.0,
    "MPC_THR_HOVER": 0.5,
}


@dataclass(frozen=True, eq=False)
class Flight:
    """A simulated flight on its simulation grid.

    Attributes
    ----------
    scenario : Scenario
    sample_time : float
        The simulation (and logging) period [s].
    timestamp_us : ndarray
        Sample times on the flight controller's clock (µs since boot).
    signals : dict
        Canonical channels as ARCHITECTURE.md names them (``q``, ``q_dot``, ``tau_y``,
        ``q_sp``, ``qw`` … ``qz``, ``qw_sp`` …, ``pitch``, ``pitch_sp``, ``x``, ``vx``, ``ax``,
        ``z``, ``thrust_z``, …) plus ``excitation``, ``q_true`` (the rate without noise) and
        ``pitch_true`` (the true angle; ``pitch`` is what the estimator reported).
    parameters : dict
        The parameters in force (what the log records).
    plant : control.TransferFunction
        The torque → rate plant that was flown.
    """

    scenario: Scenario
    sample_time: float
    timestamp_us: np.ndarray
    signals: dict[str, np.ndarray]
    parameters: dict[str, int | float]
    plant: control.TransferFunction
    seed: int = 0
    drag: float = 0.0
    duration: float = 0.0
    notes: dict[str, object] = field(default_factory=dict)
    attitude: str = "true"
    lead: float = 2.0

    @property
    def t(self) -> np.ndarray:
        """Seconds since the first sample."""
        return (self.timestamp_us - self.timestamp_us[0]) / 1e6

    @property
    def excitation_window(self) -> tuple[float, float]:
        """(start, end) of the excitation in seconds since the first sample."""
        return self.lead, self.lead + self.duration


def prbs(n: int, hold: int, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """A random binary sequence of ±``amplitude``, each level held ``hold`` samples (zero mean).

    Examples
    --------
    >>> import numpy as np
    >>> from simulate.flight import prbs
    >>> x = prbs(8, 2, 0.5, np.random.default_rng(0))
    >>> sorted(set(x.tolist())), len(x)
    ([-0.5, 0.5], 8)
    """
    levels = rng.choice([-1.0, 1.0], size=-(-n // max(hold, 1)))
    return amplitude * np.repeat(levels, max(hold, 1))[:n]


def step_train(n: int, hold: int, amplitude: float) -> np.ndarray:
    """PX4 autotune-style steps: +a, 0, −a, 0, … each held ``hold`` samples.

    Examples
    --------
    >>> from simulate.flight import step_train
    >>> step_train(8, 2, 1.0).tolist()
    [1.0, 1.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0]
    """
    pattern = np.repeat([1.0, 0.0, -1.0, 0.0], max(hold, 1))
    return amplitude * np.resize(pattern, n)


def simulate_flight(
    scenario: str | Scenario,
    *,
    plant: control.TransferFunction | None = None,
    duration: float | None = None,
    seed: int = 0,
    gyro_noise: float = 0.005,
    drag: float = 0.0,
    parameters: dict[str, int | float] | None = None,
    attitude: str | None = None,
    estimator_time_constant: float = 2.0,
    lead: float = 2.0,
) -> Flight:
    """Fly a scenario and return every channel on the simulation grid.

    Parameters
    ----------
    scenario : str or Scenario
        A key of :data:`SCENARIOS` or a custom :class:`Scenario`.
    plant : control.TransferFunction, optional
        Discrete, strictly proper torque → pitch-rate model; its ``dt`` is the simulation and
        logging period (``IMU_GYRO_RATEMAX`` = 1/dt). Default: thesis plant (6.5) at 4 ms.
    duration : float, optional
        Seconds of excitation (default the scenario's).
    seed : int
        Seeds the excitation and the noise.
    gyro_noise : float
        Standard deviation of the white gyro noise [rad/s].
    drag : float
        Linear drag coefficient c [1/s] of the longitudinal model (0: the thesis's model).
    parameters : dict, optional
        Overrides of :data:`DEFAULT_PARAMETERS` (e.g. other rate gains).
    attitude : {"estimator", "true"}, optional
        What the attitude controller sees and the log records as the pitch angle. ``"estimator"``
        (the default in flight) is how EKF2 behaves: the integral of the *measured* rate, gyro
        noise included, pulled toward the true angle with time constant
        ``estimator_time_constant`` seconds (the weak accelerometer correction), so the logged
        angle carries no noise of its own. ``"true"`` (the default on the test bed) is the ZOH
        integral of the true rate.
    estimator_time_constant : float
        Seconds of the estimator's correction toward the true angle.
    lead : float
        Seconds of hover logged before and after the excitation (0: the log is experiment from
        end to end, as a test bed's often is).

    Examples
    --------
    >>> from simulate.flight import simulate_flight
    >>> f = simulate_flight("testbed-open-loop", duration=1.0)
    >>> f.sample_time, f.parameters["IMU_GYRO_RATEMAX"], len(f.timestamp_us)
    (0.004, 250, 1250)
    """
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    attitude = attitude or ("estimator" if sc.controllers else "true")
    if attitude not in ("estimator", "true"):
        raise ValueError(f"attitude must be 'estimator' or 'true', got {attitude!r}")
    if not estimator_time_constant > 0:
        raise ValueError(f"estimator_time_constant must be > 0 seconds, got {estimator_time_constant!r}")
    G = px4.thesis_pitch_plant() if plant is None else plant
    Ts = float(G.dt)
    if not Ts or Ts <= 0:
        raise ValueError("the plant must be discrete (control.TransferFunction with dt > 0)")
    num = np.atleast_1d(np.squeeze(G.num[0][0])).astype(float)
    den = np.atleast_1d(np.squeeze(G.den[0][0])).astype(float)
    if len(num) >= len(den) and abs(num[0]) > 0:
        raise ValueError("the plant must be strictly proper (the rate cannot react to the torque of the same sample)")
    b = np.concatenate([np.zeros(len(den) - len(num)), num]) / den[0]
    a = den / den[0]
    params = {**DEFAULT_PARAMETERS, **(parameters or {}), "IMU_GYRO_RATEMAX": round(1.0 / Ts)}
    if sc.mocap:
        params["SDLOG_PROFILE"] = int(params["SDLOG_PROFILE"]) | 128
    rng = np.random.default_rng(seed)
    n_exc = round((sc.duration if duration is None else duration) / Ts)
    if lead < 0:
        raise ValueError(f"lead must be >= 0 seconds, got {lead!r}")
    lead_s, lead = lead, round(lead / Ts)
    n = n_exc + 2 * lead
    hold = max(1, round(sc.hold / Ts))
    shape = prbs(n_exc, hold, sc.amplitude, rng) if sc.signal == "prbs" else step_train(n_exc, hold, sc.amplitude)
    excitation = np.zeros(n)
    excitation[lead : lead + n_exc] = shape
    noise = gyro_noise * rng.standard_normal(n)

    gains = px4.RateGains.from_parameters("pitch", params)
    att_gains = (float(params["MC_ROLL_P"]), float(params["MC_PITCH_P"]), float(params["MC_YAW_P"]))
    # PX4 differentiates the filtered gyro and low-passes the derivative (2nd order) at IMU_DGYRO_CUTOFF.
    # (PX4 disables the filter for a cutoff at or above Nyquist: px4.d_term_cutoff is the one rule)
    cutoff = px4.d_term_cutoff(params, Ts)
    lp_b, lp_a = signal.butter(2, cutoff, fs=1.0 / Ts) if cutoff is not None else ([1.0], [1.0])
    g = px4.GRAVITY
    hover = float(params["MPC_THR_HOVER"])

    out = {
        k: np.zeros(n)
        for k in ("q", "q_true", "q_dot", "tau_y", "q_sp", "pitch", "pitch_true", "pitch_sp", "x", "vx", "ax")
    }
    u_hist = deque([0.0] * len(b), maxlen=len(b))  # u[k], u[k-1], ...
    y_hist = deque([0.0] * len(a), maxlen=len(a))  # y[k], y[k-1], ...
    d_in = deque([0.0, 0.0, 0.0], maxlen=3)
    d_out = deque([0.0, 0.0, 0.0], maxlen=3)
    state = px4.RateState()
    theta = vx = x = 0.0
    theta_est = 0.0
    correction = Ts / estimator_time_constant if attitude == "estimator" else 1.0
    prev_meas = 0.0
    saturated = 0
    for k in range(n):
        # plant output from past torques: y[k] = Σ b_j u[k−j] − Σ_{i≥1} a_i y[k−i]
        y = sum(b[j] * u_hist[j - 1] for j in range(1, len(b))) - sum(a[i] * y_hist[i - 1] for i in range(1, len(a)))
        meas = y + noise[k]
        d_raw = (meas - prev_meas) / Ts if k else 0.0
        prev_meas = meas
        d_in.appendleft(d_raw)
        q_dot = lp_b[0] * d_in[0] + lp_b[1] * d_in[1] + lp_b[2] * d_in[2] - lp_a[1] * d_out[0] - lp_a[2] * d_out[1]
        d_out.appendleft(q_dot)
        theta_sp = excitation[k] if sc.excitation_at == "pitch_setpoint" else 0.0 if sc.controllers else np.nan
        theta_seen = theta_est if attitude == "estimator" else theta
        if sc.controllers:
            q_now = (np.cos(theta_seen / 2), 0.0, np.sin(theta_seen / 2), 0.0)
            q_d = (np.cos(theta_sp / 2), 0.0, np.sin(theta_sp / 2), 0.0)
            rate_sp = float(px4.attitude_step(q_now, q_d, att_gains)[1])
            if sc.excitation_at == "rate_setpoint":
                rate_sp += excitation[k]
            tau, state = px4.rate_step(
                state,
                rate_sp,
                meas,
                q_dot,
                gains,
                Ts,
                saturated_positive=saturated > 0,
                saturated_negative=saturated < 0,
            )
            tau = float(tau)
        else:
            rate_sp, tau = np.nan, 0.0  # controllers off: no setpoint is published (the log's NaN)
        if sc.excitation_at == "torque":
            tau += excitation[k]
        saturated = 1 if tau >= 1.0 else -1 if tau <= -1.0 else 0  # the allocator's report, seen next step
        tau = min(1.0, max(-1.0, tau))
        ax = -g * np.tan(theta) - drag * vx if sc.controllers else 0.0  # a test bed does not translate
        for key, value in (
            ("q", meas),
            ("q_true", y),
            ("q_dot", q_dot),
            ("tau_y", tau),
            ("q_sp", rate_sp),
            ("pitch", theta_seen),
            ("pitch_true", theta),
            ("pitch_sp", theta_sp),
            ("x", x),
            ("vx", vx),
            ("ax", ax),
        ):
            out[key][k] = value
        # advance: the angle and the position integrate (ZOH, Ts/(z−1)); the plant takes this torque;
        # the estimate integrates the measured rate and is pulled weakly toward the true angle
        theta_est += Ts * meas + correction * (theta - theta_est)
        theta += Ts * y
        x += Ts * vx
        vx += Ts * ax
        u_hist.appendleft(tau)
        y_hist.appendleft(y)
    half, half_sp = out["pitch"] / 2, out["pitch_sp"] / 2
    zeros = np.zeros(n)
    # roll and yaw are held level: their gyros see noise only, and in flight their rate loops answer
    # it as PX4's would (same derivative filter), so a log's roll/yaw excitation ū is exactly zero
    quiet = {}
    for axis, axis_name in (("p", "roll"), ("r", "yaw")):
        rate = gyro_noise * rng.standard_normal(n)
        rate_dot = signal.lfilter(lp_b, lp_a, np.concatenate([[0.0], np.diff(rate)]) / Ts)
        if sc.controllers:
            law = px4.RateGains.from_parameters(axis_name, params)
            torque = -px4.reconstruct_excitation(zeros, zeros, rate, rate_dot, law, Ts)
        quiet[axis] = rate
        quiet[f"{axis}_dot"] = rate_dot
        quiet[f"tau_{'x' if axis == 'p' else 'z'}"] = torque if sc.controllers else zeros
        quiet[f"{axis}_sp"] = zeros if sc.controllers else np.full(n, np.nan)
    out.update(
        **quiet,
        qw=np.cos(half),
        qx=zeros,
        qy=np.sin(half),
        qz=zeros,
        qw_sp=np.cos(half_sp),
        qx_sp=zeros,
        qy_sp=np.sin(half_sp),
        qz_sp=zeros,
        roll=zeros,
        yaw=zeros,
        roll_sp=zeros,
        yaw_sp=zeros,
        y=zeros,
        z=np.full(n, -1.5),
        vy=zeros,
        vz=zeros,
        ay=zeros,
        az=zeros,
        x_sp=np.full(n, np.nan),
        y_sp=np.full(n, np.nan),
        z_sp=np.full(n, -1.5),
        vx_sp=np.full(n, np.nan),
        vy_sp=np.full(n, np.nan),
        vz_sp=zeros,
        thrust_x=zeros,
        thrust_y=zeros,
        thrust_z=np.full(n, -hover),
        excitation=excitation,
    )
    stamps = BOOT_US + np.round(np.arange(n) * Ts * 1e6).astype(np.int64)
    return Flight(sc, Ts, stamps, out, params, G, seed, drag, n_exc * Ts, attitude=attitude, lead=lead_s)
