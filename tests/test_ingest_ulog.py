"""ULog ingestion: every real log in ../shared/data/ulog, the topic map per generation, damage, idempotency."""

import numpy as np
import pytest
from conftest import shared_data

from ingest import IngestError, ingest_ulog
from ingest import lake as lake_mod
from ingest.ulog import read_ulog

DATA = shared_data("ulog")
LOGS = sorted(DATA.glob("*.ulg"))


def _ingest(path, lake):
    try:
        return ingest_ulog(path, lake)
    except IngestError as exc:
        assert "--aircraft" in str(exc)  # SITL logs have no sys_uuid
        return ingest_ulog(path, lake, aircraft_id="sitl-test")


@pytest.mark.slow
@pytest.mark.parametrize("path", LOGS, ids=[p.name for p in LOGS])
def test_every_real_log_ingests(path, tmp_path):
    res = _ingest(path, tmp_path)
    assert {"angular_velocity", "attitude", "local_position"} <= set(res.groups)
    meta = lake_mod.read_meta(tmp_path, res.log_id)
    assert meta["sha256"] == res.sha256 and meta["quality"] == res.quality
    assert meta["start_utc_source"] in (
        "time_ref_utc",
        "vehicle_gps_position.time_utc_usec",
        "sensor_gps.time_utc_usec",
        "file_mtime",
    )
    frame = lake_mod.read_channel(tmp_path, "attitude", res.log_id)
    q = frame[["qw", "qx", "qy", "qz"]].to_numpy()
    finite = np.isfinite(q).all(axis=1)
    np.testing.assert_allclose(np.linalg.norm(q[finite], axis=1), 1.0, atol=1e-9)
    assert (frame["t"].diff().dropna() >= 0).all()
    assert set(frame["aircraft_id"].astype(str)) == {res.aircraft_id}


@pytest.mark.parametrize(
    "name", ["auterion_v1.17_corrupt_actuator_armed_wrong_size.ulg", "auterion_v1.17_corrupt_unregistered_msg_id.ulg"]
)
def test_corrupt_logs_record_their_damage(name, tmp_path):
    res = _ingest(DATA / name, tmp_path)
    assert res.quality["file_corruption"] is True


def test_dropouts_are_recorded(tmp_path):
    res = _ingest(DATA / "pyulog_sample.ulg", tmp_path)
    assert res.quality["dropouts"] == 4 and res.quality["dropout_seconds"] > 0


@pytest.mark.parametrize(
    ("name", "group", "topic", "column", "field"),
    [
        ("auterion_v1.8_sitl_6ba1abc7.ulg", "angular_velocity", "vehicle_attitude", "q", "pitchspeed"),
        ("auterion_v1.8_sitl_6ba1abc7.ulg", "torque_setpoint", "actuator_controls_0", "tau_y", "control[1]"),
        ("pyulog_sample_log_small.ulg", "angular_velocity", "vehicle_angular_velocity", "q", "xyz[1]"),
        ("pyulog_sample_log_small.ulg", "angular_acceleration", "vehicle_angular_acceleration", "q_dot", "xyz[1]"),
        ("pyulog_sample_px4_events.ulg", "torque_setpoint", "vehicle_torque_setpoint", "tau_y", "xyz[1]"),
        ("pyulog_sample_px4_events.ulg", "local_position_setpoint", "trajectory_setpoint", "vx_sp", "velocity[0]"),
        ("auterion_v1.9_esc_status_log.ulg", "rates_setpoint", "vehicle_rates_setpoint", "q_sp", "pitch"),
    ],
)
def test_canonical_channels_agree_with_the_raw_fields(name, group, topic, column, field, tmp_path):
    res = _ingest(DATA / name, tmp_path)
    assert res.groups[group] == topic
    raw = read_ulog(DATA / name).dataset(topic)
    frame = lake_mod.read_channel(tmp_path, group, res.log_id)
    np.testing.assert_array_equal(frame[column].to_numpy(), raw[field].astype(float))
    np.testing.assert_array_equal(frame["timestamp_us"].to_numpy(), raw["timestamp"].astype(np.int64))


def test_thrust_is_ned(tmp_path):
    res = _ingest(DATA / "auterion_v1.8_sitl_6ba1abc7.ulg", tmp_path)
    frame = lake_mod.read_channel(tmp_path, "thrust_setpoint", res.log_id)
    raw = read_ulog(DATA / "auterion_v1.8_sitl_6ba1abc7.ulg").dataset("actuator_controls_0")
    np.testing.assert_array_equal(frame["thrust_z"].to_numpy(), -raw["control[3]"])


def test_ingesting_twice_writes_nothing_new(tmp_path):
    first = _ingest(DATA / "pyulog_sample_log_small.ulg", tmp_path)
    files = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    second = _ingest(DATA / "pyulog_sample_log_small.ulg", tmp_path)
    assert second.already_ingested and second.log_id == first.log_id
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()} == files


def test_a_crash_mid_write_leaves_no_visible_file(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    calls = {"n": 0}
    real = pq.write_table

    def flaky(table, where, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            real(table, where, **kw)
            raise OSError("disk full")
        return real(table, where, **kw)

    monkeypatch.setattr(pq, "write_table", flaky)
    with pytest.raises(OSError, match="disk full"):
        _ingest(DATA / "pyulog_sample_log_small.ulg", tmp_path)
    assert not list(tmp_path.rglob("*.tmp"))
    assert not list(tmp_path.rglob("meta.json"))  # the log is not marked ingested: it will be again
    monkeypatch.setattr(pq, "write_table", real)
    assert not _ingest(DATA / "pyulog_sample_log_small.ulg", tmp_path).already_ingested


def test_bad_files(tmp_path):
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    with pytest.raises(IngestError, match="the file is empty"):
        ingest_ulog(empty, tmp_path / "lake")
    noise = tmp_path / "noise.ulg"
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(IngestError, match="not a ULog file"):
        ingest_ulog(noise, tmp_path / "lake")
    with pytest.raises(IngestError, match="no such file"):
        ingest_ulog(tmp_path / "missing.ulg", tmp_path / "lake")


@pytest.mark.parametrize("fraction", [0.002, 0.3, 0.77])
def test_a_cut_ulog_ingests_what_it_can_or_says_why(fraction, tmp_path):
    src = (DATA / "pyulog_sample_log_small.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(src[: int(len(src) * fraction)])
    try:
        res = ingest_ulog(cut, tmp_path / "lake")
    except IngestError as exc:
        assert str(cut) in str(exc)
        return
    assert res.groups  # a partial ingest, with what could be trusted


def test_parallel_parses_leave_stdout_alone(tmp_path):
    """A flow ingests logs in parallel threads; each parse captures pyulog's prints by swapping sys.stdout.
    Unserialised, two swaps restored each other's buffers and left sys.stdout a StringIO (the demo's
    JSON vanished)."""
    import sys
    from concurrent.futures import ThreadPoolExecutor

    before = sys.stdout
    with ThreadPoolExecutor(8) as pool:
        list(pool.map(lambda _: read_ulog(DATA / "pyulog_sample.ulg"), range(16)))
    assert sys.stdout is before


def test_a_damaged_definition_at_the_end_does_not_hang_pyulog(tmp_path):
    """Fuzzing found it: a corrupt header at the end of the definitions, whose claimed size makes pyulog seek
    back onto an earlier message after its short read, sent pyulog round the same bytes for ever (`ddtune
    ingest` hung). Now it is one IngestError, in well under a second; the fast path hands over the same way."""
    import time

    from simulate.flight import simulate_flight
    from simulate.logs import write_flight_ulog

    flight = simulate_flight("inflight-torque", duration=1.0, lead=0.2)
    data = write_flight_ulog(flight, tmp_path / "f.ulg").read_bytes()
    pos, last = 16, 16
    while chr(data[pos + 2]) != "A":  # walk the definitions to the first subscription
        last, pos = pos, pos + 3 + int.from_bytes(data[pos : pos + 2], "little")
    bad = tmp_path / "looping.ulg"
    bad.write_bytes(data[:pos] + (pos + 1 - last).to_bytes(2, "little") + b"\x00")
    for decoder in ("pyulog", "fast"):
        started = time.perf_counter()
        with pytest.raises(IngestError, match=r"looping.ulg: .*kept re-reading a damaged stretch|no data message"):
            read_ulog(bad, decoder=decoder)
        assert time.perf_counter() - started < 5.0
