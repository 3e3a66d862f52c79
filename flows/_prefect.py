"""Prefect, local and quiet by default: configured here, before Prefect is first imported (its settings
are read then), and re-exported (``from ._prefect import flow, task``) so that no module imports it
unconfigured."""

from __future__ import annotations

import logging
import os

__all__ = [
    "ProcessPoolTaskRunner",
    "ThreadPoolTaskRunner",
    "configure",
    "exponential_backoff",
    "flow",
    "quiet_local_server",
    "serve",
    "task",
]

# Measured on the 2-core machine: a first ephemeral run on a fresh Prefect home needs 15–18 s to
# start its API (20 s is Prefect's default limit); analytics off, nothing sent anywhere.
_DEFAULTS = {
    "DO_NOT_TRACK": "1",
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120",
}
# loggers Prefect's background services use outside the "prefect" tree; the in-process API's
# SQLAlchemy pool logs a cancelled rollback as an ERROR with a traceback when the API shuts down
# while a connection is being returned (seen once in a demo run): Prefect's own database, not ddtune's
_SERVICE_LOGGERS = ("EventsWorker", "APILogWorker", "sqlalchemy.pool")


def configure(verbose: bool | None = None) -> None:
    """Set ddtune's Prefect defaults unless the user set them; quiet unless ``verbose`` (or $DDTUNE_VERBOSE)."""
    verbose = bool(os.environ.get("DDTUNE_VERBOSE")) if verbose is None else verbose
    for key, value in _DEFAULTS.items():
        os.environ.setdefault(key, value)
    if not verbose:
        os.environ.setdefault("PREFECT_LOGGING_LEVEL", "CRITICAL")
        # the in-process API's services log at shutdown (events still in flight): not the user's concern
        os.environ.setdefault("PREFECT_SERVER_LOGGING_LEVEL", "CRITICAL")
        for name in _SERVICE_LOGGERS:
            logging.getLogger(name).setLevel(logging.CRITICAL)


def quiet_local_server() -> None:
    """Start Prefect's temporary API server (a child, on a flow's first call) without the terminal's stderr.

    A Ctrl-C that meets the child while uvicorn's command line starts makes it print "Aborted!"
    beside ddtune's own line; nothing it prints is the user's (a server that fails to start is
    reported by Prefect in this process). Called before a command's first flow when no
    ``PREFECT_API_URL`` is set: the module it imports would be imported by that flow anyway.
    """
    if os.environ.get("PREFECT_API_URL") or os.environ.get("DDTUNE_VERBOSE"):
        return
    from prefect.server.api.server import SubprocessASGIServer

    server = SubprocessASGIServer()  # the singleton a flow's client asks for (port None)
    start = server._run_uvicorn_command

    def start_quietly():
        # the child inherits file descriptor 2 at spawn: point it at /dev/null for that instant only
        saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 2)
        try:
            return start()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            os.close(null)

    server._run_uvicorn_command = start_quietly


configure()

from prefect import flow, serve, task  # noqa: E402
from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner  # noqa: E402
from prefect.tasks import exponential_backoff  # noqa: E402
