"""DataFlash logs: ddtune's writer read back by pymavlink, the reader's facts, damaged and foreign files."""

import struct
from datetime import UTC, datetime

import numpy as np
import pytest
from pymavlink import DFReader

from ingest.dataflash import read_dataflash
from ingest.ulog import IngestError
from simulate.arducopter import write_systemid_log
from simulate.dataflash_writer import DataFlashWriter, MessageType


@pytest.fixture(scope="module")
def mixer_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("ap")
    path, _ = write_systemid_log("systemid-mixer", out, seed=7, board_id="0034002531385108" + "37363532",
                                 start_utc=datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC),
                                 parameters={"SID_T_REC": 30.0})  # fmt: skip
    return path


def test_writer_is_read_back_by_pymavlink(tmp_path):
    w = DataFlashWriter()
    w.define(MessageType("ATT", "QccB", ("TimeUS", "Roll", "Pitch", "AEKF"), "sdd-", "FBB-"))
    w.define(MessageType("PARM", "QNf", ("TimeUS", "Name", "Value")))
    w.add("ATT", [30, 10, 20], [1.5, -2.25, 0.0], [10.0, 20.0, 30.0], [3, 3, 3])
    w.add("PARM", [5], [b"ATC_ANG_PIT_P"], [4.5])
    path = tmp_path / "w.bin"
    w.save(path)
    reader = DFReader.DFReader_binary(str(path))
    seen = []
    while (m := reader.recv_msg()) is not None:
        if m.get_type() in ("ATT", "PARM"):
            seen.append(m.to_dict())
    assert [d["mavpackettype"] for d in seen] == ["PARM", "ATT", "ATT", "ATT"]  # in TimeUS order
    assert [(d["TimeUS"], d["Roll"], d["Pitch"]) for d in seen[1:]] == [(10, -2.25, 20.0), (20, 0.0, 30.0),
                                                                        (30, 1.5, 10.0)]  # fmt: skip
    assert seen[0]["Name"] == "ATC_ANG_PIT_P" and seen[0]["Value"] == 4.5
    assert reader.formats[next(k for k, f in reader.formats.items() if f.name == "ATT")].units[1] == "deg"


def test_writer_refuses_malformed_layouts():
    with pytest.raises(ValueError, match="2 format characters for 3 columns"):
        MessageType("X", "Qf", ("TimeUS", "A", "B"))
    with pytest.raises(ValueError, match="format characters \\['X'\\] are not DataFlash's"):
        MessageType("X", "QX", ("TimeUS", "A"))


def test_reader_gathers_a_systemid_flight(mixer_log):
    log = read_dataflash(mixer_log)
    assert log.firmware == ("ArduCopter", "4.7.0-dev")
    assert log.board == ("CubeOrange", "003400253138510837363532")
    assert log.parameters["ATC_RAT_PIT_P"] == 0.05 and log.parameters["SID_AXIS"] == 11  # float32 as set
    assert [m for _, m, _ in log.modes] == [2, 25, 2]
    (run,) = log.systemid
    assert (run.axis, run.magnitude, run.f_start, run.f_stop, run.t_record) == (11, 0.05, 0.2, 40.0, 30.0)
    assert run.end_us - run.start_us == pytest.approx(32e6, abs=5e3)  # SYSTEM_ID_DELAY + SID_T_REC + 1 s
    assert log.start_utc() == (datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC), "GPS.GWk/GMS")
    rate = log.tables[("RATE", None)]
    assert rate["timestamp_us"].size == log.tables[("ANG", None)]["timestamp_us"].size  # ANG every loop, as 4.7
    assert np.median(np.diff(rate["timestamp_us"])) == 4000  # SCHED_LOOP_RATE 250
    assert np.median(np.diff(log.tables[("ATT", None)]["timestamp_us"])) == 100_000  # ATT at 10 Hz, as 4.7
    assert log.units["RATE"]["P"] == "deg/s" and log.units["ANG"]["Pitch"] == "deg"
    assert log.units["ANG"]["Yaw"] == "degheading"
    assert ("IMU", 0) in log.tables and ("GPS", 0) in log.tables  # instanced messages by instance
    assert log.quality == {"messages": log.quality["messages"], "skipped_bytes": 0, "mismatched_messages": 0,
                           "truncated": False, "truncated_bytes": 0, "file_corruption": False}  # fmt: skip


def test_a_truncated_log_keeps_what_was_written(mixer_log, tmp_path):
    data = mixer_log.read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: len(data) // 2 + 7])
    log = read_dataflash(cut)
    assert log.quality["truncated"] and 0 < log.quality["truncated_bytes"] < 60
    whole = read_dataflash(mixer_log)
    kept = log.tables[("RATE", None)]["timestamp_us"].size / whole.tables[("RATE", None)]["timestamp_us"].size
    assert 0.4 < kept < 0.6
    assert any("cut off" in w for w in log.warnings)


def test_garbage_inside_a_log_is_skipped_and_recorded(mixer_log, tmp_path):
    data = bytearray(mixer_log.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 40] = bytes(range(40))  # a burst of bad bytes (SD-card rot)
    bad = tmp_path / "rot.bin"
    bad.write_bytes(bytes(data))
    log = read_dataflash(bad)
    assert log.quality["file_corruption"] and log.quality["skipped_bytes"] > 0
    assert any("Skipped" in w for w in log.warnings)


def test_unknown_message_types_are_kept(mixer_log, tmp_path):
    """FMT for messages ddtune has no map for (a newer firmware's): read and kept, not refused."""
    w = DataFlashWriter()
    w.define(MessageType("XKF9", "Qfff", ("TimeUS", "A", "B", "C"), "s---"))
    w.add("XKF9", [1, 2], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    path = tmp_path / "new.bin"
    path.write_bytes(w.data() + mixer_log.read_bytes()[3 + 86 :])  # its own FMT of FMT first, then the flight
    log = read_dataflash(path)
    assert log.tables[("XKF9", None)]["C"].tolist() == [5.0, 6.0]
    assert log.firmware == ("ArduCopter", "4.7.0-dev")


def test_an_unsupported_format_character_is_one_line_and_leaves_the_lake_untouched(tmp_path):
    from ingest import ingest_file

    w = DataFlashWriter()
    w.define(MessageType("MSG", "QZ", ("TimeUS", "Message")))
    w.add("MSG", [1], [b"ArduCopter V4.5.7"])
    fmt = b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", 200, 12, b"ODD!", b"QX", b"TimeUS,Foo")
    path = tmp_path / "odd.bin"
    path.write_bytes(w.data() + fmt)
    with pytest.raises(IngestError, match=r"Unsupported format char: 'X' in message ODD!\): .*upgrade pymavlink"):
        ingest_file(path, tmp_path / "lake")
    assert not (tmp_path / "lake").exists() or not any((tmp_path / "lake").rglob("*.parquet"))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "the file is empty"),
        (b"ULog\x01\x12\x35" + bytes(100), "not a DataFlash log (its first bytes are b'ULo'"),
        (bytes(range(256)) * 4, "not a DataFlash log"),
    ],
)
def test_foreign_files_are_one_line(tmp_path, content, message):
    path = tmp_path / "x.bin"
    path.write_bytes(content)
    with pytest.raises(IngestError, match=message.replace("(", "\\(")):
        read_dataflash(path)


def test_a_file_of_formats_only_is_refused(mixer_log, tmp_path):
    path = tmp_path / "head.bin"
    path.write_bytes(mixer_log.read_bytes()[:1200])
    with pytest.raises(IngestError, match="no message could be read besides format definitions"):
        read_dataflash(path)


def test_hostile_message_names_stay_inside_the_lake(tmp_path):
    """A DataFlash message name becomes a raw/<NAME> folder: '/tmp' or '..' must not climb out of the lake."""
    from ingest import ingest_file

    w = DataFlashWriter()
    w.define(MessageType("MSG", "QZ", ("TimeUS", "Message")))
    w.define(MessageType("/tmp", "Qf", ("TimeUS", "A")))
    w.define(MessageType("..", "Qf", ("TimeUS", "A")))
    w.add("MSG", [1], [b"ArduCopter V4.5.7"])
    w.add("/tmp", [2], [1.0])
    w.add("..", [3], [2.0])
    path = tmp_path / "hostile.bin"
    w.save(path)
    lake = tmp_path / "lake"
    ingest_file(path, lake, aircraft_id="copter-1")
    written = sorted(p.relative_to(tmp_path).parts[:3] for p in tmp_path.rglob("*.parquet"))
    assert all(parts[0] == "lake" for parts in written)
    assert ("lake", "raw", "_tmp") in written and ("lake", "raw", "_..") in written


@pytest.mark.slow
def test_every_reader_captures_its_prints_under_the_one_lock(mixer_log, tmp_path):
    """pyulog and DFReader both print, and a flow reads logs in parallel threads: their captures swap the
    process's sys.stdout, so they must share one lock (two locks once left sys.stdout a StringIO and the
    demo printed nothing). While the lock is held, neither reader gets to swap the streams."""
    import sys
    import threading

    from ingest import console
    from ingest.ulog import read_ulog
    from simulate.flight import simulate_flight
    from simulate.logs import write_flight_ulog

    ulog = write_flight_ulog(simulate_flight("inflight-torque", duration=1.0, lead=0.2), tmp_path / "f.ulg")
    before = sys.stdout, sys.stderr
    readers = [
        threading.Thread(target=read_dataflash, args=(mixer_log,)),
        threading.Thread(target=read_ulog, args=(ulog,), kwargs={"decoder": "pyulog"}),
    ]
    with console._SWAP:
        for t in readers:
            t.start()
        for t in readers:
            t.join(timeout=1.5)
        assert all(t.is_alive() for t in readers)  # both wait for the one lock
    for t in readers:
        t.join()
    assert (sys.stdout, sys.stderr) == before
