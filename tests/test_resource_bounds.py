"""Inputs at their formats' limits: every ULog msg_id subscribed, maximum-size messages, a format of 10⁵
fields, a CSV of a million columns, an MCAP whose chunks claim gigabytes."""

import json
import struct
import subprocess
import sys

import numpy as np
import pytest
from conftest import DDTUNE

from ingest.ulog import IngestError, read_ulog
from ingest.ulog_decode import FastULog


def _message(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _log(path, formats: list[str], body: bytes):
    header = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0) + _message("B", bytes(40))
    path.write_bytes(header + b"".join(_message("F", f.encode()) for f in formats) + body)
    return path


def _subscribe(msg_id: int, name: str, multi_id: int = 0) -> bytes:
    return _message("A", struct.pack("<BH", multi_id, msg_id) + name.encode())


@pytest.mark.slow
def test_every_msg_id_subscribed(tmp_path):
    # 65 536 subscriptions (msg_id 0 … 65535): 256 topics × 256 instances, one record each
    formats = [f"t{k}:uint64_t timestamp;float x;" for k in range(256)]
    body = bytearray()
    for msg_id in range(1 << 16):
        body += _subscribe(msg_id, f"t{msg_id % 256}", msg_id // 256)
        body += _message("D", struct.pack("<HQf", msg_id, 1000 + msg_id, float(msg_id)))
    log = FastULog.read(_log(tmp_path / "ids.ulg", formats, bytes(body)))
    assert len(log.subscriptions) == 1 << 16 and {s.count for s in log.subscriptions} == {1}
    values = {(s.name, s.multi_id): float(c["x"][0]) for s, c in log.iter_topics()}
    assert values[("t7", 3)] == 3 * 256 + 7 and len(values) == 1 << 16


def test_maximum_size_messages(tmp_path):
    # a record as large as a message can carry: 65 535 bytes of payload, less the msg_id
    width = 0xFFFF - 2 - 8
    formats = [f"blob:uint64_t timestamp;uint8_t[{width}] b;"]
    rng = np.random.default_rng(0)
    rows = rng.integers(0, 256, (40, width), dtype=np.uint8)
    body = _subscribe(0, "blob") + b"".join(
        _message("D", struct.pack("<HQ", 0, 1000 * (k + 1)) + rows[k].tobytes()) for k in range(len(rows))
    )
    path = _log(tmp_path / "big.ulg", formats, body)
    fast = read_ulog(path)
    assert fast.decoder == "fast" and fast.topics[0].rows == 40
    columns = {}
    for _, chunk in fast.iter_topics(rows=7):  # in chunks, as ingest reads
        for k, v in chunk.items():
            columns.setdefault(k, []).append(v)
    assert np.concatenate(columns["b[123]"]).tolist() == rows[:, 123].tolist()
    reference = read_ulog(path, decoder="pyulog").dataset("blob")
    assert all(np.array_equal(np.concatenate(columns[k]), reference[k]) for k in reference)


def test_a_format_of_a_hundred_thousand_fields(tmp_path):
    # nested formats flatten to 10⁵ fields: a record of 400 kB, larger than any message can be,
    # so no data message can match it; the reader refuses the log in bounded time, naming why
    formats = ["inner:float[100] v;", "outer:uint64_t timestamp;inner[1000] a;"]
    body = _subscribe(0, "outer") + _message("D", struct.pack("<HQ", 0, 1000) + bytes(64))
    with pytest.raises(IngestError, match=r"no data message|corrupt|could not"):
        read_ulog(_log(tmp_path / "wide.ulg", formats, body))


def _peak_rss_mb(args: list[str], home) -> tuple[subprocess.CompletedProcess, float]:
    """``ddtune *args`` as a user runs it, and the peak RSS of that whole command (MB)."""
    code = (
        "import resource, subprocess, sys, json; r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
        "print(json.dumps([r.returncode, r.stdout, r.stderr, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss]))"
    )
    out = subprocess.run([sys.executable, "-c", code, str(DDTUNE), *args, "--home", str(home)], capture_output=True,
                         text=True, check=True)  # fmt: skip
    rc, stdout, stderr, kb = json.loads(out.stdout)
    return subprocess.CompletedProcess(args, rc, stdout, stderr), kb / 1024


@pytest.mark.slow
def test_a_csv_of_a_million_columns_is_refused_at_its_first_row(tmp_path):
    wide = tmp_path / "wide.csv"
    with open(wide, "w") as f:  # 14 MB: a header and 3 rows of 10⁶ columns
        f.write(",".join(f"c{i}" for i in range(10**6)) + "\n")
        f.writelines(",".join("1" * 10**6) + "\n" for _ in range(3))
    tiny = tmp_path / "tiny.csv"
    tiny.write_text("a,b\n1,2\n")
    small, base = _peak_rss_mb(["ingest", str(tiny), "--aircraft", "a1"], tmp_path / "h0")
    out, peak = _peak_rss_mb(["ingest", str(wide), "--aircraft", "a1"], tmp_path / "h1")
    assert small.returncode == out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        f"{wide}: not ingested: line 1 has 1,000,000 columns, more than a mocap take's 100,000: "
        "not a Motive or Vicon export"
    )
    assert peak - base < 200  # one row held, not all 4 × 10⁶ fields: measured 234 MB against 142 MB


def test_an_mcap_whose_chunks_claim_gigabytes_is_read_within_bounds(tmp_path):
    """Every chunk's ``uncompressed_size`` set to 8 GiB (its CRC cleared): no 8 GiB buffer is made."""
    from simulate.mcap_writer import write_pose_bag

    bag = tmp_path / "claims.mcap"
    ns = 1_000_000_000 + np.arange(1200) * 8_333_333
    position = np.column_stack([0.001 * np.arange(1200), np.zeros(1200), np.ones(1200)])
    write_pose_bag(bag, ns, position, np.tile([1.0, 0, 0, 0], (1200, 1)), topic="/vrpn/drone/pose", chunk_size=4096)
    data, at, chunks = bytearray(bag.read_bytes()), 8, 0
    while at < len(data) - 9:  # the records after the magic: opcode, length, body
        opcode, length = data[at], struct.unpack_from("<Q", data, at + 1)[0]
        if opcode == 0x06:  # a Chunk: start time, end time, uncompressed_size, uncompressed_crc, …
            struct.pack_into("<QI", data, at + 9 + 16, 8 << 30, 0)
            chunks += 1
        at += 9 + length
    bag.write_bytes(bytes(data))
    assert chunks > 30
    out, peak = _peak_rss_mb(["ingest", str(bag), "--aircraft", "x", "--json"], tmp_path / "home")
    assert "Traceback" not in out.stderr and out.returncode in (0, 1), out.stderr
    if out.returncode == 1:  # refused: the file named, with what is wrong
        assert str(bag) in out.stdout + out.stderr
    assert peak < 600  # measured 157 MB: the claims are not believed (8 GiB would not fit at all)
