"""Compiled walks over a ULog's data section: framing, counting, and gathering data messages into columns.

The ULog format (PX4 docs, "ULog File Format") frames every message with a 3-byte header, a
little-endian uint16 payload size and a uint8 type; a data message (``D``) starts its payload with
a uint16 msg_id. Following the chain of sizes is inherently sequential, so it is compiled (numba,
``cache=True`` into the user's cache folder: a fresh process loads it, never re-compiles). Each walk
covers ``[pos, stop)`` and returns the offset of the first message starting at or after ``stop``,
so that callers can walk a large file in chunks and release the pages they have walked.

Every walk stops at the first message that does not fit the file (a log cut mid-message): its
start is returned, ``end`` being the file's length. Status codes in ``state[0]``: 0 fine,
:data:`BAD_TYPE` (a type the fast path does not read), :data:`UNSUBSCRIBED` (a data message before
its subscription), :data:`BAD_SIZE` (a data message whose size is not its format's); ``state[1]``
is the offset of the offending message.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "BAD_SIZE",
    "BAD_TYPE",
    "DATA_SECTION_TYPES",
    "UNSUBSCRIBED",
    "count_data",
    "gather_columns",
    "list_other_messages",
]

BAD_TYPE, UNSUBSCRIBED, BAD_SIZE = 1, 2, 3


def _cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return str(Path(base) / "ddtune" / "numba")


# numba reads its cache location when it is first imported; a user's own NUMBA_CACHE_DIR wins
os.environ.setdefault("NUMBA_CACHE_DIR", _cache_dir())

import numba  # noqa: E402  (after the cache folder is set)
import numpy as np  # noqa: E402

_D = 68  # ord("D")
_A = 65  # ord("A")
# the message types the data section may hold and the fast path reads: A C D I L M O P Q S
DATA_SECTION_TYPES = np.zeros(256, np.bool_)
for _t in b"ACDILMOPQS":
    DATA_SECTION_TYPES[_t] = True


@numba.njit(cache=True, nogil=True)
def _size(buf, pos):
    return np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)


@numba.njit(cache=True, nogil=True)
def _load(buf, at, width):
    """A little-endian unsigned integer of ``width`` bytes at ``buf[at]`` (compiled to one load)."""
    v = np.uint64(0)
    for b in range(width):
        v |= np.uint64(buf[at + b]) << np.uint64(8 * b)
    return v


@numba.njit(cache=True, nogil=True)
def _stopped(state, code, pos):
    """Record why a walk stopped at ``pos`` (``state[0]`` the code, ``state[1]`` the offset)."""
    state[0] = code
    state[1] = pos
    return pos


@numba.njit(cache=True, nogil=True)
def _fitting_size(buf, pos, end):
    """The payload size of the message at ``pos``, or -1 when its header or payload runs past ``end``."""
    if pos + 3 > end:
        return -1
    size = _size(buf, pos)
    return size if pos + 3 + size <= end else -1


@numba.njit(cache=True, nogil=True)
def list_other_messages(buf, pos, stop, end, read, out, state):  # pragma: no cover - compiled
    """Offsets of the messages that are not data messages, into ``out`` while it has room.

    ``state[2]`` counts them all (a second call with a larger ``out`` collects the rest);
    ``state[0]`` is :data:`BAD_TYPE` at a type outside ``read`` or a zero size or type.
    """
    n = state[2]
    while pos < stop:
        size = _fitting_size(buf, pos, end)
        if size < 0:
            break
        kind = buf[pos + 2]
        if kind != _D:
            if size == 0 or not read[kind]:
                return _stopped(state, BAD_TYPE, pos)
            if n < out.shape[0]:
                out[n] = pos
            n += 1
        pos += 3 + size
    state[2] = n
    return pos


@numba.njit(cache=True, nogil=True)
def count_data(buf, pos, stop, end, sizes, ts_offsets, active, counts, other_ts, last_ts, state):  # pragma: no cover
    """Count each subscription's data messages and check them; stamp every other message.

    ``sizes[msg_id]`` is the payload size a subscription's data messages must have (its format's,
    without the msg_id), ``ts_offsets[msg_id]`` where its uint64 timestamp lies. A subscription is
    ``active`` from its ``A`` message on. ``other_ts[k]`` receives, for the k-th non-data message
    (in file order; ``state[3]`` is k), the largest data timestamp before it (the
    log's running "last timestamp", which changed parameters and dropouts are stamped with);
    ``other_ts`` (uint64) has room for every non-data message (:func:`list_other_messages` counted
    them); ``last_ts[0]`` (uint64, as ULog timestamps are) carries that running value between chunks.
    """
    k = state[3]
    last = last_ts[0]
    while pos < stop:
        size = _fitting_size(buf, pos, end)
        if size < 0:
            break
        kind = buf[pos + 2]
        if kind == _D:
            if size < 2:
                return _stopped(state, BAD_SIZE, pos)
            msg_id = _size(buf, pos + 3)
            if not active[msg_id]:
                return _stopped(state, UNSUBSCRIBED, pos)
            if size - 2 != sizes[msg_id]:
                return _stopped(state, BAD_SIZE, pos)
            counts[msg_id] += 1
            at = pos + 5 + ts_offsets[msg_id]
            ts = _load(buf, at, 8)
            if ts > last:
                last = ts
        else:
            if kind == _A and size >= 3:
                active[_size(buf, pos + 4)] = True
            other_ts[k] = last
            k += 1
        pos += 3 + size
    state[3] = k
    last_ts[0] = last
    return pos


@numba.njit(cache=True, nogil=True)
def gather_columns(
    buf, pos, stop, end, slots, first_field, offsets, widths, bases, rows, out8, out16, out32, out64
):  # pragma: no cover
    """Copy every field of the data messages whose ``slots[msg_id]`` ≥ 0 into its own column.

    Slot s's fields are ``first_field[s]`` to ``first_field[s + 1]``; field f lies ``offsets[f]``
    bytes into a record (after the msg_id), is ``widths[f]`` bytes wide (1, 2, 4 or 8), and its
    column starts ``bases[f]`` bytes into the output buffer, whose ``out8``…``out64`` are views
    (bases are multiples of 8); ``rows[s]`` counts the records copied so far. Columns come out
    contiguous, in file order: each is a numpy array of its field's type, read in place.
    """
    while pos < stop:
        size = _fitting_size(buf, pos, end)
        if size < 0:
            break
        if buf[pos + 2] == _D:
            s = slots[_size(buf, pos + 3)]
            if s >= 0:
                row = rows[s]
                src = pos + 5
                for f in range(first_field[s], first_field[s + 1]):
                    w = widths[f]
                    a = src + offsets[f]
                    if w == 4:
                        out32[bases[f] // 4 + row] = np.uint32(_load(buf, a, 4))
                    elif w == 8:
                        out64[bases[f] // 8 + row] = _load(buf, a, 8)
                    elif w == 1:
                        out8[bases[f] + row] = buf[a]
                    else:
                        out16[bases[f] // 2 + row] = np.uint16(_load(buf, a, 2))
                rows[s] = row + 1
        pos += 3 + size
    return pos
