"""What third-party readers print (pyulog, pymavlink), captured: one swap of the process's streams at a time.

``contextlib.redirect_stdout`` swaps the process-wide ``sys.stdout``: two threads doing it at once
(a flow's parallel ingest tasks) restore each other's buffers and leave ``sys.stdout`` a StringIO,
which swallowed the demo's output — first with two pyulog reads, then with a pyulog and a DFReader
read under two different locks. Every capture in ddtune goes through :func:`captured`, under one lock.
"""

from __future__ import annotations

import contextlib
import io
import threading
from collections.abc import Iterator

__all__ = ["captured"]

_SWAP = threading.Lock()


@contextlib.contextmanager
def captured(stderr: bool = False) -> Iterator[io.StringIO]:
    """Standard output (and standard error when ``stderr``) into the yielded buffer while inside.

    Examples
    --------
    >>> with captured() as said:
    ...     print("pyulog says")
    >>> said.getvalue()
    'pyulog says\\n'
    """
    buffer = io.StringIO()
    with _SWAP, contextlib.redirect_stdout(buffer):
        if stderr:
            with contextlib.redirect_stderr(buffer):
                yield buffer
        else:
            yield buffer
