"""PX4's documented parameter ranges: PX4's definitions per firmware version, and the violations named."""

import pytest

from tuning import px4, px4_ranges


@pytest.mark.parametrize(
    ("name", "version", "low", "high", "decimals"),
    [
        ("MC_PITCHRATE_P", "v1.15", 0.01, 0.6, 3),  # mc_rate_control_params: @min 0.01 @max 0.6 @decimal 3
        ("MC_ROLLRATE_P", "v1.15", 0.01, 0.5, 3),
        ("MC_ROLLRATE_D", "v1.15", 0.0, 0.01, 4),
        ("MC_PITCHRATE_D", "v1.15", 0.0, None, 4),  # no @max for pitch
        ("MC_PITCHRATE_I", "v1.15", 0.0, None, 3),
        ("MC_PITCHRATE_K", "v1.15", 0.01, 5.0, 4),
        ("MC_PITCH_P", "v1.15", 0.0, 12.0, 2),  # mc_att_control_params
        ("MC_YAW_P", "v1.15", 0.0, 5.0, 2),
        ("MPC_XY_P", "v1.15", 0.0, 2.0, 2),
        ("MPC_XY_VEL_P_ACC", "v1.15", 1.2, 5.0, 2),  # multicopter_position_control_gain_params
        ("MPC_XY_VEL_D_ACC", "v1.11", 0.1, 2.0, 2),
        ("MPC_XY_VEL_P", "v1.10", 0.06, 0.15, 2),  # thrust units before v1.11
        ("MPC_XY_VEL_D", "v1.9", 0.005, 0.1, 3),
    ],
)
def test_ranges_are_pxs_definitions(name, version, low, high, decimals):
    r = px4_ranges.parameter_range(name, version)
    assert (r.name, r.low, r.high, r.decimals) == (name, low, high, decimals)


def test_a_parameter_of_another_version_or_unknown_has_no_range():
    assert px4_ranges.parameter_range("MPC_XY_VEL_P", "v1.14") is None  # renamed _ACC in v1.11
    assert px4_ranges.parameter_range("MPC_XY_VEL_P_ACC", "v1.10") is None
    assert px4_ranges.parameter_range("SYS_AUTOSTART", "v1.15") is None


def test_violations_name_the_parameter_its_value_and_the_range():
    """The issue's two cases: MC_PITCH_P 13.1 above @max 12, MC_PITCHRATE_P 0.0074 below @min 0.01."""
    gains = px4.parameters("pitch-rate", {"kp": 0.0074, "ki": 0.0855, "kd": 0.00016}, version="v1.15")
    gains["MC_PITCH_P"] = 13.1
    found = [v.describe() for v in px4_ranges.violations(gains, "v1.15")]
    assert found == [
        "MC_PITCHRATE_P = 0.0074 is below PX4's documented range [0.01, 0.6]",
        "MC_PITCH_P = 13.1 is above PX4's documented range [0, 12]",
    ]
    inside = px4.parameters("pitch-rate", {"kp": 0.06, "ki": 0.08, "kd": 0.0015}, version="v1.15")
    assert px4_ranges.violations({**inside, "MC_PITCH_P": 12.0}, "v1.15") == []
    assert px4_ranges.violations({"MC_PITCHRATE_D": -1e-4}, "v1.15")[0].describe().endswith("[0, ∞]")
