"""ULog framing facts both readers share: a message is a 3-byte header (u16 size, u8 type) and its body."""

from __future__ import annotations

__all__ = ["bytes_missing"]


def bytes_missing(data, offset: int, size: int) -> int:
    """How many bytes the message starting at ``offset`` lacks, its header's included (0 at the file's end).

    ``data``: the file's bytes (an mmap, bytes or a uint8 array); ``offset``: where a walk of the
    message headers stopped because the message there does not fit the ``size`` bytes.
    """
    if offset >= size:
        return 0
    length = int(data[offset]) | (int(data[offset + 1]) << 8) if offset + 3 <= size else 0
    return offset + 3 + length - size
