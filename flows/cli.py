"""The ``ddtune`` command line: version, and the commands later issues add."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from importlib import metadata

__all__ = ["PLANNED_COMMANDS", "main"]

# Commands the architecture promises, in data-flow order; each arrives with its issue.
PLANNED_COMMANDS: dict[str, str] = {
    "ingest": "ingest PX4 ULog / MCAP / mocap CSV logs into the Parquet lake",
    "tune": "tune a dataset's loops (VRFT, CbT, unfalsification) and store the run",
    "gains": "gains versus aircraft configuration over time, from the results store",
    "sql": "analyst SQL (DuckDB) over the lake and the store, read-only",
    "export": "write a QGroundControl .params file or PX4 shell lines for a tuning run",
    "report": "HTML report: Bode and step responses against the reference model",
    "store": "results-store administration (store upgrade)",
    "demo": "simulate flights, ingest, tune and report, end to end on the embedded defaults",
}


def version() -> str:
    """The installed distribution's version."""
    try:
        return metadata.version("ddtune")
    except metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "0+unknown"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ddtune",
        description="Data-driven retuning of multirotor cascaded PID loops from their own flight logs.",
    )
    parser.add_argument("--version", action="version", version=f"ddtune {version()}")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("commands", help="list the commands, available and still to come")
    for name, text in PLANNED_COMMANDS.items():
        sub.add_parser(name, help=f"(not yet available) {text}", add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ddtune`` console script; returns the process exit code."""
    args, _rest = _parser().parse_known_args(argv)
    if args.command in (None, "commands"):
        if args.json:
            print(json.dumps({"version": version(), "available": ["commands"], "planned": PLANNED_COMMANDS}))
            return 0
        print(f"ddtune {version()}\n\navailable:\n  commands   list the commands\n\nstill to come:")
        for name, text in PLANNED_COMMANDS.items():
            print(f"  {name:<10} {text}")
        return 0
    message = f"ddtune {args.command}: not available yet in ddtune {version()} (see 'ddtune commands')"
    if args.json:
        print(json.dumps({"error": message}))
    else:
        print(message, file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
