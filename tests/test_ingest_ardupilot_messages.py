"""The ArduPilot message map: DataFlash columns into the canonical groups, in SI, and SYSTEMID's injection by axis."""

import numpy as np
import pytest

from ingest.ardupilot_messages import canonical_groups, system_id_group, to_si
from ingest.dataflash import SystemIdRun


def test_units_come_from_the_log_before_the_documented_ones():
    assert to_si(np.array([90.0]), "deg", "rad")[0] == pytest.approx(np.pi / 2)  # the log's unit wins
    assert to_si(np.array([90.0]), None, "deg")[0] == pytest.approx(np.pi / 2)  # no FMTU: ArduPilot's documented
    assert to_si(np.array([9000.0]), "cdeg", "deg")[0] == pytest.approx(np.pi / 2)
    with pytest.raises(ValueError, match="unit 'furlong' has no conversion"):
        to_si(np.array([1.0]), "furlong", "deg")


def test_rate_and_att_fill_the_px4_groups():
    t = np.array([10, 20], dtype=np.int64)
    tables = {
        ("RATE", None): {"timestamp_us": t, "R": np.array([0.0, 180.0]), "P": np.array([90.0, 0.0]),
                         "Y": np.zeros(2), "RDes": np.zeros(2), "PDes": np.array([45.0, 0.0]), "YDes": np.zeros(2),
                         "ROut": np.zeros(2), "POut": np.array([0.1, -0.2]), "YOut": np.zeros(2)},
        ("ATT", None): {"timestamp_us": t, "Roll": np.zeros(2), "Pitch": np.array([10.0, 0.0]),
                        "Yaw": np.array([350.0, 90.0]), "DesRoll": np.zeros(2), "DesPitch": np.zeros(2),
                        "DesYaw": np.zeros(2)},
    }  # fmt: skip
    units = {"RATE": {"R": "deg/s", "P": "deg/s", "PDes": "deg/s"}, "ATT": {"Pitch": "deg", "Yaw": "deg"}}
    groups = canonical_groups(tables, units)
    assert set(groups) == {"angular_velocity", "rates_setpoint", "torque_setpoint", "attitude", "attitude_setpoint"}
    source, rates = groups["angular_velocity"]
    assert source == "RATE" and rates["p"][1] == pytest.approx(np.pi) and rates["q"][0] == pytest.approx(np.pi / 2)
    assert groups["torque_setpoint"][1]["tau_y"].tolist() == [0.1, -0.2]  # normalised, as the mixer gets it
    att = groups["attitude"][1]
    assert att["yaw"][0] == pytest.approx(np.radians(-10.0))  # 350° is −10° in the lake's (−π, π]
    q = np.column_stack([att[k] for k in ("qw", "qx", "qy", "qz")])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    assert 2 * np.arcsin(att["qy"][1] * att["qw"][1] - att["qx"][1] * att["qz"][1]) == pytest.approx(0.0, abs=1e-12)
    assert groups["attitude_setpoint"][1]["pitch_sp"].tolist() == [0.0, 0.0]


def test_imu_is_the_fallback_for_the_rate():
    t = np.array([1, 2], dtype=np.int64)
    tables = {("IMU", 0): {"timestamp_us": t, "GyrX": np.ones(2), "GyrY": np.zeros(2), "GyrZ": np.zeros(2)}}
    (source, columns) = canonical_groups(tables, {})["angular_velocity"]
    assert source == "IMU" and columns["p"].tolist() == [1.0, 1.0]  # rad/s already


def test_the_injection_lands_in_its_axis_column():
    t = np.arange(6, dtype=np.int64) * 1000
    sidd = {"timestamp_us": t, "Targ": np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]), "F": np.ones(6)}
    runs = [
        SystemIdRun(8, 30.0, 0.2, 40.0, 5.0, 10.0, 70.0, 2.0, start_us=0, end_us=2000),
        SystemIdRun(11, 0.1, 0.2, 40.0, 5.0, 10.0, 70.0, 2.0, start_us=3000, end_us=6000),
    ]
    g = system_id_group(sidd, runs)
    assert g["axis"].tolist() == [8, 8, 8, 11, 11, 11]
    np.testing.assert_allclose(g["rate_sp_y"], np.radians([1.0, 2.0, 3.0, 0, 0, 0]))  # deg/s → rad/s
    np.testing.assert_allclose(g["tau_y"], [0, 0, 0, 0.1, 0.2, 0.3])
    assert system_id_group({}, runs) is None


def test_a_unit_ddtune_cannot_convert_leaves_its_group_out_and_says_so():
    t = np.array([1, 2], dtype=np.int64)
    tables = {("RATE", None): {"timestamp_us": t, **{c: np.zeros(2) for c in ("R", "P", "Y", "RDes", "PDes", "YDes",
                                                                               "ROut", "POut", "YOut")}}}  # fmt: skip
    said: list[str] = []
    groups = canonical_groups(tables, {"RATE": {"R": "1 deg/s"}}, said)
    assert "angular_velocity" not in groups and "rates_setpoint" in groups
    assert said == ["RATE → angular_velocity left out: unit '1 deg/s' has no conversion to SI here (the log's unit "
                    "metadata is damaged)"]  # fmt: skip


def _rate_without_units(scale: float) -> dict:
    """RATE and IMU of a log without FMTU (Copter 3.4 and older): RATE ``scale`` × the gyro in deg/s."""
    t = np.arange(0, 5_000_000, 20_000, dtype=np.int64)
    gyro = 0.4 * np.sin(t / 2e5)
    rate = {c: scale * np.degrees(gyro) for c in ("R", "P", "Y", "RDes", "PDes", "YDes")}
    return {
        ("RATE", None): {"timestamp_us": t, **rate, "ROut": np.zeros(t.size), "POut": np.zeros(t.size),
                         "YOut": np.zeros(t.size)},
        ("IMU", None): {"timestamp_us": t, "GyrX": gyro, "GyrY": gyro, "GyrZ": gyro},
    }  # fmt: skip


@pytest.mark.parametrize(
    ("scale", "unit", "said"),
    [(1.0, "deg/s", None), (100.0, "cdeg/s", "RATE is logged in centidegrees/s on this firmware (RATE.R/P/Y = 100.0"),
     (10.0, None, "RATE's unit could not be settled: the log has no FMTU and RATE.R/P/Y is 10 × the IMU gyro")],
)  # fmt: skip
def test_a_rate_without_fmtu_is_checked_against_the_gyro_corrected_or_refused_and_said(scale, unit, said):
    warnings: list[str] = []
    groups = canonical_groups(_rate_without_units(scale), {}, warnings)
    assert (said is None) == (not warnings), warnings
    assert said is None or warnings[0].startswith(said)
    if unit is None:  # left out, once: the rate comes from the IMU instead, in rad/s
        assert groups["angular_velocity"][0] == "IMU" and "rates_setpoint" not in groups
        assert len(warnings) == 1
    else:
        source, rates = groups["angular_velocity"]
        assert source == "RATE"
        np.testing.assert_allclose(rates["p"], _rate_without_units(1.0)[("IMU", None)]["GyrX"], atol=1e-12)
