"""The command line's arguments: every command, its options and its help (argparse), in one place."""

from __future__ import annotations

import argparse

__all__ = ["AVAILABLE", "PLANNED_COMMANDS", "parser", "version"]

# Commands the architecture promises and later issues add, in data-flow order.
PLANNED_COMMANDS: dict[str, str] = {}
AVAILABLE: dict[str, str] = {
    "commands": "list the commands, available and still to come",
    "demo": "simulate a small fleet, ingest, tune, certify and store every loop pair, export .params, write reports",
    "ingest": "ingest PX4 ULogs, ArduPilot .bin logs, ROS 2 MCAP bags, Motive/Vicon CSV takes into the lake and store",
    "tune": "tune every experiment of the logs (ingesting them first), certify, store and print the runs",
    "backfill": "a fleet's folder of logs: ingest each once (duplicates and bad files listed), tune, store; resumable",
    "retune": "the logs that arrived since each aircraft's last retune: tune, compare with the last gains (drift)",
    "serve": "serve retune on a cron schedule and backfill on demand (Prefect deployments; a local server if none)",
    "report": "HTML report of a run (experiment, Bode and steps against M, certificate, gains) or of the fleet",
    "check": "field check: does an ordinary flight of recommended gains deliver the response they were tuned for?",
    "simulate": "write a synthetic flight (PX4 ULog, and a mocap MCAP bag) for a tuning scenario",
    "store": "results-store administration: `store upgrade`, `store current`",
    "runs": "every tuning run with its status and reason (rejected, uncertified and failed included)",
    "show": "one run in full: certificates (band, binding frequency), warnings, instrument, search trace",
    "gains": "gains versus aircraft configuration over time, from the results store",
    "sql": "analyst SQL (DuckDB) over the lake and the store, read-only",
    "export": "write a QGroundControl .params file, PX4 shell lines or an ArduPilot .parm for a recommended run",
}


def version() -> str:
    """The installed distribution's version."""
    from flows.config import code_version

    return code_version()


class _Version(argparse.Action):
    """``--version``, looked up when asked for (reading the installed metadata costs every command ≈ 25 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"ddtune {version()}")  # on stdout, as argparse's own version action prints
        parser.exit()


def _common(suppress: bool) -> argparse.ArgumentParser:
    # The same options before or after the command; after it they must not reset what came before.
    kw = {"default": argparse.SUPPRESS} if suppress else {}
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="machine-readable output", **kw)
    common.add_argument("--home", help="ddtune's home folder (default $DDTUNE_HOME or ./.ddtune)", **kw)
    common.add_argument("--store", help="store URL (default $DDTUNE_STORE_URL or sqlite:///<home>/store.db)", **kw)
    common.add_argument(
        "--lake", help="lake folder or fsspec URL, e.g. s3://bucket/lake (default $DDTUNE_LAKE or <home>/lake)", **kw
    )
    return common


def _engines(command: argparse.ArgumentParser) -> None:
    """A fleet command's task runner: threads, processes or a Dask cluster (``flows.runners``)."""
    engine = command.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, help="threads running tasks (default one per core)")
    engine.add_argument("--processes", type=int, metavar="N", help="N processes instead of threads")
    engine.add_argument("--dask-address", metavar="HOST:PORT", help="run the tasks on this Dask cluster")
    engine.add_argument("--dask-local", type=int, metavar="N", help="run the tasks on a local Dask cluster of N")


def parser() -> argparse.ArgumentParser:
    """The ``ddtune`` parser (its options accepted before or after the command)."""
    common = _common(suppress=True)
    parser = argparse.ArgumentParser(
        prog="ddtune",
        description="Data-driven retuning of multirotor cascaded PID loops from their own flight logs.",
        parents=[_common(suppress=False)],
    )
    parser.add_argument("--version", action=_Version, help="show ddtune's version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("commands", help=AVAILABLE["commands"], parents=[common])
    store = sub.add_parser("store", help=AVAILABLE["store"], parents=[common])
    store.add_argument("action", choices=["upgrade", "current"])
    output = argparse.ArgumentParser(add_help=False)
    output.add_argument("--format", choices=["table", "csv", "parquet"], default="table")
    output.add_argument("--out", help="write to this file instead of standard output (needed for parquet)")
    gains = sub.add_parser("gains", help=AVAILABLE["gains"], parents=[common, output])
    gains.add_argument("--aircraft", help="stable aircraft id or name")
    gains.add_argument("--config", help="configuration fingerprint")
    gains.add_argument("--param", help="a PX4 parameter name, as `ddtune gains` lists them")
    gains.add_argument("--since", help="only logs that started at or after this UTC date (YYYY-MM-DD or ISO 8601)")
    gains.add_argument("--status", default="recommended", help="run status to show, or 'all'")
    gains.add_argument("--autopilot", choices=["px4", "ardupilot"], help="only runs of this autopilot's logs")
    runs = sub.add_parser("runs", help=AVAILABLE["runs"], parents=[common, output])
    runs.add_argument("--aircraft", help="stable aircraft id or name")
    runs.add_argument("--status", help="only runs with this status (e.g. rejected)")
    show = sub.add_parser("show", help=AVAILABLE["show"], parents=[common])
    show.add_argument("run_id", type=int, metavar="RUN")
    sql = sub.add_parser("sql", help=AVAILABLE["sql"], parents=[common, output])
    sql.add_argument("query", help='one SELECT, e.g. "SELECT parameter, avg(value) FROM gain GROUP BY 1"')
    ingest = sub.add_parser("ingest", help=AVAILABLE["ingest"], parents=[common])
    ingest.add_argument("paths", nargs="+", help="files, or folders searched for .ulg/.mcap/.csv")
    ingest.add_argument("--aircraft", help="aircraft id for logs without sys_uuid (SITL) and for mocap files")
    ingest.add_argument(
        "--pair-with", metavar="LOG", help="flight log (.ulg path or lake log id) to align the mocap files to"
    )
    ingest.add_argument("--body", help="the mocap rigid body (or topic) to pair, when the file has several")
    ingest.add_argument("--units", choices=["m", "mm"], help="mocap length units (default: the file's, else m)")
    ingest.add_argument(
        "--up", choices=["z", "y"], help="mocap up axis of CSV takes (default: y for Motive, z for Vicon)"
    )
    ingest.add_argument(
        "--decoder",
        choices=["auto", "fast", "pyulog"],
        default="auto",
        help="ULog reader: ddtune's fast decoder, pyulog, or auto (fast; pyulog where fast cannot read a file exactly)",
    )
    from simulate.scenarios import SCENARIOS, SYSTEMID_SCENARIOS

    simulate = sub.add_parser("simulate", help=AVAILABLE["simulate"], parents=[common])
    simulate.add_argument(
        "scenario", choices=sorted(SCENARIOS) + sorted(SYSTEMID_SCENARIOS), help="the experiment to simulate"
    )
    simulate.add_argument(
        "--out", required=True, help="folder for <scenario>.ulg (.bin: ArduCopter), .mcap and .truth.json"
    )
    simulate.add_argument("--seed", type=int, default=0, help="seeds the excitation and the noise (default 0)")
    simulate.add_argument(
        "--duration", type=float, help="seconds of excitation (default the scenario's; ArduCopter: SID_T_REC)"
    )
    simulate.add_argument(
        "--profile", choices=["high-rate", "default"], default="high-rate", help="SDLOG_PROFILE to log with"
    )
    simulate.add_argument(
        "--mocap-offset", type=float, default=0.0373, help="seconds the mocap recording starts after the log"
    )
    simulate.add_argument(
        "--attitude",
        choices=["estimator", "true"],
        help="logged attitude: the estimator's (∫ measured rate, weakly corrected; in-flight default) or the true one",
    )
    simulate.add_argument(
        "--lead", type=float, default=2.0, help="seconds of hover before and after the excitation (0: all experiment)"
    )
    simulate.add_argument(
        "--params",
        metavar="FILE",
        help="fly these parameters: a QGroundControl .params file or an ArduPilot .parm (e.g. what ddtune export "
        "wrote), over the simulator's defaults",
    )
    simulate.add_argument(
        "--sys-uuid",
        metavar="HEX",
        help="the aircraft's sys_uuid, or an ArduCopter's board UID (24 hex digits; default from the seed): the "
        "same aircraft as an earlier simulated flight",
    )
    export = sub.add_parser("export", help=AVAILABLE["export"], parents=[common])
    export.add_argument("run_id", type=int)
    export.add_argument(
        "--format",
        choices=["qgc", "px4-shell", "ardupilot"],
        help="qgc (.params), px4-shell (param set lines) or ardupilot (.parm NAME,VALUE for Mission Planner and "
        "MAVProxy); default: the run's autopilot's (ardupilot for an ArduPilot log, or an --out ending .parm/.param)",
    )
    export.add_argument("--vehicle-id", type=int, default=1, help="MAVLink system id, 1–255")
    export.add_argument("--out", help="write to this file instead of standard output")
    export.add_argument("--force", action="store_true", help="export a run that is not 'recommended'")
    tune = sub.add_parser("tune", help=AVAILABLE["tune"], parents=[common])
    tune.add_argument("logs", nargs="+", metavar="LOG", help=".ulg files or folders (ingested first) or lake log ids")
    tune.add_argument("--spec", help="spec TOML (default <log>.ddtune.toml, else the nearest ddtune.toml)")
    tune.add_argument("--aircraft", help="aircraft id for logs without sys_uuid")
    tune.add_argument("--flow", action="store_true", help="run as a Prefect flow (recorded by Prefect)")
    report = sub.add_parser("report", help=AVAILABLE["report"], parents=[common])
    report.add_argument("run", nargs="?", type=int, metavar="RUN_ID", help="the run (see ddtune runs)")
    report.add_argument("--fleet", action="store_true", help="the fleet's page instead: gains over time per aircraft")
    report.add_argument("--aircraft", help="with --fleet: only this aircraft (id or name)")
    report.add_argument("--out", required=True, help="the HTML file to write")
    check = sub.add_parser("check", help=AVAILABLE["check"], parents=[common])
    check.add_argument("logs", nargs="+", metavar="LOG", help=".ulg files or folders of ordinary flights")
    check.add_argument("--aircraft", help="aircraft id for logs without sys_uuid")
    backfill = sub.add_parser("backfill", help=AVAILABLE["backfill"], parents=[common])
    backfill.add_argument("root", metavar="DIR", help="the fleet's log folder, or an fsspec URL (s3://bucket/prefix)")
    backfill.add_argument(
        "--glob", default="**/*", help="which files under DIR (default every .ulg and .bin at any depth; mocap beside)"
    )
    backfill.add_argument("--spec", help="spec TOML for every log (default each log's nearest ddtune.toml)")
    backfill.add_argument("--aircraft", help="aircraft id for logs without sys_uuid")
    _engines(backfill)
    retune = sub.add_parser("retune", help=AVAILABLE["retune"], parents=[common])
    retune.add_argument("--from", dest="source", metavar="DIR", help="the fleet's incoming folder or URL "
                        "(default [retune] source in <home>/ddtune.toml)")  # fmt: skip
    retune.add_argument("--aircraft", help="only this aircraft (id or name)")
    retune.add_argument("--since", help="only logs that started at or after this date (YYYY-MM-DD or ISO 8601)")
    retune.add_argument("--drift-threshold", type=float, metavar="X",
                        help="flag a gain that moved by more than X since its last tuning "
                        "(default each log's spec's [drift] threshold, else 0.25)")  # fmt: skip
    _engines(retune)
    serve = sub.add_parser("serve", help=AVAILABLE["serve"], parents=[common])
    serve.add_argument("--from", dest="source", metavar="DIR", help="the fleet's incoming folder or URL "
                       "(default [retune] source in <home>/ddtune.toml)")  # fmt: skip
    serve.add_argument("--cron", default="0 3 * * *", help="when retune runs (default every night at 03:00 UTC)")
    demo = sub.add_parser("demo", help=AVAILABLE["demo"], parents=[common])
    demo.add_argument("--out", help="folder for the simulated flights and parameter files (default <home>/demo)")
    for name, text in PLANNED_COMMANDS.items():
        sub.add_parser(name, help=f"(not yet available) {text}", add_help=False)
    return parser
