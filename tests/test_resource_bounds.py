"""ULogs at the format's limits: every msg_id subscribed, maximum-size messages, a format of 10⁵ fields."""

import struct

import numpy as np
import pytest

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
