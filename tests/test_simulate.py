"""simulate/: the flight model, the ULog and MCAP writers, and simulate → ingest → dataset round trips."""

import json

import numpy as np
import pytest
from pyulog import ULog
from scipy import signal

from ingest import ingest_ulog
from ingest.datasets import DatasetError, LakeLog, extract
from ingest.pairing import pair_mocap
from ingest.pipeline import ingest_mcap
from simulate.flight import simulate_flight
from simulate.logs import write_flight_ulog, write_scenario
from simulate.ulog_writer import Topic, write_ulog
from tuning import px4

F32 = np.finfo(np.float32).eps


def test_ulog_writer_round_trips_through_pyulog(tmp_path):
    ts = np.arange(5, dtype=np.uint64) * 4000 + 10_000
    topic = Topic(
        "vehicle_angular_velocity",
        [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float", "xyz[3]"), ("uint8_t", "flag")],
        {"timestamp": ts + 150, "timestamp_sample": ts, "xyz": np.arange(15.0).reshape(5, 3), "flag": np.ones(5)},
    )
    other = Topic("sensor_gyro", [("uint64_t", "timestamp"), ("double", "v")], {"timestamp": ts + 1, "v": ts * 0.5}, 1)
    path = write_ulog(
        tmp_path / "x.ulg",
        [topic, other],
        info={"sys_uuid": "abc123", "ver_sw_release": ("uint32_t", 0x010F00FF), "time_ref_utc": ("int32_t", 1234)},
        parameters={"SYS_AUTOSTART": 4001, "MC_PITCHRATE_P": 0.15},
        changed_parameters=[(20_000, "MC_PITCHRATE_P", 0.2)],
        messages=[(12_000, "warning", "hello")],
        dropouts=[(18_000, 40)],
    )
    log = ULog(str(path))
    assert not log.file_corruption
    d = log.get_dataset("vehicle_angular_velocity").data
    np.testing.assert_array_equal(d["timestamp_sample"], ts)
    np.testing.assert_array_equal(d["xyz[2]"], [2.0, 5.0, 8.0, 11.0, 14.0])
    assert log.get_dataset("sensor_gyro", 1).data["v"][-1] == ts[-1] * 0.5
    assert log.msg_info_dict["sys_uuid"] == "abc123" and log.msg_info_dict["ver_sw_release"] == 0x010F00FF
    assert log.initial_parameters["SYS_AUTOSTART"] == 4001
    assert log.initial_parameters["MC_PITCHRATE_P"] == pytest.approx(0.15)
    # a P message has no timestamp of its own: readers date it by the last data before it (18 150 µs)
    assert [(t, n, round(v, 6)) for t, n, v in log.changed_parameters] == [(18_150, "MC_PITCHRATE_P", 0.2)]
    assert [(m.timestamp, m.log_level_str(), m.message) for m in log.logged_messages] == [(12_000, "WARNING", "hello")]
    assert [(o.timestamp, o.duration) for o in log.dropouts] == [(14_150, 40)]  # dated the same way


def test_ulog_writer_refuses_a_topic_without_a_leading_timestamp(tmp_path):
    with pytest.raises(ValueError, match="first field must be"):
        write_ulog(tmp_path / "x.ulg", [Topic("t", [("float", "v")], {"v": np.zeros(2)})])


def test_open_loop_rate_is_the_plants_response_to_the_torque():
    """Ideal case: on the test bed the simulated rate is exactly P(z)·τ and the angle its ZOH integral."""
    f = simulate_flight("testbed-open-loop", duration=5.0, gyro_noise=0.0)
    s = f.signals
    G = px4.thesis_pitch_plant()
    num, den = np.squeeze(G.num[0][0]), np.squeeze(G.den[0][0])
    np.testing.assert_allclose(
        s["q_true"], signal.lfilter(np.r_[np.zeros(len(den) - len(num)), num], den, s["tau_y"]), atol=1e-12
    )
    np.testing.assert_allclose(s["pitch"][1:], np.cumsum(s["q_true"])[:-1] * 0.004, atol=1e-12)
    assert np.array_equal(s["tau_y"], s["excitation"])


def test_closed_loop_torque_is_px4s_rate_law():
    """In flight the logged torque is tuning.px4.rate_step on the logged setpoint, rate and derivative."""
    f = simulate_flight("inflight-rate-setpoint", duration=4.0, seed=3)
    s, p = f.signals, f.parameters
    gains = px4.RateGains(p["MC_PITCHRATE_P"], p["MC_PITCHRATE_I"], p["MC_PITCHRATE_D"], p["MC_PITCHRATE_FF"])
    state, tau = px4.RateState(), []
    for k in range(len(s["q"])):
        out, state = px4.rate_step(state, s["q_sp"][k], s["q"][k], s["q_dot"][k], gains, f.sample_time)
        tau.append(out)
    np.testing.assert_allclose(s["tau_y"], np.clip(tau, -1, 1), atol=1e-12)
    assert np.abs(s["q"]).max() < 2.0  # C_d flies plant (6.5) without oscillating


@pytest.mark.parametrize("scenario", ["testbed-open-loop", "inflight-torque", "inflight-rate-setpoint"])
def test_simulated_log_round_trips_to_a_dataset(tmp_path, scenario):
    """simulate → ULog → lake → dataset: the grid's signals are the simulated ones to float32 precision."""
    logs = write_scenario(scenario, tmp_path / "sim", duration=6.0, seed=1)
    flight = simulate_flight(scenario, duration=6.0, seed=1)
    res = ingest_ulog(logs.ulog, tmp_path / "lake")
    truth = json.loads(logs.truth.read_text())
    t0, t1 = truth["excitation_window"]
    kind = truth["kind"]
    data = extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", kind, window=(t0, t1), sample_time=0.004)
    k0 = round(t0 / 0.004)
    sl = slice(k0, k0 + len(data.t))
    s = flight.signals
    f32 = lambda x: np.asarray(x, np.float32).astype(float)  # noqa: E731
    np.testing.assert_array_equal(data.signals["u"], f32(s["tau_y"][sl]))
    # measurements are interpolated at grid times that equal the sample times up to float rounding
    np.testing.assert_allclose(data.signals["y_inner"], f32(s["q"][sl]), rtol=1e-9, atol=1e-12)
    if scenario == "testbed-open-loop":  # controllers off: no setpoint logged (NaN), so no r_inner
        assert "r_inner" not in data.signals and np.isnan(s["q_sp"]).all()
    else:
        np.testing.assert_array_equal(data.signals["r_inner"], f32(s["q_sp"][sl]))
    np.testing.assert_allclose(data.signals["y_outer"], s["pitch"][sl], atol=4 * F32)
    assert data.gains_in_force["MC_PITCHRATE_P"] == pytest.approx(0.06) and not data.gaps
    assert res.quality["truncated"] is False and res.quality["file_corruption"] is False


def test_default_profile_log_is_refused_for_a_rate_loop(tmp_path):
    flight = simulate_flight("inflight-torque", duration=4.0)
    path = write_flight_ulog(flight, tmp_path / "default.ulg", profile="default")
    res = ingest_ulog(path, tmp_path / "lake")
    with pytest.raises(DatasetError, match=r"every 20\.0 ms.*SDLOG_PROFILE SYSTEM_IDENTIFICATION \(bit 8\)"):
        extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", "open-loop", window=(2, 5), sample_time=0.004)


@pytest.fixture(scope="module")
def position_flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("position")
    logs = write_scenario("position-open-loop", root / "sim", seed=2, offset_s=0.0373)
    flight = ingest_ulog(logs.ulog, root / "lake")
    bag = ingest_mcap(logs.mcap, root / "lake", aircraft_id=flight.aircraft_id)
    return root / "lake", logs, flight, bag


def test_mocap_offset_is_recovered_within_a_millisecond(position_flight):
    lake, logs, flight, bag = position_flight
    pairing = pair_mocap(lake, flight.log_id, bag.log_id)
    assert abs(pairing.alignment.offset - logs.mocap_offset_s) < 1e-3
    assert pairing.alignment.quality > 0.95
    assert pairing.checks["axes"]["pitch"] > 0.9  # the pitch motion shows on the mocap's pitch axis
    assert 0.9 < pairing.checks["speed_ratio"] < 1.1


def test_position_dataset_from_mocap_matches_the_estimate(position_flight):
    lake, _logs, flight, bag = position_flight
    pair_mocap(lake, flight.log_id, bag.log_id)
    log = LakeLog(lake, flight.log_id)
    window = (3.0, 20.0)
    px4_data = extract(log, "x-position", "open-loop", window=window, sample_time=0.02)
    mocap_data = extract(log, "x-position", "open-loop", window=window, sample_time=0.02, source="mocap")
    np.testing.assert_array_equal(mocap_data.signals["u"], px4_data.signals["u"])
    # positions agree to the mocap noise (0.2 mm) plus the alignment error times the speed
    np.testing.assert_allclose(mocap_data.signals["y_outer"], px4_data.signals["y_outer"], atol=3e-3)
    np.testing.assert_allclose(mocap_data.signals["y_inner"], px4_data.signals["y_inner"], atol=0.05)


def test_a_mocap_stream_in_millimetres_is_caught(tmp_path, position_flight):
    _lake, logs, flight, _ = position_flight
    wrong = ingest_mcap(logs.mcap, tmp_path / "lake", aircraft_id=flight.aircraft_id, units="mm")
    ingest_ulog(logs.ulog, tmp_path / "lake")
    with pytest.raises(Exception, match=r"position units look wrong; check --units m"):
        pair_mocap(tmp_path / "lake", flight.log_id, wrong.log_id)


def test_mocap_source_needs_a_pairing(tmp_path):
    logs = write_scenario("inflight-torque", tmp_path / "sim", duration=2.0)
    res = ingest_ulog(logs.ulog, tmp_path / "lake")
    with pytest.raises(DatasetError, match="no paired mocap stream: ingest one with --pair-with"):
        extract(LakeLog(tmp_path / "lake", res.log_id), "x-position", "open-loop", window=(1, 3), source="mocap")
    with pytest.raises(DatasetError, match="source 'mocap' is for position loops"):
        extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", "open-loop", window=(1, 3), source="mocap")


def test_a_ulog_cut_mid_message_is_recorded_as_truncated(tmp_path):
    from ingest.ulog import read_ulog

    flight = simulate_flight("testbed-open-loop", duration=1.0)
    src = write_flight_ulog(flight, tmp_path / "whole.ulg").read_bytes()
    assert read_ulog(tmp_path / "whole.ulg").quality["truncated"] is False
    for cut_at in (len(src) // 3 + 1, len(src) // 2 + 7, len(src) - 5):
        cut = tmp_path / f"cut{cut_at}.ulg"
        cut.write_bytes(src[:cut_at])
        quality = read_ulog(cut).quality
        assert quality["truncated"] is True and 0 < quality["truncated_bytes"] < 200, cut_at
        assert ingest_ulog(cut, tmp_path / "lake").groups  # a partial ingest with its damage recorded


@pytest.mark.parametrize("scenario", ["testbed-open-loop", "inflight-torque", "inflight-rate-setpoint"])
def test_the_experiment_window_is_found_without_being_given(tmp_path, scenario):
    logs = write_scenario(scenario, tmp_path / "sim", duration=12.0, seed=4)
    res = ingest_ulog(logs.ulog, tmp_path / "lake")
    kind = json.loads(logs.truth.read_text())["kind"]
    data = extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", kind, sample_time=0.004)
    assert data.window == pytest.approx((2.0, 14.0), abs=1e-9)  # 2 s of hover, then the 12 s experiment
    assert "airborne (thrust setpoint above 10 %)" in data.detection and "chose the longest" in data.detection[-1]


def test_a_hover_without_excitation_has_no_window(tmp_path):
    from dataclasses import replace

    from simulate.flight import SCENARIOS

    quiet = replace(SCENARIOS["inflight-torque"], amplitude=0.0)
    path = write_flight_ulog(simulate_flight(quiet, duration=10.0), tmp_path / "hover.ulg")
    res = ingest_ulog(path, tmp_path / "lake")
    with pytest.raises(DatasetError, match=r"no closed-loop-input experiment found .* is rich"):
        extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", "closed-loop-input")


def test_the_land_detector_bounds_the_window(tmp_path):
    """Where the log has vehicle_land_detected, airborne time comes from it, not from the thrust."""
    import pyarrow as pa

    from ingest import lake

    logs = write_scenario("inflight-torque", tmp_path / "sim", duration=12.0, seed=4)
    res = ingest_ulog(logs.ulog, tmp_path / "lake")
    landed = pa.table({"t": [0.0, 6.0], "landed": [True, False]})  # lifts off 6 s in
    lake.write_table(
        lake.channel_path(tmp_path / "lake", "vehicle_land_detected", res.aircraft_id, res.log_id, raw=True), landed
    )
    data = extract(LakeLog(tmp_path / "lake", res.log_id), "pitch-attitude", "closed-loop-input", sample_time=0.004)
    assert data.window == pytest.approx((6.0, 14.0), abs=1e-9)
    assert "airborne (vehicle_land_detected.landed)" in data.detection
