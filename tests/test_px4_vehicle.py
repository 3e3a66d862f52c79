"""PX4 vehicle types: which logs fly the multirotor cascade, by MAV_TYPE, else by the airframe family."""

import pytest

from tuning.px4_vehicle import EXPERIMENTS_TO_FLY, vehicle_type


@pytest.mark.parametrize(
    ("parameters", "name", "multirotor"),
    [
        ({"MAV_TYPE": 2, "SYS_AUTOSTART": 4001}, "quadrotor", True),
        ({"MAV_TYPE": 13}, "hexarotor", True),
        ({"MAV_TYPE": 22, "SYS_AUTOSTART": 13000}, "VTOL standard", True),  # hovers on the MC loops
        ({"MAV_TYPE": 1, "SYS_AUTOSTART": 4001}, "fixed wing", False),  # MAV_TYPE wins over the airframe
        ({"MAV_TYPE": 10}, "ground rover", False),
        ({"SYS_AUTOSTART": 3033}, "flying wing", False),
        ({"SYS_AUTOSTART": 60000}, "boat", False),
        ({"SYS_AUTOSTART": 4001}, "airframe 4001", None),  # a family that does not decide alone
        ({"MAV_TYPE": 99}, "MAV_TYPE 99", None),
        ({}, "unknown vehicle", None),
    ],
)
def test_vehicle_type(parameters, name, multirotor):
    found = vehicle_type(parameters)
    assert (found.name, found.multirotor) == (name, multirotor)


def test_the_advice_names_the_experiments_and_the_logging_they_need():
    for needed in ("MC_AT_EN 1", "MC_AT_START 1", "SDLOG_PROFILE 25", "PRBS", "open-loop", "closed-loop-input"):
        assert needed in EXPERIMENTS_TO_FLY
