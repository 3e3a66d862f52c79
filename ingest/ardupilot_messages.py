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

__all__ = ["RULES", "SID_COLUMNS", "MessageRule", "canonical_groups", "system_id_group", "to_si"]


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
    MessageRule("attitude", "ATT", {"roll": "Roll", "pitch": "Pitch", "yaw": "Yaw"}, "deg", euler=True),
    MessageRule(
        "attitude_setpoint",
        "ATT",
        {"roll": "DesRoll", "pitch": "DesPitch", "yaw": "DesYaw"},
        "deg",
        euler=True,
        suffix="_sp",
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
_SCALES = {"deg": np.pi / 180, "deg/s": np.pi / 180, "cdeg": np.pi / 18000, "cdeg/s": np.pi / 18000, "rad": 1.0,
           "rad/s": 1.0, "": 1.0}  # fmt: skip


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
    for group in _GROUPS:
        for rule in (r for r in RULES if r.group == group):
            table = tables.get((rule.message, rule.instance))
            if table is None or not all(c in table for c in rule.columns.values()):
                continue
            logged = units.get(rule.message, {})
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
