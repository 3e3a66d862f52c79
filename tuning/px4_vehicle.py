"""PX4 vehicle types (which logs fly a multirotor cascade) and the experiment a log needs to be tuned.

``MAV_TYPE`` is the MAVLink vehicle type PX4 sets from the airframe (MAVLink's ``MAV_TYPE``
enum); ``SYS_AUTOSTART`` is the airframe id, whose thousands name a family in PX4's airframe
reference (2xxx standard planes, 3xxx flying wings, 4xxx–12xxx multirotors, 13xxx VTOL,
14xxx–15xxx tricopters, 16xxx helicopters, 50xxx rovers, 60xxx boats).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

__all__ = ["EXPERIMENTS_TO_FLY", "MAV_TYPES", "VehicleType", "not_tuned", "vehicle_type"]

# MAVLink MAV_TYPE values a PX4 log can carry, with whether PX4 flies them with its multirotor
# rate and attitude controllers (MC_*); a VTOL hovers on them.
MAV_TYPES: dict[int, tuple[str, bool]] = {
    1: ("fixed wing", False),
    2: ("quadrotor", True),
    3: ("coaxial helicopter", True),
    4: ("helicopter", False),
    7: ("airship", False),
    8: ("free balloon", False),
    9: ("rocket", False),
    10: ("ground rover", False),
    11: ("surface boat", False),
    12: ("submarine", False),
    13: ("hexarotor", True),
    14: ("octorotor", True),
    15: ("tricopter", True),
    16: ("flapping wing", False),
    17: ("kite", False),
    19: ("VTOL tailsitter duo", True),
    20: ("VTOL tailsitter quad", True),
    21: ("VTOL tiltrotor", True),
    22: ("VTOL standard", True),
    23: ("VTOL tailsitter", True),
    24: ("VTOL tiltwing", True),
    29: ("dodecarotor", True),
    35: ("decarotor", True),
}
# SYS_AUTOSTART families (airframe id // 1000) that never fly PX4's multirotor loops
_AIRFRAME_FAMILIES = {2: "standard plane", 3: "flying wing", 16: "helicopter", 50: "rover", 60: "boat"}


class VehicleType(NamedTuple):
    """What a log says its vehicle is; ``multirotor`` is None when it does not say."""

    name: str
    multirotor: bool | None
    evidence: str


def vehicle_type(parameters: Mapping[str, float]) -> VehicleType:
    """What the log's parameters say the vehicle is: ``MAV_TYPE``, else the ``SYS_AUTOSTART`` family.

    Examples
    --------
    >>> from tuning.px4_vehicle import vehicle_type
    >>> vehicle_type({"MAV_TYPE": 1, "SYS_AUTOSTART": 2100})
    VehicleType(name='fixed wing', multirotor=False, evidence='MAV_TYPE 1')
    >>> vehicle_type({"MAV_TYPE": 2}).multirotor
    True
    >>> vehicle_type({"SYS_AUTOSTART": 50000}).name
    'rover'
    >>> vehicle_type({}).multirotor is None
    True
    """
    if "MAV_TYPE" in parameters:
        code = int(parameters["MAV_TYPE"])
        name, multirotor = MAV_TYPES.get(code, (f"MAV_TYPE {code}", None))
        return VehicleType(name, multirotor, f"MAV_TYPE {code}")
    if "SYS_AUTOSTART" in parameters:
        airframe = int(parameters["SYS_AUTOSTART"])
        family = _AIRFRAME_FAMILIES.get(airframe // 1000)
        if family is not None:
            return VehicleType(family, False, f"SYS_AUTOSTART {airframe}")
        return VehicleType(f"airframe {airframe}", None, f"SYS_AUTOSTART {airframe}")
    return VehicleType("unknown vehicle", None, "no MAV_TYPE or SYS_AUTOSTART in the log")


def not_tuned(vehicle: VehicleType) -> str | None:
    """Why a log of this vehicle is not tuned (None: it is a multirotor, or the log does not say).

    Examples
    --------
    >>> from tuning.px4_vehicle import not_tuned, vehicle_type
    >>> not_tuned(vehicle_type({"MAV_TYPE": 1}))
    "not a multirotor: the log's MAV_TYPE 1 is a fixed wing; ddtune tunes PX4's multirotor rate, attitude and \
position loops (MC_*, MPC_*) only"
    """
    if vehicle.multirotor is not False:
        return None
    return (
        f"not a multirotor: the log's {vehicle.evidence} is a {vehicle.name}; ddtune tunes PX4's multirotor "
        "rate, attitude and position loops (MC_*, MPC_*) only"
    )


# What to fly so that a log can be tuned: one experiment per loop pair, logged at the loop rate.
# The settings are those the thesis's experiments and ddtune's simulated scenarios use.
EXPERIMENTS_TO_FLY = (
    "to tune this aircraft, fly one experiment per loop pair and log it at the loop rate "
    "(SDLOG_PROFILE 25 = default 1 + SYSTEM_IDENTIFICATION 8 + HIGH_RATE 16: angular rate, its derivative, "
    "torque and rate setpoint at the rate loop's rate): "
    "(a) PX4's autotuner in a steady hover (MC_AT_EN 1, then MC_AT_START 1; v1.12 or later), kind "
    "closed-loop-reference; "
    "(b) a PRBS added to one axis's torque setpoint in hover, about ±0.03 (normalised torque), each level held "
    "1–5 samples of the 250 Hz loop (power up to ~100 rad/s), 30–60 s, kind closed-loop-input; "
    "(c) on a test bed with the loops off, a ±0.05 PRBS torque held 3 samples, 60 s, kind open-loop; "
    "position (x, y): the velocity loops off, a ±5° PRBS on the pitch (roll) setpoint held 0.5 s, 20–60 s"
)
