"""Aircraft configuration fingerprints: what must not change between logs for gains to stay comparable."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping

from .ulog import release_version

__all__ = [
    "ARDUPILOT_CONFIGURATION_PARAMETERS",
    "CONFIGURATION_PARAMETERS",
    "ardupilot_configuration_attributes",
    "configuration_attributes",
    "fingerprint",
]

# Parameters that define the airframe, its geometry and the rate loop's filters. CA_* (control
# allocation geometry) is taken whole; the rest by name.
CONFIGURATION_PARAMETERS = (
    "SYS_AUTOSTART",
    "MAV_TYPE",
    "IMU_GYRO_CUTOFF",
    "IMU_DGYRO_CUTOFF",
    "IMU_GYRO_RATEMAX",
    "IMU_GYRO_NF0_FRQ",
    "IMU_GYRO_NF0_BW",
    "IMU_GYRO_NF1_FRQ",
    "IMU_GYRO_NF1_BW",
    "THR_MDL_FAC",
    "MPC_THR_HOVER",
)


def configuration_attributes(
    parameters: Mapping[str, float], info: Mapping[str, object], user: Mapping[str, object] | None = None
) -> dict[str, object]:
    """The attributes a configuration is made of: airframe, geometry (CA_*), IMU filters, firmware, user's.

    ``user`` holds what no log says (mass, payload, propellers); its keys are kept as given.

    Examples
    --------
    >>> from ingest.identity import configuration_attributes
    >>> configuration_attributes({"SYS_AUTOSTART": 4001, "CA_ROTOR0_PX": 0.1, "MC_PITCH_P": 6.5},
    ...                          {"ver_sw_release": 0x010E0000}, {"payload": "camera"})
    {'CA_ROTOR0_PX': 0.1, 'SYS_AUTOSTART': 4001, 'firmware': 'v1.14.0', 'payload': 'camera'}
    """
    attrs: dict[str, object] = {k: parameters[k] for k in CONFIGURATION_PARAMETERS if k in parameters}
    attrs.update({k: v for k, v in parameters.items() if k.startswith("CA_")})
    firmware = release_version(info.get("ver_sw_release"))
    if firmware is not None:
        attrs["firmware"] = firmware
    if info.get("ver_hw"):
        attrs["hardware"] = str(info["ver_hw"])
    attrs.update(dict(user or {}))
    return dict(sorted(attrs.items()))


# ArduCopter's airframe, loop rate and filters (the rate PIDs' filters are part of the law they fly)
ARDUPILOT_CONFIGURATION_PARAMETERS = (
    "FRAME_CLASS",
    "FRAME_TYPE",
    "SCHED_LOOP_RATE",
    "INS_GYRO_FILTER",
    "MOT_THST_HOVER",
    "MOT_THST_EXPO",
    *(f"ATC_RAT_{a}_{f}" for a in ("RLL", "PIT", "YAW") for f in ("FLTT", "FLTE", "FLTD")),
)


def ardupilot_configuration_attributes(
    parameters: Mapping[str, float],
    firmware: tuple[str, str] | None,
    board: tuple[str, str] | None,
    user: Mapping[str, object] | None = None,
) -> dict[str, object]:
    """An ArduPilot log's configuration: the autopilot and vehicle, firmware, board, airframe, filters, notches.

    The autopilot is part of it, so an aircraft moved from PX4 to ArduPilot starts a new baseline.

    Examples
    --------
    >>> from ingest.identity import ardupilot_configuration_attributes
    >>> ardupilot_configuration_attributes({"FRAME_CLASS": 1, "ATC_RAT_PIT_P": 0.1}, ("ArduCopter", "4.5.7"), None)
    {'FRAME_CLASS': 1, 'autopilot': 'ArduPilot', 'firmware': 'ArduCopter 4.5.7'}
    """
    attrs: dict[str, object] = {k: parameters[k] for k in ARDUPILOT_CONFIGURATION_PARAMETERS if k in parameters}
    attrs.update({k: v for k, v in parameters.items() if k.startswith("INS_HNTCH_") or k.startswith("INS_HNTC2_")})
    attrs["autopilot"] = "ArduPilot"
    if firmware is not None:
        attrs["firmware"] = " ".join(firmware)
    if board is not None:
        attrs["hardware"] = board[0]
    attrs.update(dict(user or {}))
    return dict(sorted(attrs.items()))


def fingerprint(attributes: Mapping[str, object]) -> str:
    """16 hex digits of the sha256 of the attributes' canonical JSON (sorted keys, floats as written).

    Examples
    --------
    >>> from ingest.identity import fingerprint
    >>> fingerprint({"a": 1, "b": 2.0}) == fingerprint({"b": 2.0, "a": 1})
    True
    """
    text = json.dumps(dict(attributes), sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
