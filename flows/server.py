"""A local Prefect server for ``ddtune serve`` when no ``PREFECT_API_URL`` is set: started as a child, stopped with it.

Schedules need a Prefect API that persists (Prefect does not schedule on the temporary API a
single flow run starts), so ``serve`` without a server of the user's starts ``prefect server
start`` in its own process group and points this process at it.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

__all__ = ["CHILDREN", "ServerError", "start_local_server", "stop_children"]

CHILDREN: list[subprocess.Popen] = []  # the servers this process started (a Ctrl-C handler stops them)


class ServerError(RuntimeError):
    """The local Prefect server did not start; the message says what it printed."""


def start_local_server(timeout: float = 120.0, env: dict[str, str] | None = None) -> str:
    """Start ``prefect server start`` on a free local port; its API URL once it answers ``/api/health``.

    ``env``: the server's environment (default this process's; ``PREFECT_HOME`` chooses its database).
    """
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    prefect = Path(sys.executable).with_name("prefect")
    process = subprocess.Popen(
        [str(prefect), "server", "start", "--host", "127.0.0.1", "--port", str(port), "--no-ui", "--analytics-off"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, env=env,
    )  # fmt: skip
    CHILDREN.append(process)
    url = f"http://127.0.0.1:{port}/api"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise ServerError(f"prefect server start exited with {process.returncode} before answering")
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as answer:
                if answer.status == 200:
                    return url
        except OSError:
            time.sleep(0.5)
    stop_children()
    raise ServerError(f"the local Prefect server did not answer within {timeout:g} s")


def stop_children() -> None:
    """Stop every server this process started, their own children included (each has its process group)."""
    for process in CHILDREN:
        try:
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            try:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                pass
    CHILDREN.clear()
