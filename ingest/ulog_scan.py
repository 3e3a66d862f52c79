"""Framing a ULog's data section with numpy: every message's offset, found as candidates and verified as a chain.

The ULog format (PX4 docs, "ULog File Format") frames every message with a 3-byte header, a
little-endian uint16 payload size and a uint8 type; a data message (``D``) starts its payload with
a uint16 msg_id. Following the chain of sizes one message at a time is a Python loop (≈ 1 s for
the 2.4 million messages of a 98 MB log) or compiled code (numba's was ≈ 125 MB of a command's
memory and 0.5 s to load). Instead, a window of the file is read in a few numpy passes:

1. every byte offset whose type byte is one the data section may hold, whose message fits the
   segment, is a candidate (the true message starts, and bytes inside payloads that look alike);
2. a candidate that no other candidate's end points at is dropped (most of the false ones);
3. each remaining candidate's end is looked up among the candidates: along the true chain it is
   almost always the next candidate, and the few false candidates left are jumped over.

The result is exact: every message of the chain is the end of the one before it, from the
window's first message on. The chain stops at a message that does not fit (``stop``, a log cut
mid-message) or at one whose type the data section cannot hold or of size zero (``bad_type``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

__all__ = ["DATA", "DATA_SECTION_TYPES", "SUBSCRIBE", "Framing", "frame", "u16_at", "u64_at"]

DATA, SUBSCRIBE = ord("D"), ord("A")
# the message types the data section may hold and the fast path reads: A C D I L M O P Q S
DATA_SECTION_TYPES = np.zeros(256, np.bool_)
for _t in b"ACDILMOPQS":
    DATA_SECTION_TYPES[_t] = True
_LOWEST, _SPAN = min(b"ACDILMOPQS"), max(b"ACDILMOPQS") - min(b"ACDILMOPQS")
_PEELS = 3  # rounds of dropping candidates nothing points at: each leaves fewer false ones to jump over
_WINDOW = 4 << 20  # bytes of message starts framed at once: bounds the passes' temporary arrays


@dataclass(frozen=True)
class Framing:
    """The messages of ``[start, end)`` that fit, in file order, and where and why the chain stopped."""

    data: np.ndarray  # int64: each data message's offset
    others: np.ndarray  # int64: each other message's offset
    stop: int  # the first message not in ``data`` or ``others`` (``end`` when every message fits)
    bad_type: bool  # the message at ``stop`` fits but cannot be in a data section (its type, or size 0)


def u16_at(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The little-endian uint16 at each offset ``at`` of ``buf``, as int64."""
    return buf[at].astype(np.int64) | (buf[at + 1].astype(np.int64) << 8)


def u64_at(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The little-endian uint64 at each offset ``at`` of ``buf``."""
    rows = np.lib.stride_tricks.sliding_window_view(buf, 8)[at]  # (n, 8) bytes, copied once
    return rows.view("<u8").reshape(-1)


def frame(buf: np.ndarray, start: int, end: int, release: Callable[[int], None] | None = None) -> Framing:
    """The chain of messages from ``start`` that fit before ``end``, with what stopped it.

    ``release(offset)`` is told, window by window, that the bytes before ``offset`` are framed.
    The next window's candidates are found on a second thread while this one's chain is read
    (numpy releases the GIL in its passes).

    Examples
    --------
    >>> import numpy as np
    >>> msgs = [b"\\x02\\x00D\\x01\\x00", b"\\x03\\x00L\\x06ab", b"\\x01\\x00O\\x00"]
    >>> framing = frame(np.frombuffer(b"".join(msgs), np.uint8), 0, 16)
    >>> framing.data.tolist(), framing.others.tolist(), framing.stop, framing.bad_type
    ([0], [5, 11], 15, False)
    """
    data: list[np.ndarray] = []
    others: list[np.ndarray] = []

    def found(offsets: np.ndarray) -> None:  # split as found: the offsets are never all held twice
        is_data = buf[offsets + 2] == DATA
        data.append(offsets[is_data])
        others.append(offsets[~is_data])

    pos = start
    grid = range(start, end, _WINDOW)
    with ThreadPoolExecutor(1, thread_name_prefix="ddtune-frame") as pool:  # the next window's candidates
        ahead = deque(pool.submit(_candidates, buf, g, min(g + _WINDOW, end), end) for g in grid[:2])
        for k, window in enumerate(grid):
            stop = min(window + _WINDOW, end)
            starts, ends = ahead.popleft().result()
            if k + 2 < len(grid):
                ahead.append(pool.submit(_candidates, buf, grid[k + 2], min(grid[k + 2] + _WINDOW, end), end))
            if pos >= stop:
                continue  # a message spanned the window
            # the window's first messages may have been peeled (what points at them lies before the
            # window): they are walked one by one, the rest read off the candidates
            head = []
            while len(head) < _PEELS and pos < stop and _fits(buf, pos, end) and _holdable(buf, pos):
                head.append(pos)
                pos += 3 + _size(buf, pos)
            found(np.array(head, np.int64))
            if len(head) < _PEELS and pos < stop:
                break  # a message that does not fit or cannot be here
            if pos < stop:
                i = int(np.searchsorted(starts, pos))
                if i == len(starts) or starts[i] != pos:
                    break
                chain, pos = _chain(starts[i:], ends[i:])
                found(chain)
            if release is not None:
                release(pos)
            if pos < stop:
                break  # the chain left the window at a message that is not a candidate
    return Framing(_joined(data), _joined(others), min(pos, end), pos < end and _fits(buf, pos, end))


def _size(buf: np.ndarray, pos: int) -> int:
    """The payload size in the header of the message at ``pos``."""
    return int(buf[pos]) | int(buf[pos + 1]) << 8


def _holdable(buf: np.ndarray, pos: int) -> bool:
    """Whether the message at ``pos`` may be in a data section: its type, and a size unless it is a data message."""
    kind = int(buf[pos + 2])
    return bool(DATA_SECTION_TYPES[kind]) and (kind == DATA or _size(buf, pos) > 0)


def _joined(pieces: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(pieces) if pieces else np.empty(0, np.int64)


def _fits(buf: np.ndarray, pos: int, end: int) -> bool:
    return pos + 3 <= end and pos + 3 + _size(buf, pos) <= end


def _candidates(buf: np.ndarray, pos: int, stop: int, end: int) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) of the candidates in ``[pos, stop)``: a data-section type, a message that fits
    before ``end``, a size other than zero unless it is a data message; then, :data:`_PEELS` times,
    those no candidate ends at dropped (a true message survives unless it is among the window's
    first :data:`_PEELS`, whose predecessors lie before the window)."""
    last = min(stop, end - 2)  # a header needs three bytes
    if last <= pos:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    kinds = buf[pos + 2 : last + 2]
    near = np.flatnonzero(np.less_equal(kinds - np.uint8(_LOWEST), _SPAN))  # one cheap pass over the bytes ...
    near = near[DATA_SECTION_TYPES[kinds[near]]]  # ... then the type table on the few left
    starts = near + pos
    sizes = u16_at(buf, starts)
    ends = starts + 3 + sizes
    keep = (ends <= end) & ((sizes > 0) | (kinds[near] == DATA))
    starts, ends = starts[keep], ends[keep]
    pointed = np.empty(stop - pos, np.bool_)
    for _ in range(_PEELS):
        pointed[:] = False
        pointed[ends[ends < stop] - pos] = True
        keep = pointed[starts - pos]
        starts, ends = starts[keep], ends[keep]
    return starts, ends


def _chain(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, int]:
    """The chain from ``starts[0]`` through the candidates, and the offset it leaves them at."""
    n = len(starts)
    following = np.searchsorted(starts, ends)
    linked = following < n
    linked[linked] = starts[following[linked]] == ends[linked]
    # where the next message is not simply the next candidate (a false one between, or the end)
    breaks = np.flatnonzero(~linked | (following != np.arange(1, n + 1)))
    pieces, k = [], 0
    while True:
        j = int(breaks[np.searchsorted(breaks, k)])  # the last candidate is always a break
        pieces.append(starts[k : j + 1])
        if not linked[j]:
            return np.concatenate(pieces), int(ends[j])
        k = int(following[j])
