"""A simulated flight written as the files a real one leaves: a PX4 v1.15-style ULog and a mocap MCAP bag."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .flight import Flight, simulate_flight
from .mcap_writer import write_pose_bag
from .scenarios import Scenario
from .ulog_writer import Topic, write_ulog

__all__ = ["SimulatedLogs", "write_flight_ulog", "write_mocap_bag", "write_scenario"]

_U64, _F = "uint64_t", "float"
VERSION_1_15 = (1 << 24) | (15 << 16) | (0 << 8) | 255  # ver_sw_release of v1.15.0, release build
_GYRO_LATENCY_US = 150  # vehicle_angular_velocity is published this long after its gyro sample


@dataclass(frozen=True)
class SimulatedLogs:
    """What :func:`write_scenario` wrote: the ULog, the mocap bag (or None) and the truth file."""

    ulog: Path
    mcap: Path | None
    truth: Path
    mocap_offset_s: float | None


def write_flight_ulog(
    flight: Flight,
    path: str | os.PathLike,
    *,
    sys_uuid: str | None = None,
    start_utc: datetime | None = None,
    profile: str = "high-rate",
) -> Path:
    """Write a flight as a PX4 v1.15-style ULog (checked by reading it back with pyulog in the tests).

    Topics: ``vehicle_angular_velocity`` (``xyz``, ``xyz_derivative``, ``timestamp_sample`` the
    gyro sample, published 150 µs later), ``vehicle_torque_setpoint`` and
    ``vehicle_thrust_setpoint`` (``timestamp_sample`` the gyro sample they answer),
    ``vehicle_rates_setpoint``, ``vehicle_attitude``, ``vehicle_attitude_setpoint`` (no Euler
    fields, as since v1.16), ``vehicle_local_position``, ``trajectory_setpoint`` (v1.14 layout),
    ``sensor_combined``, ``actuator_motors``, ``actuator_outputs`` and, for an excitation on the rate
    setpoint, PX4's autotuner's ``autotune_attitude_control_status`` (``rate_sp``, ``state``). Setpoints without a
    ``timestamp_sample`` are stamped with the control step's gyro sample time.

    ``profile="default"`` logs the rate-loop topics at about 50 Hz, as PX4's default
    ``SDLOG_PROFILE`` does (a log that cannot tune a rate loop); ``"high-rate"`` logs every
    sample. Info: ``ver_sw_release`` (v1.15.0), ``sys_uuid``, ``time_ref_utc``, ``sys_name``,
    ``ver_hw``; parameters: the flight's, with ``IMU_GYRO_RATEMAX`` = 1/Ts.
    """
    if profile not in ("high-rate", "default"):
        raise ValueError(f"profile {profile!r}: expected 'high-rate' or 'default'")
    s = flight.signals
    ts = flight.timestamp_us.astype(np.uint64)
    n = len(ts)
    step = 1 if profile == "high-rate" else max(1, round(0.02 / flight.sample_time))
    fast = slice(None, None, step)  # the rate-loop topics
    params = dict(flight.parameters)
    if profile == "default":
        params["SDLOG_PROFILE"] = 1

    def xyz(*names: str) -> np.ndarray:
        return np.column_stack([s[k] for k in names])

    zeros3 = np.zeros((n, 3))
    motors = _mix(s["tau_x"], s["tau_y"], s["tau_z"], -s["thrust_z"])
    accel = np.column_stack([s["ax"], s["ay"], s["az"] - 9.80665])
    topics = [
        Topic(
            "vehicle_angular_velocity",
            [(_U64, "timestamp"), (_U64, "timestamp_sample"), (_F, "xyz[3]"), (_F, "xyz_derivative[3]")],
            {
                "timestamp": ts[fast] + _GYRO_LATENCY_US,
                "timestamp_sample": ts[fast],
                "xyz": xyz("p", "q", "r")[fast],
                "xyz_derivative": xyz("p_dot", "q_dot", "r_dot")[fast],
            },
        ),
        Topic(
            "vehicle_torque_setpoint",
            [(_U64, "timestamp"), (_U64, "timestamp_sample"), (_F, "xyz[3]")],
            {
                "timestamp": ts[fast] + 2 * _GYRO_LATENCY_US,
                "timestamp_sample": ts[fast],
                "xyz": xyz("tau_x", "tau_y", "tau_z")[fast],
            },
        ),
        Topic(
            "vehicle_thrust_setpoint",
            [(_U64, "timestamp"), (_U64, "timestamp_sample"), (_F, "xyz[3]")],
            {
                "timestamp": ts[fast] + 2 * _GYRO_LATENCY_US,
                "timestamp_sample": ts[fast],
                "xyz": xyz("thrust_x", "thrust_y", "thrust_z")[fast],
            },
        ),
        Topic(
            "vehicle_rates_setpoint",
            [
                (_U64, "timestamp"),
                (_F, "roll"),
                (_F, "pitch"),
                (_F, "yaw"),
                (_F, "thrust_body[3]"),
                ("bool", "reset_integral"),
            ],
            {
                # published by mc_att_control after the previous tick's attitude estimate: the rate
                # controller at sample k uses the setpoint stamped a tick earlier, as PX4 stamps it
                "timestamp": ts[fast] - round(1e6 * flight.sample_time) + 2 * _GYRO_LATENCY_US + 100,
                "roll": s["p_sp"][fast],
                "pitch": s["q_sp"][fast],
                "yaw": s["r_sp"][fast],
                "thrust_body": xyz("thrust_x", "thrust_y", "thrust_z")[fast],
                "reset_integral": np.zeros(len(ts[fast])),
            },
        ),
        Topic(
            "vehicle_attitude",
            [
                (_U64, "timestamp"),
                (_U64, "timestamp_sample"),
                (_F, "q[4]"),
                (_F, "delta_q_reset[4]"),
                ("uint8_t", "quat_reset_counter"),
            ],
            {
                "timestamp": ts[fast] + 100,
                "timestamp_sample": ts[fast],
                "q": xyz("qw", "qx", "qy", "qz")[fast],
                "delta_q_reset": np.zeros((len(ts[fast]), 4)),
                "quat_reset_counter": np.zeros(len(ts[fast])),
            },
        ),
        Topic(
            "vehicle_attitude_setpoint",
            [
                (_U64, "timestamp"),
                (_F, "yaw_sp_move_rate"),
                (_F, "q_d[4]"),
                (_F, "thrust_body[3]"),
                ("bool", "reset_integral"),
                ("bool", "fw_control_yaw_wheel"),
            ],
            {
                "timestamp": ts[fast],
                "yaw_sp_move_rate": np.zeros(len(ts[fast])),
                "q_d": xyz("qw_sp", "qx_sp", "qy_sp", "qz_sp")[fast],
                "thrust_body": xyz("thrust_x", "thrust_y", "thrust_z")[fast],
                "reset_integral": np.zeros(len(ts[fast])),
                "fw_control_yaw_wheel": np.zeros(len(ts[fast])),
            },
        ),
        Topic(
            "vehicle_local_position",
            [
                (_U64, "timestamp"),
                (_U64, "timestamp_sample"),
                ("bool", "xy_valid"),
                ("bool", "z_valid"),
                ("bool", "v_xy_valid"),
                ("bool", "v_z_valid"),
                (_F, "x"),
                (_F, "y"),
                (_F, "z"),
                (_F, "vx"),
                (_F, "vy"),
                (_F, "vz"),
                (_F, "ax"),
                (_F, "ay"),
                (_F, "az"),
                (_F, "heading"),
                (_F, "eph"),
                (_F, "epv"),
            ],
            {
                "timestamp": ts + 200,
                "timestamp_sample": ts,
                **{k: np.ones(n) for k in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid")},
                **{k: s[k] for k in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")},
                "heading": s["yaw"],
                "eph": np.full(n, 0.02),
                "epv": np.full(n, 0.03),
            },
        ),
        Topic(
            "trajectory_setpoint",
            [
                (_U64, "timestamp"),
                (_F, "position[3]"),
                (_F, "velocity[3]"),
                (_F, "acceleration[3]"),
                (_F, "jerk[3]"),
                (_F, "yaw"),
                (_F, "yawspeed"),
            ],
            {
                "timestamp": ts,
                "position": xyz("x_sp", "y_sp", "z_sp"),
                "velocity": xyz("vx_sp", "vy_sp", "vz_sp"),
                "acceleration": np.full((n, 3), np.nan),
                "jerk": zeros3,
                "yaw": np.zeros(n),
                "yawspeed": np.zeros(n),
            },
        ),
        Topic(
            "sensor_combined",
            [
                (_U64, "timestamp"),
                (_F, "gyro_rad[3]"),
                ("uint32_t", "gyro_integral_dt"),
                ("int32_t", "accelerometer_timestamp_relative"),
                (_F, "accelerometer_m_s2[3]"),
                ("uint32_t", "accelerometer_integral_dt"),
                ("uint8_t", "accelerometer_clipping"),
                ("uint8_t", "gyro_clipping"),
                ("uint8_t", "accel_calibration_count"),
                ("uint8_t", "gyro_calibration_count"),
            ],
            {
                "timestamp": ts,
                "gyro_rad": xyz("p", "q", "r"),
                "gyro_integral_dt": np.full(n, round(1e6 * flight.sample_time)),
                "accelerometer_timestamp_relative": np.zeros(n),
                "accelerometer_m_s2": accel,
                "accelerometer_integral_dt": np.full(n, round(1e6 * flight.sample_time)),
                **{
                    k: np.zeros(n)
                    for k in (
                        "accelerometer_clipping",
                        "gyro_clipping",
                        "accel_calibration_count",
                        "gyro_calibration_count",
                    )
                },
            },
        ),
        Topic(
            "actuator_motors",
            [(_U64, "timestamp"), (_U64, "timestamp_sample"), ("uint16_t", "reversible_flags"), (_F, "control[12]")],
            {
                "timestamp": ts + 2 * _GYRO_LATENCY_US + 50,
                "timestamp_sample": ts,
                "reversible_flags": np.zeros(n),
                "control": np.column_stack([motors, np.full((n, 8), np.nan)]),
            },
        ),
        Topic(
            "actuator_outputs",
            [(_U64, "timestamp"), ("uint32_t", "noutputs"), (_F, "output[16]")],
            {
                "timestamp": ts + 2 * _GYRO_LATENCY_US + 80,
                "noutputs": np.full(n, 4),
                "output": np.column_stack([1000.0 + 1000.0 * motors, np.zeros((n, 12))]),
            },
        ),
    ]
    if flight.scenario.excitation_at == "rate_setpoint":
        # PX4's autotuner (v1.13+) publishes the excitation it adds to the rate setpoint, and its state
        # (STATE_PITCH = 4) while it excites the pitch axis; PX4 logs that status at 10 Hz whatever the
        # profile (as its SIH log shows), so the excitation itself must be recovered from the setpoints
        exciting = s["excitation"] != 0.0
        active = np.zeros(n, bool)
        a, b = (round(x / flight.sample_time) for x in flight.excitation_window)
        active[a:b] = True
        slow = np.arange(0, n, max(1, round(0.1 / flight.sample_time)))
        topics.append(
            Topic(
                "autotune_attitude_control_status",
                [(_U64, "timestamp"), (_F, "rate_sp[3]"), (_F, "att_p"), ("uint8_t", "state")],
                {
                    "timestamp": ts[slow],
                    "rate_sp": np.column_stack(
                        [np.zeros(slow.size), np.where(exciting, s["excitation"], 0.0)[slow], np.zeros(slow.size)]
                    ),
                    "att_p": np.full(slow.size, float(flight.parameters["MC_PITCH_P"])),
                    "state": np.where(active, 4, 0)[slow],
                },
            )
        )
    start = start_utc or datetime(2026, 6, 1, 12, 0, tzinfo=UTC)
    uuid = sys_uuid or f"{0xDD7E0000 + flight.seed:024x}"
    info = {
        "sys_name": "PX4",
        "ver_hw": "DDTUNE_SIM",
        "ver_sw": "v1.15.0-ddtune-sim",
        "ver_sw_release": ("uint32_t", VERSION_1_15),
        "sys_uuid": uuid,
        "sys_toolchain": "ddtune simulate",
        "time_ref_utc": ("int32_t", int(start.timestamp())),
    }
    messages = [
        (int(ts[0]), "info", f"[ddtune] simulated scenario {flight.scenario.name}, seed {flight.seed}"),
        (int(ts[0] + round(1e6 * flight.excitation_window[0])), "info", "[ddtune] excitation on"),
        (int(ts[0] + round(1e6 * flight.excitation_window[1])), "info", "[ddtune] excitation off"),
    ]
    return write_ulog(path, topics, info=info, parameters=params, messages=messages, start_us=int(ts[0]))


def write_mocap_bag(
    flight: Flight,
    path: str | os.PathLike,
    *,
    offset_s: float = 0.0373,
    rate: float = 120.0,
    clock_epoch_s: float = 1_780_000_000.0,
    position_noise: float = 0.0002,
) -> tuple[Path, float]:
    """Record the flight with a 120 Hz motion-capture system into a ROS 2 bag; returns (path, offset).

    Poses are ``geometry_msgs/PoseStamped`` in ENU / FLU (a ROS mocap node's frames) on the
    mocap system's own clock (Unix time around ``clock_epoch_s``), and the recording starts
    ``offset_s`` after the flight log's first sample. The returned offset is the truth for
    alignment: ``t_log = t_mocap + offset`` in the lake's ``t`` of the two logs.
    """
    s = flight.signals
    t = flight.t
    first = offset_s
    times = first + np.arange(int(np.floor((t[-1] - 0.1 - first) * rate)) + 1) / rate  # log-clock seconds
    rng = np.random.default_rng(flight.seed + 1)
    # The physical attitude the cameras see: the gyro samples the instantaneous rate, so the angle is
    # its trapezoidal integral. (The log's estimate integrates forward, Ts/(z−1) as the thesis models the
    # outer plant, which puts each rate half a sample early against the motion — 2 ms at 250 Hz.)
    w_true = s["q_true"]
    steps = 0.5 * (w_true[1:] + w_true[:-1]) * flight.sample_time
    physical = s["pitch_true"][0] + np.concatenate([[0.0], np.cumsum(steps)])
    pitch = np.interp(times, t, physical)
    ned = np.column_stack([np.interp(times, t, s[k]) for k in ("x", "y", "z")])
    ned += position_noise * rng.standard_normal(ned.shape)
    q_ned = np.column_stack([np.cos(pitch / 2), np.zeros_like(pitch), np.sin(pitch / 2), np.zeros_like(pitch)])
    enu = ned[:, [1, 0, 2]] * [1.0, 1.0, -1.0]
    # NED/FRD ↔ ENU/FLU on quaternions is (w, x, y, z) → (w+z, x+y, x−y, w−z)/√2, its own inverse
    w, x, y, z = q_ned.T
    q_enu = np.column_stack([w + z, x + y, x - y, w - z]) / np.sqrt(2.0)
    stamps = np.round((clock_epoch_s + np.arange(len(times)) / rate) * 1e9).astype(np.int64)
    return write_pose_bag(path, stamps, enu, q_enu, chunk_size=16 * 1024), float(first)


def write_scenario(
    scenario: str | Scenario,
    out_dir: str | os.PathLike,
    *,
    seed: int = 0,
    duration: float | None = None,
    profile: str = "high-rate",
    offset_s: float = 0.0373,
    sys_uuid: str | None = None,
    start_utc: datetime | None = None,
    **flight_options,
) -> SimulatedLogs:
    """Simulate a scenario and write ``<scenario>.ulg``, ``<scenario>.mcap`` (mocap scenarios) and ``.truth.json``.

    The truth file holds what ingest and tuning should recover: the scenario, the plant
    (numerator and denominator), the parameters in force, the excitation window in the log's
    seconds, and the mocap clock offset. ``sys_uuid`` and ``start_utc`` go into the ULog's info
    (default: derived from the seed, and 2026-06-01 12:00 UTC).
    """
    flight = simulate_flight(scenario, seed=seed, duration=duration, **flight_options)
    scenario = flight.scenario.name
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ulog = write_flight_ulog(flight, out / f"{scenario}.ulg", profile=profile, sys_uuid=sys_uuid, start_utc=start_utc)
    bag, offset = (None, None)
    if flight.scenario.mocap:
        bag, offset = write_mocap_bag(flight, out / f"{scenario}.mcap", offset_s=offset_s)
    truth = {
        "scenario": scenario,
        "description": flight.scenario.description,
        "loop": flight.scenario.loop,
        "kind": flight.scenario.kind,
        "seed": seed,
        "sample_time": flight.sample_time,
        "excitation_window": list(flight.excitation_window),
        "plant": {
            "num": np.squeeze(flight.plant.num[0][0]).tolist(),
            "den": np.squeeze(flight.plant.den[0][0]).tolist(),
            "dt": flight.plant.dt,
        },
        "parameters": flight.parameters,
        "drag": flight.drag,
        "attitude": flight.attitude,
        "mocap_offset_s": offset,
        "profile": profile,
        "files": {"ulog": ulog.name, "mcap": bag.name if bag else None},
    }
    path = out / f"{scenario}.truth.json"
    path.write_text(json.dumps(truth, indent=2, sort_keys=True), encoding="utf-8")
    return SimulatedLogs(ulog, bag, path, offset)


def _mix(tau_x: np.ndarray, tau_y: np.ndarray, tau_z: np.ndarray, thrust: np.ndarray) -> np.ndarray:
    """Quad-X motor commands (PX4 motor order 1 front-right, 2 rear-left, 3 front-left, 4 rear-right)."""
    signs = np.array([[-1, 1, 1], [1, -1, 1], [1, 1, -1], [-1, -1, -1]], float)
    m = thrust[:, None] + 0.25 * np.column_stack([tau_x, tau_y, tau_z]) @ signs.T
    return np.clip(m, 0.0, 1.0)
