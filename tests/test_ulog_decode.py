"""The fast ULog decoder equals pyulog: the lake one writes through it is the lake pyulog's gives, bit for bit."""

import json
import struct

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import shared_data

from ingest import ingest_ulog
from ingest.ulog import read_ulog
from ingest.ulog_decode import FastULog, NotFramable
from simulate.logs import write_scenario
from simulate.ulog_writer import Topic, write_ulog

DATA = shared_data("ulog")
LOGS = sorted(DATA.glob("*.ulg"))
# the shared logs pyulog reads with corruption: the fast path hands them to pyulog
NEEDS_PYULOG = {
    "auterion_v1.17_corrupt_actuator_armed_wrong_size.ulg": "type 0 and size 0",
    "auterion_v1.17_corrupt_unregistered_msg_id.ulg": "type 122",
}


def _lakes(path, tmp_path, aircraft="sitl-test"):
    """The same log ingested through each decoder: (fast result, pyulog result, fast lake, pyulog lake)."""
    fast = ingest_ulog(path, tmp_path / "fast", aircraft_id=aircraft, decoder="fast")
    slow = ingest_ulog(path, tmp_path / "pyulog", aircraft_id=aircraft, decoder="pyulog")
    return fast, slow, tmp_path / "fast", tmp_path / "pyulog"


def _assert_same_lake(a, b):
    files = sorted(p.relative_to(a) for p in a.rglob("*.parquet"))
    assert files == sorted(p.relative_to(b) for p in b.rglob("*.parquet")) and files
    for rel in files:
        ta, tb = pq.read_table(a / rel), pq.read_table(b / rel)
        assert ta.schema == tb.schema, rel
        for name in ta.column_names:
            ca, cb = ta[name].to_numpy(), tb[name].to_numpy()
            if ca.dtype.kind in "iuf":  # bit-identical, NaN payloads included
                assert ca.tobytes() == cb.tobytes(), (rel, name)
            else:
                assert ca.tolist() == cb.tolist(), (rel, name)
    metas = sorted(p.relative_to(a) for p in a.rglob("meta.json"))
    assert metas == sorted(p.relative_to(b) for p in b.rglob("meta.json")) and metas
    for rel in metas:
        ma, mb = (json.loads((root / rel).read_text()) for root in (a, b))
        for m in (ma, mb):  # pyulog's captured warning text is pyulog's alone
            m.pop("warnings")
            m["quality"].pop("pyulog_warnings")
        assert ma == mb, rel


@pytest.mark.slow
@pytest.mark.parametrize("path", LOGS, ids=[p.name for p in LOGS])
def test_every_shared_log_gives_the_same_lake(path, tmp_path):
    fast, slow, a, b = _lakes(path, tmp_path)
    assert slow.decoder == "pyulog"
    if path.name in NEEDS_PYULOG:
        assert fast.decoder == "pyulog"  # handed over, with the reason
        assert NEEDS_PYULOG[path.name] in read_ulog(path, decoder="fast").decoder_reason
    else:
        assert fast.decoder == "fast"
    _assert_same_lake(a, b)


def _every_message_log(path, *, appended=False):
    """A log with every message type the writer emits: nested formats with padding, multi-instance
    topics, multi-info, tagged strings, parameter defaults and changes, dropouts, a sync marker."""
    n = 400
    ts = 1_000_000 + 4000 * np.arange(n, dtype=np.uint64)
    rng = np.random.default_rng(7)
    formats = {
        "esc_report": [
            ("uint32_t", "esc_rpm"),
            ("float", "esc_voltage"),
            ("uint8_t", "esc_state"),
            ("uint8_t", "_padding0[3]"),
        ]
    }
    esc = Topic(
        "esc_status",
        [
            ("uint64_t", "timestamp"),
            ("uint8_t", "esc_count"),
            ("uint8_t", "_padding0[7]"),
            ("esc_report", "esc[2]"),
            ("uint8_t", "_padding1[4]"),
        ],
        {
            "timestamp": ts,
            "esc_count": np.full(n, 2),
            "esc": {
                "esc_rpm": rng.integers(0, 9000, (n, 2)),
                "esc_voltage": rng.normal(16, 0.1, (n, 2)),
                "esc_state": np.ones((n, 2)),
            },
        },
    )
    gyro = [
        Topic(
            "sensor_gyro",
            [
                ("uint64_t", "timestamp"),
                ("float", "x"),
                ("float", "y"),
                ("float", "z"),
                ("double", "temperature"),
                ("int8_t", "samples"),
                ("bool", "ok"),
            ],
            {
                "timestamp": ts + k,
                "x": rng.normal(size=n),
                "y": np.full(n, np.nan),
                "z": rng.normal(size=n),
                "temperature": rng.normal(40, 1, n),
                "samples": np.full(n, -3),
                "ok": np.ones(n),
            },
            multi_id=k,
        )
        for k in (0, 1)
    ]
    more = (
        [
            Topic(
                "vehicle_status",
                [("uint64_t", "timestamp"), ("uint8_t", "arming_state")],
                {"timestamp": ts[-5:] + 10, "arming_state": np.arange(5)},
            )
        ]
        if appended
        else []
    )
    return write_ulog(
        path,
        [esc, *gyro],
        formats=formats,
        info={"sys_name": "PX4", "ver_sw_release": ("uint32_t", 0x010F00FF), "time_ref_utc": ("int32_t", 0)},
        multi_info={"perf_counter_preflight": ["one", "two"]},
        parameters={"MC_ROLLRATE_P": 0.15, "SYS_AUTOSTART": 4001},
        default_parameters={"MC_ROLLRATE_P": (1, 0.15), "SYS_AUTOSTART": (3, 0)},
        changed_parameters=[(int(ts[100]), "MC_ROLLRATE_P", 0.2)],
        messages=[(int(ts[5]), "info", "armed"), (int(ts[200]), "warning", "low battery")],
        tagged_messages=[(int(ts[6]), "notice", 3, "tagged")],
        dropouts=[(int(ts[150]), 35), (int(ts[300]), 12)],
        sync=True,
        appended=more,
    )


def test_every_message_type_gives_the_same_lake(tmp_path):
    path = _every_message_log(tmp_path / "all.ulg")
    fast, _, a, b = _lakes(path, tmp_path)
    assert fast.decoder == "fast"
    _assert_same_lake(a, b)
    meta = json.loads(next(a.rglob("meta.json")).read_text())
    assert meta["quality"]["dropouts"] == 2 and meta["quality"]["dropout_seconds"] == pytest.approx(0.047)
    assert meta["changed_parameters"] == [[1_400_000, "MC_ROLLRATE_P", pytest.approx(0.2)]]
    assert [m["level"] for m in meta["logged_messages"]] == ["INFO", "WARNING"]
    assert meta["default_parameters"]["current_setup"] == {"SYS_AUTOSTART": 0}
    assert meta["raw_topics"] == ["esc_status", "sensor_gyro", "sensor_gyro_1"]
    esc = pq.read_table(next((a / "raw" / "esc_status").rglob("*.parquet")))
    # nested records flattened as pyulog names them (``esc[1].esc_rpm`` → ``esc_1.esc_rpm``), padding kept inside
    assert {"esc_0.esc_rpm", "esc_1.esc_voltage", "esc_1._padding0_2", "_padding0_6"} <= set(esc.column_names)
    assert "_padding1_0" not in esc.column_names  # trailing padding is not logged


@pytest.mark.parametrize("cut", [0, 3, 20])
def test_appended_data_gives_the_same_lake(tmp_path, cut):
    whole = _every_message_log(tmp_path / "appended.ulg", appended=True).read_bytes()
    path = tmp_path / "cut.ulg"
    path.write_bytes(whole[: len(whole) - cut])
    fast, slow, a, b = _lakes(path, tmp_path)
    assert fast.decoder == "fast" and fast.quality["appended_data"] is True
    assert "vehicle_status" in fast.raw_topics  # the appended segment's own subscription
    assert fast.quality["truncated"] is bool(cut) and fast.quality["truncated_bytes"] == slow.quality["truncated_bytes"]
    _assert_same_lake(a, b)


@pytest.mark.parametrize("cut", [1, 2, 3, 20])
def test_a_log_cut_mid_message_gives_the_same_lake(tmp_path, cut):
    whole = _every_message_log(tmp_path / "whole.ulg").read_bytes()
    path = tmp_path / "cut.ulg"
    path.write_bytes(whole[:-cut])
    fast, slow, a, b = _lakes(path, tmp_path)
    assert fast.decoder == "fast"
    assert fast.quality["truncated"] is True and fast.quality["truncated_bytes"] == slow.quality["truncated_bytes"] > 0
    _assert_same_lake(a, b)


def test_a_simulated_flight_gives_the_same_lake(tmp_path):
    logs = write_scenario("inflight-torque", tmp_path / "sim", seed=0)
    fast, _, a, b = _lakes(logs.ulog, tmp_path)
    assert fast.decoder == "fast" and {"angular_velocity", "torque_setpoint", "attitude"} <= set(fast.groups)
    _assert_same_lake(a, b)


def test_damage_is_handed_to_pyulog_with_the_reason(tmp_path):
    data = bytearray(_every_message_log(tmp_path / "whole.ulg").read_bytes())
    log = FastULog.read(tmp_path / "whole.ulg")
    first = int(np.flatnonzero(np.frombuffer(bytes(data), np.uint8) == ord("D"))[-1])  # a byte of some data record
    for name, damage, reason in (
        ("zero.ulg", lambda d: d.__setitem__(slice(log.data_start, log.data_start + 3), b"\0\0\0"), "type 0"),
        ("id.ulg", lambda d: d.__setitem__(slice(first - 2, first + 3), struct.pack("<HBH", 10, 68, 999)), "msg_id"),
    ):
        damaged = bytearray(data)
        damage(damaged)
        (tmp_path / name).write_bytes(bytes(damaged))
        with pytest.raises(NotFramable, match=reason):
            FastULog.read(tmp_path / name)


def test_the_fast_path_reads_a_topic_in_chunks(tmp_path):
    path = _every_message_log(tmp_path / "all.ulg")
    log = FastULog.read(path)
    whole = [(s.name, s.multi_id, c) for s, c in log.iter_topics()]
    chunks = [(s.name, s.multi_id, c) for s, c in log.iter_topics(rows=1)]  # one record per chunk
    assert len(whole) == 3 and [w[:2] for w in whole] == sorted({c[:2] for c in chunks})
    assert len(chunks) == sum(s.count for s in log.subscriptions) > 3
    for name, multi_id, columns in whole:
        pieces = [c for n, m, c in chunks if (n, m) == (name, multi_id)]
        assert all(len(p["timestamp"]) == 1 for p in pieces)
        for k, column in columns.items():
            joined = np.concatenate([p[k] for p in pieces])
            assert column.flags.c_contiguous and joined.dtype == column.dtype and joined.tobytes() == column.tobytes()
        assert log.columns(name, multi_id).keys() == columns.keys()


def test_auto_reads_every_log_with_the_fast_path(tmp_path):
    path = _every_message_log(tmp_path / "all.ulg")
    assert path.stat().st_size < 100_000  # small logs too: the fast path has no compiled code to load
    assert read_ulog(path).decoder == "fast"
    assert read_ulog(path, decoder="pyulog").decoder == "pyulog"
    with pytest.raises(ValueError, match="decoder"):
        read_ulog(path, decoder="numba")


def test_reading_a_ulog_loads_no_compiled_code(tmp_path):
    import subprocess
    import sys

    path = _every_message_log(tmp_path / "all.ulg")
    code = (
        "import sys; from ingest.ulog import read_ulog; log = read_ulog(sys.argv[1]); "
        "assert log.decoder == 'fast' and sum(1 for _ in log.iter_topics()) == 3; "
        "loaded = {'numba', 'llvmlite'} & set(sys.modules); assert not loaded, loaded"
    )
    subprocess.run([sys.executable, "-c", code, str(path)], check=True)


@pytest.mark.parametrize("decoder", ["fast", "pyulog"])
def test_a_flight_log_ingests_without_pandas(tmp_path, decoder):
    """pyarrow imports pandas (≈ 0.4 s) whenever it converts a numpy array: the lake's tables never ask it to."""
    import subprocess
    import sys

    path = _every_message_log(tmp_path / "all.ulg")
    code = (
        "import sys\nfrom ingest import ingest_ulog\n"
        f"ingest_ulog({str(path)!r}, {str(tmp_path / 'lake')!r}, aircraft_id='x', decoder={decoder!r})\n"
        "assert 'pandas' not in sys.modules, 'pandas loaded'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_fault_of_the_fast_path_falls_back_to_pyulog(tmp_path, monkeypatch):
    from ingest import ulog_decode

    def broken(path):
        raise RuntimeError("a bug")

    monkeypatch.setattr(ulog_decode.FastULog, "read", broken)
    log = read_ulog(_every_message_log(tmp_path / "all.ulg"), decoder="fast")
    assert log.decoder == "pyulog" and log.decoder_reason == "the fast path failed (RuntimeError: a bug)"


def test_random_damage_gives_the_same_lake(tmp_path):
    """Bytes overwritten at random (and some files cut): whichever reader the fast path hands a file
    to, the lake is pyulog's. Found this way: a timestamp ≥ 2**63 µs (the running last timestamp is
    unsigned), and a damaged format without ``timestamp`` (kept raw, off the time axis)."""
    from ingest import IngestError

    whole = _every_message_log(tmp_path / "whole.ulg").read_bytes()
    rng = np.random.default_rng(0)
    decoders = []
    for k in range(60):
        data = bytearray(whole)
        for _ in range(rng.integers(1, 4)):
            data[int(rng.integers(16, len(data)))] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            data = data[: int(rng.integers(len(data) // 2, len(data)))]
        path = tmp_path / f"damaged{k}.ulg"
        path.write_bytes(bytes(data))
        try:
            fast, _, a, b = _lakes(path, tmp_path / f"lakes{k}", aircraft="x")
        except IngestError:
            continue
        decoders.append(fast.decoder)
        _assert_same_lake(a, b)
    assert decoders.count("fast") > 30 and decoders.count("pyulog") > 5  # both readers were exercised
