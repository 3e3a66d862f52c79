"""Synthetic ArduCopter SYSTEMID flights written as DataFlash logs: plant (6.5) flown by AC_PID, with a chirp.

The pitch axis is simulated sample by sample at ``SCHED_LOOP_RATE`` = 250 Hz (plant (6.5) was
identified at 4 ms): torque → pitch rate through the plant, the angle through the ZOH
integrator, the estimator's angle the integral of the measured rate pulled weakly toward the
true one (as EKF3 behaves). The controllers are :mod:`tuning.ardupilot`'s: the angle P (the
square-root controller's linear region, no feed-forward, as SYSTEMID's recovery axes run), and
AC_PID with its target, error and derivative filters. SYSTEMID's chirp
(:func:`tuning.ardupilot.systemid_waveform`) enters where ``SID_AXIS`` says: the attitude target
(2), the rate target (8) or the mixer (11). Roll and yaw hover with gyro noise only.

The log holds what an ArduCopter 4.7 log of such a flight holds for ddtune (as its own SITL writes
it): FMT/FMTU/UNIT/MULT, the boot MSG lines (firmware, board id), PARM (every parameter at boot),
MODE changes, SIDS at the mode's start, SIDD, RATE and ANG every loop (``LOG_BITMASK`` with
ATTITUDE_FAST), ATT at 10 Hz, IMU at 50 Hz and GPS at 5 Hz (week and milliseconds: the log's UTC
time).
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path

import control
import numpy as np
from scipy import signal

from tuning import ardupilot, px4

from .dataflash_writer import DataFlashWriter, MessageType
from .scenarios import SYSTEMID_SCENARIOS

__all__ = ["ARDUCOPTER_PARAMETERS", "SYSTEMID_SCENARIOS", "write_systemid_log"]

BOOT_US = 20_000_000
_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
_LEAP_SECONDS = 18  # GPS − UTC since 2017

# ArduCopter 4.5 defaults, except the pitch rate gains: AC_PID's defaults (0.135, 0.135, 0.0036) oscillate
# on plant (6.5); these fly it with a 45° phase margin at 31 rad/s.
ARDUCOPTER_PARAMETERS: dict[str, float] = {
    "SCHED_LOOP_RATE": 250,
    "FRAME_CLASS": 1,
    "FRAME_TYPE": 1,
    "SYSID_THISMAV": 1,
    "LOG_BITMASK": 180222,
    "INS_GYRO_FILTER": 20,
    "ATC_RATE_FF_ENAB": 1,
    "MOT_THST_HOVER": 0.35,
    "ATC_RAT_RLL_P": 0.135, "ATC_RAT_RLL_I": 0.135, "ATC_RAT_RLL_D": 0.0036, "ATC_RAT_RLL_FF": 0.0,
    "ATC_RAT_RLL_IMAX": 0.5, "ATC_RAT_RLL_FLTT": 20.0, "ATC_RAT_RLL_FLTE": 0.0, "ATC_RAT_RLL_FLTD": 20.0,
    "ATC_RAT_PIT_P": 0.05, "ATC_RAT_PIT_I": 0.1, "ATC_RAT_PIT_D": 0.001, "ATC_RAT_PIT_FF": 0.0,
    "ATC_RAT_PIT_IMAX": 0.5, "ATC_RAT_PIT_FLTT": 20.0, "ATC_RAT_PIT_FLTE": 0.0, "ATC_RAT_PIT_FLTD": 20.0,
    "ATC_RAT_YAW_P": 0.18, "ATC_RAT_YAW_I": 0.018, "ATC_RAT_YAW_D": 0.0, "ATC_RAT_YAW_FF": 0.0,
    "ATC_RAT_YAW_IMAX": 0.5, "ATC_RAT_YAW_FLTT": 20.0, "ATC_RAT_YAW_FLTE": 2.5, "ATC_RAT_YAW_FLTD": 0.0,
    "ATC_ANG_RLL_P": 4.5, "ATC_ANG_PIT_P": 4.5, "ATC_ANG_YAW_P": 4.5,
    "SID_AXIS": 0, "SID_MAGNITUDE": 15.0, "SID_F_START_HZ": 0.2, "SID_F_STOP_HZ": 40.0, "SID_T_FADE_IN": 5.0,
    "SID_T_REC": 70.0, "SID_T_FADE_OUT": 2.0,
}  # fmt: skip


_MESSAGES = (
    MessageType("PARM", "QNf", ("TimeUS", "Name", "Value"), "s--", "F--"),
    MessageType("MSG", "QZ", ("TimeUS", "Message"), "s-", "F-"),
    MessageType("MODE", "QMBB", ("TimeUS", "Mode", "ModeNum", "Rsn"), "s---", "F---"),
    MessageType(
        "SIDS",
        "QBfffffff",
        ("TimeUS", "Ax", "Mag", "FSt", "FSp", "TFin", "TC", "TR", "TFout"),
        "s--ssssss",
        "F--------",
    ),
    MessageType(
        "SIDD",
        "Qfffffffff",
        ("TimeUS", "Time", "Targ", "F", "Gx", "Gy", "Gz", "Ax", "Ay", "Az"),
        "ss-zkkkooo",
        "F---------",
    ),
    MessageType(
        "RATE",
        "Qffffffffffff",
        ("TimeUS", "RDes", "R", "ROut", "PDes", "P", "POut", "YDes", "Y", "YOut", "ADes", "A", "AOut"),
        "skk-kk-kk-oo-",
        "F?????????BB-",
    ),
    # Copter 4.5+ logs the loop-rate attitude as ANG (ATTITUDE_FAST) and ATT at 10 Hz, as 4.7's SITL does
    MessageType(
        "ANG",
        "Qfffffff",
        ("TimeUS", "DesRoll", "Roll", "DesPitch", "Pitch", "DesYaw", "Yaw", "Dt"),
        "sddddhhs",
        "F-------",
    ),
    MessageType(
        "ATT",
        "QffffffB",
        ("TimeUS", "DesRoll", "Roll", "DesPitch", "Pitch", "DesYaw", "Yaw", "AEKF"),
        "sddddhh-",
        "F-------",
    ),
    MessageType("IMU", "QBffffff", ("TimeUS", "I", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"), "s#EEEooo"),
    MessageType(
        "GPS",
        "QBBIHBcLLeffff",
        ("TimeUS", "I", "Status", "GMS", "GWk", "NSats", "HDop", "Lat", "Lng", "Alt", "Spd", "GCrs", "VZ", "Yaw"),
        "s#---SmDUmnhnh",
        "F-----BGGB000-",
    ),
)
_ALT_HOLD, _SYSTEMID = 2, 25
_FIRMWARE = {"4.7": b"ArduCopter V4.7.0-dev (90700977)", "4.4": b"ArduCopter V4.4.4 (52b2fc7e)"}


def write_systemid_log(
    scenario: str,
    out_dir: str | os.PathLike,
    *,
    seed: int = 0,
    parameters: dict[str, float] | None = None,
    gyro_noise: float = 0.003,
    disturbance: float = 0.005,
    lead: float = 3.0,
    board_id: str | None = None,
    start_utc: datetime | None = None,
    truncate_to: int | None = None,
    runs: int = 1,
    layout: str = "4.7",
    plant: control.TransferFunction | None = None,
) -> tuple[Path, Path]:
    """Fly a SYSTEMID scenario and write ``<scenario>.bin`` and ``<scenario>.truth.json``; returns both paths.

    ``parameters`` override :data:`ARDUCOPTER_PARAMETERS` (the chirp's ``SID_*`` included);
    ``disturbance`` is the standard deviation of white torque noise at the plant input
    (turbulence, rotors), ``gyro_noise`` the gyro's [rad/s]. ``board_id`` is the board's 96-bit UID as
    24 hex digits (default: from the seed); ``start_utc`` the GPS time of the first sample;
    ``truncate_to`` cuts the file to that many bytes (a log whose battery died); ``runs`` engages
    SYSTEMID that many times in the flight, ``lead`` seconds of ALT_HOLD between them.

    ``layout`` "4.7" is ArduCopter 4.7's (its SITL's log, LOG_BITMASK 145407): RATE, ANG and SIDD
    every loop, ATT at 10 Hz, IMU at 50 Hz; "4.4" is the older one, ATT every loop and no ANG.
    ``plant`` is the torque → pitch-rate plant at the loop's rate (default plant (6.5)); a zoo
    aircraft's (:mod:`simulate.zoo`) with its ``ardupilot_parameters``.
    """
    if layout not in ("4.7", "4.4"):
        raise ValueError(f"layout must be '4.7' or '4.4', got {layout!r}")
    sc = SYSTEMID_SCENARIOS[scenario]
    params = {**ARDUCOPTER_PARAMETERS, **(parameters or {})}
    if sc.sid_axis:
        params["SID_AXIS"] = sc.sid_axis
        if "SID_MAGNITUDE" not in (parameters or {}):
            params["SID_MAGNITUDE"] = sc.magnitude
    Ts = ardupilot.loop_sample_time(params)
    G = px4.thesis_pitch_plant(Ts) if plant is None else plant
    if not np.isclose(float(G.dt), Ts):
        raise ValueError(f"the plant's dt {G.dt} is not the loop's {Ts} s (SCHED_LOOP_RATE)")
    rng = np.random.default_rng(seed)
    t_rec = float(params["SID_T_REC"])
    chirp_span = t_rec + ardupilot.SYSTEM_ID_DELAY + 1.0 if sc.sid_axis else 10.0
    n_lead = round(lead / Ts)
    n_mode = round(chirp_span / Ts)
    engagements = max(1, int(runs)) if sc.sid_axis else 1
    n = (engagements + 1) * n_lead + engagements * n_mode
    entries = [n_lead + j * (n_lead + n_mode) for j in range(engagements)]
    k_all = np.arange(n)
    waveform_time = np.zeros(n)
    for entry in entries:
        inside = (k_all >= entry) & (k_all < entry + n_mode)
        waveform_time[inside] = (k_all[inside] - entry + 1) * Ts
    chirp = np.zeros(n)
    freq = np.full(n, float(params["SID_F_START_HZ"]))
    if sc.sid_axis:
        inside = waveform_time > 0
        chirp[inside], freq[inside] = ardupilot.systemid_waveform(
            waveform_time[inside] - ardupilot.SYSTEM_ID_DELAY,
            float(params["SID_MAGNITUDE"]),
            float(params["SID_F_START_HZ"]),
            float(params["SID_F_STOP_HZ"]),
            float(params["SID_T_FADE_IN"]),
            t_rec,
            float(params["SID_T_FADE_OUT"]),
        )
    where = ardupilot.SID_AXES[sc.sid_axis].where if sc.sid_axis else None
    flight = _fly_pitch(G, params, chirp, where, rng, gyro_noise, disturbance)
    quiet = {axis: _hover_axis(axis, params, Ts, rng, gyro_noise, n) for axis in ("roll", "yaw")}

    times = BOOT_US + np.round(np.arange(n) * Ts * 1e6).astype(np.int64)
    w = DataFlashWriter()
    for m in _MESSAGES:
        w.define(m)
    uid = (board_id or rng.bytes(12).hex()).upper()
    boot = int(times[0])
    w.add(
        "MSG",
        [boot] * 4,
        [_FIRMWARE[layout], b"ChibiOS: 6d2a5d1e", f"CubeOrange {uid[:8]} {uid[8:16]} {uid[16:]}".encode(),
         b"Frame: QUAD/X"],
    )  # fmt: skip
    names = sorted(params)
    w.add("PARM", np.full(len(names), boot), [p.encode() for p in names], [float(params[p]) for p in names])
    mode_times, modes = [int(times[0])], [_ALT_HOLD]
    if sc.sid_axis:
        for entry in entries:
            mode_times += [int(times[entry]), int(times[entry + n_mode])]
            modes += [_SYSTEMID, _ALT_HOLD]
    w.add("MODE", mode_times, modes, modes, [1] * len(modes))
    if sc.sid_axis:
        tc = 2.0 / float(params["SID_F_START_HZ"])
        m = len(entries)
        w.add(
            "SIDS", [int(times[e]) for e in entries], [sc.sid_axis] * m, [params["SID_MAGNITUDE"]] * m,
            [params["SID_F_START_HZ"]] * m, [params["SID_F_STOP_HZ"]] * m, [params["SID_T_FADE_IN"]] * m, [tc] * m,
            [t_rec] * m, [params["SID_T_FADE_OUT"]] * m,
        )  # fmt: skip
        k = np.flatnonzero(waveform_time > 0)
        gyro = np.degrees(flight["q_meas"][k])
        w.add(
            "SIDD", times[k], waveform_time[k], chirp[k], freq[k], np.degrees(quiet["roll"]["rate"][k]), gyro,
            np.degrees(quiet["yaw"]["rate"][k]), np.zeros(k.size), np.zeros(k.size), np.full(k.size, -9.80665),
        )  # fmt: skip
    zeros = np.zeros(n)
    w.add(
        "RATE", times, np.degrees(quiet["roll"]["target"]), np.degrees(quiet["roll"]["rate"]), quiet["roll"]["out"],
        np.degrees(flight["rate_target"]), np.degrees(flight["q_meas"]), flight["u"],
        np.degrees(quiet["yaw"]["target"]), np.degrees(quiet["yaw"]["rate"]), quiet["yaw"]["out"], zeros, zeros, zeros,
    )  # fmt: skip
    if layout == "4.7":
        w.add(
            "ANG", times, zeros, zeros, np.degrees(flight["theta_target"]), np.degrees(flight["theta_est"]), zeros,
            zeros, np.full(n, Ts),
        )  # fmt: skip
    # ATT at 10 Hz beside ANG, as Copter 4.5+ logs it; every loop before
    att = np.arange(0, n, max(1, round(0.1 / Ts))) if layout == "4.7" else np.arange(n)
    w.add(
        "ATT", times[att], zeros[att], zeros[att], np.degrees(flight["theta_target"][att]),
        np.degrees(flight["theta_est"][att]), zeros[att], zeros[att], np.full(att.size, 3),
    )  # fmt: skip
    imu = np.arange(0, n, max(1, round(0.02 / Ts)))
    w.add(
        "IMU", times[imu], np.zeros(imu.size), quiet["roll"]["rate"][imu], flight["q_meas"][imu],
        quiet["yaw"]["rate"][imu], np.zeros(imu.size), np.zeros(imu.size), np.full(imu.size, -9.80665),
    )  # fmt: skip
    start = start_utc or datetime(2026, 6, 1, 12, 0, tzinfo=UTC)
    gps = np.arange(0, n, max(1, round(0.2 / Ts)))
    gps_seconds = (start - _GPS_EPOCH).total_seconds() + _LEAP_SECONDS + gps * Ts
    week = (gps_seconds // (7 * 86400)).astype(int)
    ms = np.round((gps_seconds - week * 7 * 86400) * 1000).astype(np.int64)
    w.add(
        "GPS", times[gps], np.zeros(gps.size), np.full(gps.size, 6), ms, week, np.full(gps.size, 18),
        np.full(gps.size, 0.7), np.full(gps.size, 47.3977), np.full(gps.size, 8.5456), np.full(gps.size, 488.0),
        np.zeros(gps.size), np.zeros(gps.size), np.zeros(gps.size), np.zeros(gps.size),
    )  # fmt: skip
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{scenario}.bin"
    data = w.data()
    path.write_bytes(data if truncate_to is None else data[:truncate_to])
    windows = [
        [float(e * Ts + ardupilot.SYSTEM_ID_DELAY), float(e * Ts + ardupilot.SYSTEM_ID_DELAY + t_rec)] for e in entries
    ]
    window = windows[0] if sc.sid_axis else None
    truth = {
        "scenario": scenario,
        "description": sc.description,
        "autopilot": "ardupilot",
        "loop": sc.loop,
        "kind": sc.kind,
        "sid_axis": sc.sid_axis,
        "seed": seed,
        "sample_time": Ts,
        "excitation_window": window,
        "excitation_windows": windows if sc.sid_axis else [],
        "plant": {"num": np.squeeze(G.num[0][0]).tolist(), "den": np.squeeze(G.den[0][0]).tolist(), "dt": Ts},
        "parameters": params,
        "board_id": uid,
        "files": {"dataflash": path.name},
    }
    truth_path = out / f"{scenario}.truth.json"
    truth_path.write_text(json.dumps(truth, indent=2, sort_keys=True), encoding="utf-8")
    return path, truth_path


def _fly_pitch(G, params, chirp, where, rng, gyro_noise: float, disturbance: float) -> dict[str, np.ndarray]:
    """The pitch axis sample by sample: plant, estimator, angle P, AC_PID, the chirp where SID_AXIS puts it."""
    Ts = float(G.dt)
    n = chirp.size
    num = np.atleast_1d(np.squeeze(G.num[0][0])).astype(float)
    den = np.atleast_1d(np.squeeze(G.den[0][0])).astype(float)
    b = np.concatenate([np.zeros(len(den) - len(num)), num]) / den[0]
    a = den / den[0]
    gains = ardupilot.RateGains.from_parameters("pitch", params)
    angle_p = ardupilot.attitude_gain(params, "pitch")
    noise = gyro_noise * rng.standard_normal(n)
    torque_noise = disturbance * rng.standard_normal(n)
    u_hist = np.zeros(len(b))
    y_hist = np.zeros(len(a))
    state = ardupilot.RateState()
    theta = theta_est = 0.0
    correction = Ts / 2.0  # EKF3's weak pull of the angle toward the accelerometers' (2 s)
    out = {k: np.zeros(n) for k in ("q_meas", "u", "rate_target", "theta_target", "theta_est")}
    for k in range(n):
        y = float(b[1:] @ u_hist[:-1] - a[1:] @ y_hist[:-1])
        meas = y + noise[k]
        theta_target = np.radians(chirp[k]) if where == "attitude target" else 0.0
        rate_target = angle_p * (theta_target - theta_est)
        if where == "rate target":
            rate_target += np.radians(chirp[k])
        u, state = ardupilot.rate_step(state, rate_target, meas, gains, Ts)
        if where == "mixer":
            u += chirp[k]
        u = min(1.0, max(-1.0, u))
        out["q_meas"][k], out["u"][k], out["rate_target"][k] = meas, u, rate_target
        out["theta_target"][k], out["theta_est"][k] = theta_target, theta_est
        theta_est += Ts * meas + correction * (theta - theta_est)
        theta += Ts * y
        u_hist = np.roll(u_hist, 1)
        u_hist[0] = u + torque_noise[k]
        y_hist = np.roll(y_hist, 1)
        y_hist[0] = y
    return out


def _hover_axis(axis: str, params, Ts: float, rng, gyro_noise: float, n: int) -> dict[str, np.ndarray]:
    """A level axis: gyro noise, and AC_PID's answer to it on a zero target (the family's exact filter)."""
    rate = gyro_noise * rng.standard_normal(n)
    family = ardupilot.rate_family(axis, params, Ts)
    theta = ardupilot.RateGains.from_parameters(axis, params).theta(family.names)
    _, (num, den) = family.paths(theta)
    return {"rate": rate, "target": np.zeros(n), "out": -signal.lfilter(num, den, rate)}
