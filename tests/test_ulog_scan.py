"""The numpy framing of a ULog data section equals a message-by-message walk, on streams built to mislead it."""

import numpy as np
import pytest

from ingest import ulog_scan
from ingest.ulog_scan import frame

TYPES = b"ACDILMOPQS"


def _walk(data: bytes, start: int, end: int) -> tuple[list[int], list[int], int, bool]:
    """The reference: one message at a time, as the ULog format frames them."""
    data_offsets, others, pos = [], [], start
    while pos + 3 <= end:
        size, kind = data[pos] | data[pos + 1] << 8, data[pos + 2]
        if pos + 3 + size > end:
            return data_offsets, others, pos, False
        if kind not in TYPES or (size == 0 and kind != ord("D")):
            return data_offsets, others, pos, True
        (data_offsets if kind == ord("D") else others).append(pos)
        pos += 3 + size
    return data_offsets, others, min(pos, end), False


def _stream(rng: np.random.Generator, n: int, lure: float) -> bytes:
    """n messages of random types and sizes whose payloads are noise, copies of real headers, or both."""
    out = bytearray()
    headers: list[bytes] = []
    for _ in range(n):
        kind = TYPES[rng.integers(len(TYPES))] if rng.random() < 0.2 else ord("D")
        size = int(rng.choice([0, 1, 2, 9, 40, 300])) if kind == ord("D") else int(rng.integers(1, 200))
        payload = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        # lures: a payload that holds message headers which would frame a false chain
        while headers and rng.random() < lure and len(payload) > 5:
            at = int(rng.integers(0, len(payload) - 3))
            fake = headers[int(rng.integers(len(headers)))]
            payload[at : at + 3] = fake[: len(payload) - at]
        header = bytes([size & 0xFF, size >> 8, kind])
        headers.append(header)
        out += header + payload
    return bytes(out)


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("lure", [0.0, 0.5, 0.95])
def test_framing_equals_the_message_by_message_walk(seed, lure, monkeypatch):
    monkeypatch.setattr(ulog_scan, "_WINDOW", 4096)  # many windows, chains that cross them
    rng = np.random.default_rng(seed)
    data = _stream(rng, 400, lure)
    for end in (len(data), len(data) - int(rng.integers(1, 50))):  # whole, and cut mid-message
        framing = frame(np.frombuffer(data, np.uint8), 0, end)
        expected_data, expected_others, stop, bad = _walk(data, 0, end)
        assert framing.data.tolist() == expected_data and framing.others.tolist() == expected_others
        assert (framing.stop, framing.bad_type) == (stop, bad)


@pytest.mark.parametrize("seed", range(10))
def test_a_message_the_data_section_cannot_hold_stops_the_chain(seed):
    rng = np.random.default_rng(100 + seed)
    data = bytearray(_stream(rng, 200, 0.5))
    starts = _walk(bytes(data), 0, len(data))[0]
    victim = starts[int(rng.integers(1, len(starts)))]
    data[victim + 2] = int(rng.choice([0, ord("B"), ord("F"), 0xFF]))  # a type only the definitions hold, or none
    framing = frame(np.frombuffer(bytes(data), np.uint8), 0, len(data))
    assert framing.bad_type and framing.stop == victim
    assert framing.data.tolist() == [s for s in starts if s < victim]


def test_an_empty_segment_and_a_header_cut_short():
    buf = np.frombuffer(b"\x05\x00D\x01", np.uint8)  # a header whose message does not fit
    empty = frame(buf, 0, 0)
    assert (empty.data.size, empty.others.size, empty.stop, empty.bad_type) == (0, 0, 0, False)
    cut = frame(buf, 0, 4)
    assert (cut.data.size, cut.stop, cut.bad_type) == (0, 0, False)
    assert frame(buf, 0, 2).stop == 0  # not even a whole header


def test_offsets_are_read_little_endian():
    buf = np.frombuffer(bytes(range(16)), np.uint8)
    assert ulog_scan.u16_at(buf, np.array([0, 3])).tolist() == [0x0100, 0x0403]
    assert ulog_scan.u64_at(buf, np.array([1])).tolist() == [int.from_bytes(bytes(range(1, 9)), "little")]
