"""The ArduPilot message map: from DataFlash messages to the lake's canonical channel groups.

The groups and columns are the PX4 map's (:mod:`ingest.topics`, ARCHITECTURE.md's table): one
schema for analysts and tuning whichever autopilot flew. Units come from the log's own FMTU/UNIT
metadata where it has them, else from ArduPilot's documented ones (``RATE`` in deg/s, ``ATT`` in
degrees, ``IMU`` in rad/s). Frames need no change: ArduPilot's body frame is FRD and its
world frame NED, as PX4's.

Two groups only ArduPilot logs have: ``system_id`` (SYSTEMID's injected chirp ``SIDD.Targ``, in
the column of the axis and place ``SID_AXIS`` says: ``rate_sp_x/y/z`` [rad/s] for the rate
target, ``tau_x/y/z`` [normalised] for the mixer, ``roll_sp``/``pitch_sp`` [rad] for the
attitude target; plus ``f_hz``, the chirp's frequency, and ``axis``), and ``flight_mode``
(``mode``: ArduCopter's mode number, 25 SYSTEMID; ``reason``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RULES", "SID_COLUMNS", "MessageRule", "canonical_groups", "rate_unit_from_gyro", "system_id_group", "to_si"]


@dataclass(frozen=True)
class MessageRule:
    """One way a DataFlash message fills a canonical group.

    ``columns`` maps canonical columns to the message's; ``unit`` is ArduPilot's documented
    unit of those columns, used when the log carries no FMTU for them; ``euler`` makes the
    group's quaternion from roll, pitch, yaw (with ``suffix``); ``instance`` picks one instance
    of an instanced message (IMU 0).
    """

    group: str
    message: str
    columns: dict[str, str]
    unit: str = ""
    euler: bool = False
    suffix: str = ""
    instance: int | None = None
    generations: str = ""


RULES: tuple[MessageRule, ...] = (
    MessageRule("angular_velocity", "RATE", {"p": "R", "q": "P", "r": "Y"}, "deg/s", generations="Copter 3.6+"),
    MessageRule(
        "angular_velocity",
        "IMU",
        {"p": "GyrX", "q": "GyrY", "r": "GyrZ"},
        "rad/s",
        instance=0,
        generations="all (at IMU logging rate: the rate loop's only with INS_LOG_BAT / IMU_FAST)",
    ),
    MessageRule("rates_setpoint", "RATE", {"p_sp": "RDes", "q_sp": "PDes", "r_sp": "YDes"}, "deg/s"),
    MessageRule("torque_setpoint", "RATE", {"tau_x": "ROut", "tau_y": "POut", "tau_z": "YOut"}, ""),
    # Copter 4.5+ logs the loop-rate attitude as ANG (ATTITUDE_FAST) and ATT at 10 Hz only: ANG first
    *(
        MessageRule(
            group,
            message,
            {a: f"{prefix}{a.title()}" for a in ("roll", "pitch", "yaw")},
            "deg",
            euler=True,
            suffix=suffix,
            generations=generations,
        )
        for group, prefix, suffix in (("attitude", "", ""), ("attitude_setpoint", "Des", "_sp"))
        for message, generations in (("ANG", "Copter 4.5+"), ("ATT", "all"))
    ),
)
_GROUPS = tuple(dict.fromkeys(r.group for r in RULES))
# SID_AXIS → (column of the system_id group, scale from SIDD.Targ's units to SI)
SID_COLUMNS: dict[int, tuple[str, float]] = {
    1: ("roll_sp", np.pi / 180), 2: ("pitch_sp", np.pi / 180), 4: ("roll_sp", np.pi / 180),
    5: ("pitch_sp", np.pi / 180), 3: ("yaw_rate_sp", np.pi / 180), 6: ("yaw_rate_sp", np.pi / 180),
    7: ("rate_sp_x", np.pi / 180), 8: ("rate_sp_y", np.pi / 180), 9: ("rate_sp_z", np.pi / 180),
    10: ("tau_x", 1.0), 11: ("tau_y", 1.0), 12: ("tau_z", 1.0), 13: ("thrust", 1.0),
}  # fmt: skip
# "degheading" is ArduPilot's unit of a heading in degrees, 0–360 (FMTU of ATT.Yaw and ANG.Yaw)
_SCALES = {"deg": np.pi / 180, "deg/s": np.pi / 180, "cdeg": np.pi / 18000, "cdeg/s": np.pi / 18000, "rad": 1.0,
           "rad/s": 1.0, "degheading": np.pi / 180, "cdegheading": np.pi / 18000, "": 1.0}  # fmt: skip
# RATE's angular columns; a log without FMTU has them checked against the IMU gyro (rate_unit_from_gyro)
_RATE_ANGULAR = ("RDes", "R", "PDes", "P", "YDes", "Y")


def to_si(values: np.ndarray, unit: str | None, documented: str) -> np.ndarray:
    """``values`` in SI (rad, rad/s, normalised), from the log's ``unit`` or else the ``documented`` one.

    Examples
    --------
    >>> import numpy as np
    >>> from ingest.ardupilot_messages import to_si
    >>> to_si(np.array([180.0]), "deg/s", "deg/s"), to_si(np.array([1.0]), None, "rad/s")
    (array([3.14159265]), array([1.]))
    """
    unit = unit if unit else documented
    if unit not in _SCALES:
        raise ValueError(f"unit {unit!r} has no conversion to SI here")
    return np.asarray(values, dtype=float) * _SCALES[unit]


def canonical_groups(
    tables: dict[tuple[str, int | None], dict[str, np.ndarray]],
    units: dict[str, dict[str, str]],
    warnings: list[str] | None = None,
) -> dict[str, tuple[str, dict[str, np.ndarray]]]:
    """{group: (the message it came from, its SI columns with ``timestamp_us``)}: the first rule of each
    group whose message the log has, with every column the rule needs.

    A column whose logged unit has no conversion here (a damaged UNIT/MULT record) leaves its rule out,
    said in ``warnings``: a value in an unknown unit is never taken for SI.
    """
    out: dict[str, tuple[str, dict[str, np.ndarray]]] = {}
    units = _with_rate_unit(tables, units, warnings if warnings is not None else [])
    for group in _GROUPS:
        for rule in (r for r in RULES if r.group == group):
            table = tables.get((rule.message, rule.instance))
            if table is None and rule.instance == 0:
                table = tables.get((rule.message, None))  # older firmware: one IMU message, no instance field
            if table is None or not all(c in table for c in rule.columns.values()):
                continue
            logged = units.get(rule.message, {})
            if "unknown" in (logged.get(c) for c in rule.columns.values()):
                continue  # said once, where the unit was judged
            try:
                columns = {k: to_si(table[c], logged.get(c), rule.unit) for k, c in rule.columns.items()}
            except ValueError as exc:
                if warnings is not None:
                    warnings.append(f"{rule.message} → {group} left out: {exc} (the log's unit metadata is damaged)")
                continue
            if rule.euler:
                columns = _with_quaternion(columns, rule.suffix)
            out[group] = (rule.message, {"timestamp_us": table["timestamp_us"], **columns})
            break
    return out


def rate_unit_from_gyro(
    rate: dict[str, np.ndarray], imu: dict[str, np.ndarray] | None
) -> tuple[str | None, float | None]:
    """The unit RATE's angular columns are in, judged against the IMU gyro [rad/s]: (unit, the scale measured).

    ArduCopter documents RATE in deg/s, but some builds logged centidegrees/s (a 3.4-dev build:
    RATE.R = 100 × the gyro in deg/s). The scale is the least-squares ratio of R, P and Y to the
    gyro in deg/s over their common times: about 1 is ``"deg/s"``, about 100 ``"cdeg/s"``;
    anything else, or an aircraft that never turned (gyro RMS under 1 deg/s), gives None.

    Examples
    --------
    >>> import numpy as np
    >>> from ingest.ardupilot_messages import rate_unit_from_gyro
    >>> t = np.arange(0, 10_000_000, 20_000)
    >>> gyro = 0.5 * np.sin(t / 3e5)
    >>> imu = {"timestamp_us": t, "GyrX": gyro, "GyrY": gyro, "GyrZ": 0 * gyro}
    >>> rate = {"timestamp_us": t, "R": 100 * np.degrees(gyro), "P": 100 * np.degrees(gyro), "Y": 0 * gyro}
    >>> unit, scale = rate_unit_from_gyro(rate, imu)
    >>> unit, round(scale)
    ('cdeg/s', 100)
    """
    if imu is None or not all(c in imu for c in ("GyrX", "GyrY", "GyrZ")) or not all(c in rate for c in "RPY"):
        return None, None
    t_imu, t_rate = np.asarray(imu["timestamp_us"], float), np.asarray(rate["timestamp_us"], float)
    if t_imu.size < 10 or t_rate.size < 10 or not np.all(np.diff(t_imu) >= 0):
        return None, None
    inside = (t_rate >= t_imu[0]) & (t_rate <= t_imu[-1])
    if inside.sum() < 10:
        return None, None
    gyro = np.concatenate([np.degrees(np.interp(t_rate[inside], t_imu, np.asarray(imu[c], float)))
                           for c in ("GyrX", "GyrY", "GyrZ")])  # fmt: skip
    logged = np.concatenate([np.asarray(rate[c], float)[inside] for c in "RPY"])
    if np.sqrt(np.mean(gyro**2)) < 1.0:
        return None, None
    scale = float(gyro @ logged / (gyro @ gyro))
    if 0.7 <= scale <= 1.4:
        return "deg/s", scale
    if 70 <= scale <= 140:
        return "cdeg/s", scale
    return None, scale


def _with_rate_unit(tables, units: dict[str, dict[str, str]], warnings: list[str]) -> dict[str, dict[str, str]]:
    """``units`` with RATE's angular unit settled against the gyro where the log's FMTU does not give it."""
    rate = tables.get(("RATE", None))
    if rate is None or any(units.get("RATE", {}).get(c) for c in _RATE_ANGULAR):
        return units
    imu = tables.get(("IMU", 0)) or tables.get(("IMU", None))
    unit, scale = rate_unit_from_gyro(rate, imu)
    if unit == "deg/s":
        return units
    if unit == "cdeg/s":
        warnings.append(
            f"RATE is logged in centidegrees/s on this firmware (RATE.R/P/Y = {scale:.1f} × the IMU gyro in deg/s; "
            "the log has no FMTU to say so): read as cdeg/s"
        )
    else:
        measured = f"{scale:.3g} ×" if scale is not None else "not comparable with"
        warnings.append(
            f"RATE's unit could not be settled: the log has no FMTU and RATE.R/P/Y is {measured} the IMU gyro in deg/s "
            "(deg/s would be 1, cdeg/s 100): RATE is left out"
        )
        unit = "unknown"
    return {**units, "RATE": {**units.get("RATE", {}), **dict.fromkeys(_RATE_ANGULAR, unit)}}


def _with_quaternion(euler: dict[str, np.ndarray], suffix: str) -> dict[str, np.ndarray]:
    """roll, pitch, yaw (ZYX, FRD in NED) with their quaternion, named as the group names them."""
    r, p, y = (euler[k] / 2 for k in ("roll", "pitch", "yaw"))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    q = {
        "qw": cr * cp * cy + sr * sp * sy,
        "qx": sr * cp * cy - cr * sp * sy,
        "qy": cr * sp * cy + sr * cp * sy,
        "qz": cr * cp * sy - sr * sp * cy,
    }
    yaw = np.angle(np.exp(1j * euler["yaw"]))  # ArduPilot logs 0..360°; the lake's yaw is in (−π, π]
    return {
        **{f"{k}{suffix}": v for k, v in q.items()},
        f"roll{suffix}": euler["roll"],
        f"pitch{suffix}": euler["pitch"],
        f"yaw{suffix}": yaw,
    }


def system_id_group(sidd: dict[str, np.ndarray], runs) -> dict[str, np.ndarray] | None:
    """SIDD's injection in SI, in the column of the SID_AXIS in force at each sample (0 in the others)."""
    if not sidd or "Targ" not in sidd:
        return None
    t = sidd["timestamp_us"]
    axis = np.zeros(t.size, dtype=np.int64)
    for run in runs:
        axis[(t >= run.start_us) & (t <= run.end_us)] = run.axis
    out: dict[str, np.ndarray] = {"timestamp_us": t, "axis": axis, "f_hz": np.asarray(sidd.get("F", np.zeros(t.size)))}
    for value in sorted(set(axis.tolist()) - {0}):
        if value not in SID_COLUMNS:
            continue
        column, scale = SID_COLUMNS[value]
        out.setdefault(column, np.zeros(t.size))
        inside = axis == value
        out[column][inside] = np.asarray(sidd["Targ"], dtype=float)[inside] * scale
    return out
