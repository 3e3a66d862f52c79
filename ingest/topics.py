"""The PX4 topic map: from (topic, fields a log has) to the lake's canonical channel groups.

ULog is self-describing, so every rule is keyed on the fields a log actually carries; the first
rule of a group whose topic and required fields are present wins. Columns follow ARCHITECTURE.md
(SI units; NED world, FRD body). Each rule documents the PX4 generations it covers (REFERENCES.md
section 2).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

from .frames import euler_from_quaternion, normalise_quaternion

__all__ = ["GROUPS", "RULES", "Rule", "map_topic", "rule_applies"]


@dataclass(frozen=True)
class Rule:
    """One way a topic fills a canonical group.

    Attributes
    ----------
    group, topic : str
        Canonical group and the ULog topic it comes from.
    columns : dict
        Canonical column → ULog field (required).
    optional : dict
        Canonical column → ULog field (or fields, the first present wins), taken when present.
    negate : tuple of str
        Columns whose sign flips (e.g. thrust positive up → NED z).
    quaternion : tuple of str, optional
        Four fields (w, x, y, z) turned into the group's quaternion and Euler columns.
    constants : dict
        Columns filled with one value (e.g. ``source``: the topic).
    generations : str
        Which PX4 versions log it this way.
    """

    group: str
    topic: str
    columns: dict[str, str] = field(default_factory=dict)
    optional: dict[str, str | tuple[str, ...]] = field(default_factory=dict)
    negate: tuple[str, ...] = ()
    quaternion: tuple[str, ...] | None = None
    suffix: str = ""
    constants: dict[str, object] = field(default_factory=dict)
    generations: str = ""


def _xyz(prefix: str, names: tuple[str, str, str]) -> dict[str, str]:
    return {n: f"{prefix}[{i}]" for i, n in enumerate(names)}


RULES: tuple[Rule, ...] = (
    Rule(
        "angular_velocity",
        "vehicle_angular_velocity",
        _xyz("xyz", ("p", "q", "r")),
        optional=_xyz("xyz_derivative", ("p_dot", "q_dot", "r_dot")),
        generations="v1.10+ (derivative v1.14+)",
    ),
    Rule(
        "angular_velocity",
        "vehicle_attitude",
        {"p": "rollspeed", "q": "pitchspeed", "r": "yawspeed"},
        generations="≤ v1.9",
    ),
    Rule(
        "angular_acceleration",
        "vehicle_angular_acceleration",
        _xyz("xyz", ("p_dot", "q_dot", "r_dot")),
        generations="v1.11–v1.13",
    ),
    Rule("torque_setpoint", "vehicle_torque_setpoint", _xyz("xyz", ("tau_x", "tau_y", "tau_z")), generations="v1.13+"),
    Rule("torque_setpoint", "actuator_controls_0", _xyz("control", ("tau_x", "tau_y", "tau_z")), generations="≤ v1.13"),
    Rule(
        "thrust_setpoint",
        "vehicle_thrust_setpoint",
        _xyz("xyz", ("thrust_x", "thrust_y", "thrust_z")),
        generations="v1.13+",
    ),
    Rule(
        "thrust_setpoint",
        "actuator_controls_0",
        {"thrust_z": "control[3]"},
        negate=("thrust_z",),
        generations="≤ v1.13 (thrust positive up, so NED z is its negative)",
    ),
    Rule(
        "rates_setpoint", "vehicle_rates_setpoint", {"p_sp": "roll", "q_sp": "pitch", "r_sp": "yaw"}, generations="all"
    ),
    Rule("attitude", "vehicle_attitude", quaternion=("q[0]", "q[1]", "q[2]", "q[3]"), generations="all"),
    Rule(
        "attitude_setpoint",
        "vehicle_attitude_setpoint",
        quaternion=("q_d[0]", "q_d[1]", "q_d[2]", "q_d[3]"),
        suffix="_sp",
        generations="all with q_d (Euler fields removed in v1.16)",
    ),
    Rule(
        "local_position",
        "vehicle_local_position",
        {"x": "x", "y": "y", "z": "z", "vx": "vx", "vy": "vy", "vz": "vz"},
        optional={"ax": "ax", "ay": "ay", "az": "az"},
        generations="all",
    ),
    Rule(
        "local_position_setpoint",
        "trajectory_setpoint",
        {**_xyz("position", ("x_sp", "y_sp", "z_sp")), **_xyz("velocity", ("vx_sp", "vy_sp", "vz_sp"))},
        optional=_xyz("acceleration", ("ax_sp", "ay_sp", "az_sp")),
        generations="v1.14+ layout",
    ),
    Rule(
        "local_position_setpoint",
        "vehicle_local_position_setpoint",
        {"x_sp": "x", "y_sp": "y", "z_sp": "z"},
        optional={
            "vx_sp": "vx",
            "vy_sp": "vy",
            "vz_sp": "vz",
            **_xyz("acceleration", ("ax_sp", "ay_sp", "az_sp")),
            "ax_sp": ("acceleration[0]", "acc_x"),
        },
        generations="≤ v1.13",
    ),
    Rule(
        "local_position_setpoint",
        "trajectory_setpoint",
        {"x_sp": "x", "y_sp": "y", "z_sp": "z"},
        optional={"vx_sp": "vx", "vy_sp": "vy", "vz_sp": "vz", **_xyz("acceleration", ("ax_sp", "ay_sp", "az_sp"))},
        generations="≤ v1.13 layout",
    ),
)

_ODOMETRY = ("vehicle_mocap_odometry", "vehicle_visual_odometry")
RULES += (
    tuple(
        Rule(
            "mocap_pose",
            topic,
            _xyz("position", ("x", "y", "z")),
            optional={"pose_frame": "pose_frame"},
            quaternion=("q[0]", "q[1]", "q[2]", "q[3]"),
            constants={"source": topic, "time_offset_s": 0.0},
            generations="v1.14+ layout: position[3], q[4], pose_frame (1 NED, 2 FRD)",
        )
        for topic in _ODOMETRY
    )
    + tuple(
        Rule(
            "mocap_pose",
            topic,
            {"x": "x", "y": "y", "z": "z"},
            quaternion=("q[0]", "q[1]", "q[2]", "q[3]"),
            constants={"source": topic, "time_offset_s": 0.0},
            generations="v1.10–v1.13 layout: x, y, z, q[4]",
        )
        for topic in _ODOMETRY
    )
    + (
        Rule(
            "mocap_pose",
            "att_pos_mocap",
            {"x": "x", "y": "y", "z": "z"},
            quaternion=("q[0]", "q[1]", "q[2]", "q[3]"),
            constants={"source": "att_pos_mocap", "time_offset_s": 0.0},
            generations="v1.8",
        ),
    )
)

RULES += (
    Rule(
        "autotune_status",
        "autotune_attitude_control_status",
        {"rate_sp_x": "rate_sp[0]", "rate_sp_y": "rate_sp[1]", "rate_sp_z": "rate_sp[2]", "state": "state"},
        # the gains it computed for the axis it last identified (P = kc, I = kc·ki, D = kc·kd)
        optional={"kc": "kc", "ki": "ki", "kd": "kd", "att_p": "att_p"},
        generations="v1.13+: the excitation mc_att_control adds to the rate setpoint while the autotuner runs "
        "(state's numbering changed when fixed-wing amplitude detection arrived: judge rate_sp, not state)",
    ),
)

GROUPS = tuple(dict.fromkeys(r.group for r in RULES))


def _required(rule: Rule) -> tuple[str, ...]:
    return (*rule.columns.values(), *(rule.quaternion or ()))


def rule_applies(rule: Rule, field_names: Collection[str]) -> bool:
    """Whether a topic with these fields fills the rule's group (every required field is there)."""
    return all(f in field_names for f in _required(rule))


def map_topic(rule: Rule, fields: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """The rule's canonical columns from a topic's fields, or None when a required field is missing."""
    if not rule_applies(rule, fields):
        return None
    needed = _required(rule)
    out = {col: np.asarray(fields[f], dtype=float) for col, f in rule.columns.items()}
    for col, names in rule.optional.items():
        present = [f for f in ((names,) if isinstance(names, str) else names) if f in fields]
        if present and col not in out:
            out[col] = np.asarray(fields[present[0]], dtype=float)
    for col in rule.negate:
        out[col] = -out[col]
    n = len(np.asarray(fields[needed[0]])) if needed else 0
    for col, value in rule.constants.items():
        out[col] = np.full(n, value, dtype=object if isinstance(value, str) else float)
    if rule.quaternion is not None:
        q = normalise_quaternion(np.column_stack([np.asarray(fields[f], dtype=float) for f in rule.quaternion]))
        euler = euler_from_quaternion(q)
        s = rule.suffix
        out.update(
            {
                f"qw{s}": q[:, 0],
                f"qx{s}": q[:, 1],
                f"qy{s}": q[:, 2],
                f"qz{s}": q[:, 3],
                f"roll{s}": euler[:, 0],
                f"pitch{s}": euler[:, 1],
                f"yaw{s}": euler[:, 2],
            }
        )
    return out
