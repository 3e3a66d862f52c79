"""The ``ddtune`` command line: argparse, a dispatch table and output formatting; the work is in ``flows.work``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["PLANNED_COMMANDS", "main"]

# Commands the architecture promises and later issues add, in data-flow order.
PLANNED_COMMANDS: dict[str, str] = {
    "report": "HTML report: Bode and step responses against the reference model",
}
AVAILABLE: dict[str, str] = {
    "commands": "list the commands, available and still to come",
    "demo": "simulate a small fleet, ingest, tune, certify and store every loop pair, export the .params files",
    "ingest": "ingest PX4 ULogs, ROS 2 MCAP pose bags and Motive/Vicon CSV takes into the lake and the store",
    "tune": "tune every experiment of the logs (ingesting them first), certify, store and print the runs",
    "simulate": "write a synthetic flight (PX4 ULog, and a mocap MCAP bag) for a tuning scenario",
    "store": "results-store administration: `store upgrade`, `store current`",
    "gains": "gains versus aircraft configuration over time, from the results store",
    "sql": "analyst SQL (DuckDB) over the lake and the store, read-only",
    "export": "write a QGroundControl .params file or PX4 shell lines for a recommended tuning run",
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
    common.add_argument("--lake", help="lake folder (default <home>/lake)", **kw)
    return common


def _parser() -> argparse.ArgumentParser:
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
    gains.add_argument("--param", help="PX4 parameter name, e.g. MC_PITCHRATE_P")
    gains.add_argument("--since", help="only logs that started at or after this UTC date (YYYY-MM-DD or ISO 8601)")
    gains.add_argument("--status", default="recommended", help="run status to show, or 'all'")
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
        help="ULog reader: ddtune's fast decoder, pyulog, or auto (fast from 16 MB; the lake is the same)",
    )
    from simulate.scenarios import SCENARIOS

    simulate = sub.add_parser("simulate", help=AVAILABLE["simulate"], parents=[common])
    simulate.add_argument("scenario", choices=sorted(SCENARIOS), help="the experiment to simulate")
    simulate.add_argument("--out", required=True, help="folder for <scenario>.ulg, .mcap and .truth.json")
    simulate.add_argument("--seed", type=int, default=0, help="seeds the excitation and the noise (default 0)")
    simulate.add_argument("--duration", type=float, help="seconds of excitation (default the scenario's)")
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
    export = sub.add_parser("export", help=AVAILABLE["export"], parents=[common])
    export.add_argument("run_id", type=int)
    export.add_argument("--format", choices=["qgc", "px4-shell"], default="qgc")
    export.add_argument("--vehicle-id", type=int, default=1, help="MAVLink system id, 1–255")
    export.add_argument("--out", help="write to this file instead of standard output")
    export.add_argument("--force", action="store_true", help="export a run that is not 'recommended'")
    tune = sub.add_parser("tune", help=AVAILABLE["tune"], parents=[common])
    tune.add_argument("logs", nargs="+", metavar="LOG", help=".ulg files or folders (ingested first) or lake log ids")
    tune.add_argument("--spec", help="spec TOML (default <log>.ddtune.toml, else the nearest ddtune.toml)")
    tune.add_argument("--aircraft", help="aircraft id for logs without sys_uuid")
    tune.add_argument("--flow", action="store_true", help="run as a Prefect flow (recorded by Prefect)")
    demo = sub.add_parser("demo", help=AVAILABLE["demo"], parents=[common])
    demo.add_argument("--out", help="folder for the simulated flights and .params files (default <home>/demo)")
    for name, text in PLANNED_COMMANDS.items():
        sub.add_parser(name, help=f"(not yet available) {text}", add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ddtune`` console script; returns the process exit code."""
    args, rest = _parser().parse_known_args(argv)
    if args.command in (None, "commands"):
        return _commands(args.json)
    if args.command in PLANNED_COMMANDS:
        return _fail(
            args.json, f"ddtune {args.command}: not available yet in ddtune {version()} (see 'ddtune commands')"
        )
    if rest:
        return _fail(args.json, f"ddtune {args.command}: unrecognised arguments {' '.join(rest)}")
    from store.errors import ReadOnlyError, StoreQueryError, StoreSchemaError

    try:
        return _run(args)
    except BrokenPipeError:
        # the reader went away (`ddtune … | head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (StoreSchemaError, StoreQueryError, ReadOnlyError, LookupError) as exc:
        return _fail(args.json, f"ddtune {args.command}: {exc}")
    except Exception as exc:  # a query's or a library's error is a message; anything else is a bug, logged
        if type(exc).__module__.split(".")[0] in ("duckdb", "_duckdb"):
            return _fail(args.json, f"ddtune {args.command}: {str(exc).splitlines()[0]}")
        return _unexpected(args, exc)


def _run(args: argparse.Namespace) -> int:
    from flows.config import Settings

    settings = Settings.resolve(args.home, args.lake, args.store)
    return _COMMANDS[args.command](args, settings)


def _store(args: argparse.Namespace, settings) -> int:
    from store import migrate

    engine = settings.engine(for_upgrade=True)
    if args.action == "upgrade":
        before = migrate.current(engine)
        migrate.upgrade(engine)
        message = {"before": before, "after": migrate.current(engine), "head": migrate.head()}
    else:
        message = {"current": migrate.current(engine), "head": migrate.head()}
    print(json.dumps(message) if args.json else ", ".join(f"{k}: {v}" for k, v in message.items()))
    return 0


def _gains(args: argparse.Namespace, settings) -> int:
    from store import queries

    frame = queries.gains_over_time(
        settings.engine(),
        aircraft=args.aircraft,
        configuration=args.config,
        parameter=args.param,
        since=args.since,
        status=None if args.status == "all" else args.status,
    )
    return _emit(frame, args)


def _sql(args: argparse.Namespace, settings) -> int:
    from ingest.lake import channel_views
    from store import sql

    views = channel_views(settings.lake)
    allowed = [settings.lake] if settings.lake.is_dir() else []
    return _emit(sql.run_sql(settings.engine(), args.query, views, allowed), args)


def _export(args: argparse.Namespace, settings) -> int:
    from store import export

    engine = settings.engine()
    text = export.export_run(engine, args.run_id, args.format, vehicle_id=args.vehicle_id, force=args.force)
    if args.out:
        Path(args.out).write_text(text)
    if args.json:
        print(
            json.dumps(
                {
                    "run": args.run_id,
                    "format": args.format,
                    "out": args.out,
                    "parameters": dict(export.changed_gains(engine, args.run_id)),
                }
            )
        )
    elif not args.out:
        sys.stdout.write(text)
    return 0


def _ingest(args: argparse.Namespace, settings) -> int:
    """Exit 0 when every input was ingested (damaged ones included), 1 when some could not be."""
    from flows import work

    engine = settings.engine()
    pair_with = None
    if args.pair_with:
        try:
            pair_with = work.flight_log_id(args.pair_with, settings.lake, engine, args.aircraft)
        except (ValueError, OSError) as exc:
            return _fail(args.json, f"ddtune ingest: --pair-with {args.pair_with}: {exc}")
    done, failed = work.ingest_paths(
        args.paths,
        settings.lake,
        engine,
        aircraft_id=args.aircraft,
        units=args.units,
        up=args.up,
        pair_with=pair_with,
        body=args.body,
        decoder=args.decoder,
    )
    if not done and not failed:
        return _fail(args.json, f"ddtune ingest: no logs (.ulg, .mcap, .csv) in {' '.join(args.paths)}", code=1)
    if args.json:
        print(json.dumps({"lake": str(settings.lake), "ingested": done, "failed": failed}))
    else:
        for d in done:
            print(_ingest_line(d))
        for f in failed:
            print(f"{f['path']}: not ingested: {f['reason']}", file=sys.stderr)
    return 1 if failed else 0


def _ingest_line(d: dict) -> str:
    state = "already in the lake" if d["already_ingested"] else f"{len(d['groups'])} channel groups"
    q = d["quality"]
    damage = []
    if q.get("file_corruption"):
        damage.append("corrupted messages skipped")
    if q.get("truncated"):
        damage.append(f"truncated ({q.get('truncated_bytes', 0)} bytes lost)")
    if q.get("dropouts"):
        damage.append(f"{q['dropouts']} dropouts ({q.get('dropout_seconds', 0):.3f} s)")
    paired = d.get("paired")
    if paired:
        state += (
            f"; aligned to log {paired['flight_log_id']}: offset {1e3 * paired['offset_s']:.1f} ms,"
            f" correlation {paired['quality']:.2f}"
        )
    if d.get("start_utc_source") == "file_mtime":
        state += "; start time guessed from the file's modification time"
    tail = f" (damaged: {', '.join(damage)}; recorded)" if damage else ""
    return f"{d['path']}: log {d['log_id']}, aircraft {d['aircraft_id']}, {state}{tail}"


def _tune(args: argparse.Namespace, settings) -> int:
    """Exit 0 when every input was processed (a rejected tuning is a result), 1 when some input failed."""
    from flows import work

    if args.flow:
        from flows.tune_flow import tune_flow

        result = tune_flow(
            [str(x) for x in args.logs], str(settings.home), str(settings.lake), settings.store_url, args.spec,
            args.aircraft,
        )
    else:
        result = work.tune_paths(args.logs, settings, spec=args.spec, aircraft_id=args.aircraft)
    _print_runs(result, args.json)
    return 1 if result["failed"] else 0


def _demo(args: argparse.Namespace, settings) -> int:
    from flows.demo_flow import demo_flow

    out = Path(args.out) if args.out else settings.home / "demo"
    run = lambda: demo_flow(str(out), str(settings.home), str(settings.lake), settings.store_url)  # noqa: E731
    if not args.json and sys.stderr.isatty():
        from rich.console import Console  # Prefect's dependency; a status line on a terminal, never in JSON

        with Console(stderr=True).status("ddtune demo: simulating 5 flights, ingesting, tuning, certifying…"):
            result = run()
    else:
        result = run()
    _print_runs(result, args.json)
    if not args.json and result.get("exports"):
        print("\n.params files (ddtune export RUN --out FILE):")
        for run_id, path in result["exports"].items():
            print(f"  run {run_id}: {path}")
    return 1 if result["failed"] else 0


def _print_runs(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, default=str))
        return
    head = (
        f"{'run':>4}  {'aircraft':<14} {'loop pair':<15} {'kind':<22} {'status':<15} {'margin':>6} {'cost J_i':>9}"
        f" {'ω_n i/o':>11}  gains (tuned ← in log)"
    )
    if result["runs"]:
        print(head)
        print("-" * len(head))
    for r in result["runs"]:
        margin = r["certificate"].get("margin")
        shown = ", ".join(
            f"{k} {v:.4g} ← {r['previous'][k]:.4g}" if r["previous"].get(k) is not None else f"{k} {v:.4g}"
            for k, v in r["gains"].items()
            if not k.endswith("RATE_K")
        )
        wn = r.get("wn") or {}
        bandwidths = "/".join(format(wn[k], ".3g") if wn.get(k) is not None else "–" for k in ("inner", "outer"))
        print(
            f"{r['run_id']:>4}  {(r['aircraft_name'] or r['aircraft']):<14.14} {r['loop']:<15} {r['kind']:<22} "
            f"{r['status']:<15} {margin if margin is None else format(margin, '.2f'):>6} "
            f"{_number(r.get('cost', {}).get('inner')):>9} {bandwidths:>11}  {shown}"
        )
        if r["status"] != "recommended":
            print(f"      {r['reason']}")
    for f in result["failed"]:
        what = f"{f['loop']} not tuned" if f.get("loop") else "not tuned"
        print(f"{f.get('path') or f.get('log_id')}: {what}: {f['reason']}", file=sys.stderr)


def _simulate(args: argparse.Namespace, settings) -> int:
    from simulate.logs import write_scenario

    if args.duration is not None and not args.duration > 0:
        return _fail(args.json, f"ddtune simulate: --duration {args.duration:g}: must be > 0 seconds")
    if not args.lead >= 0:
        return _fail(args.json, f"ddtune simulate: --lead {args.lead:g}: must be >= 0 seconds")
    if args.seed < 0:
        return _fail(args.json, f"ddtune simulate: --seed {args.seed}: must be a whole number >= 0")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        return _fail(args.json, f"ddtune simulate: --out {out}: exists and is not a folder; give a folder instead")
    logs = write_scenario(
        args.scenario,
        args.out,
        seed=args.seed,
        duration=args.duration,
        profile=args.profile,
        offset_s=args.mocap_offset,
        attitude=args.attitude,
        lead=args.lead,
    )
    written = {"ulog": str(logs.ulog), "mcap": str(logs.mcap) if logs.mcap else None, "truth": str(logs.truth)}
    if args.json:
        print(json.dumps({**written, "mocap_offset_s": logs.mocap_offset_s}))
    else:
        for kind, path in written.items():
            if path:
                print(f"{kind}: {path}")
    return 0


def _emit(frame, args: argparse.Namespace) -> int:
    if frame.empty and not args.json and args.format == "table" and args.command == "gains":
        filters = {k: getattr(args, k) for k in ("aircraft", "config", "param", "since", "status") if getattr(args, k)}
        shown = ", ".join(f"--{k} {v}" for k, v in filters.items()) or "none"
        print(f"no gains match (filters: {shown})", file=sys.stderr)
        return 0
    if args.json:
        print(frame.to_json(orient="records", date_format="iso"))
        return 0
    if args.format == "parquet":
        if not args.out:
            return _fail(False, f"ddtune {args.command}: --format parquet needs --out FILE")
        frame.to_parquet(args.out, index=False)
        return 0
    text = frame.to_csv(index=False) if args.format == "csv" else (frame.to_string(index=False) + "\n")
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


def _commands(as_json: bool) -> int:
    if as_json:
        print(json.dumps({"version": version(), "available": AVAILABLE, "planned": PLANNED_COMMANDS}))
        return 0
    print(f"ddtune {version()}\n\navailable:")
    for name, text in AVAILABLE.items():
        print(f"  {name:<10} {text}")
    print("\nstill to come:")
    for name, text in PLANNED_COMMANDS.items():
        print(f"  {name:<10} {text}")
    return 0


def _number(x) -> str:
    return "" if x is None else f"{x:.3g}"


def _fail(as_json: bool, message: str, code: int = 2) -> int:
    if as_json:
        print(json.dumps({"error": message}))
    else:
        print(message, file=sys.stderr)
    return code


def _unexpected(args: argparse.Namespace, exc: BaseException) -> int:
    """One line for the user; the full trace into <home>/logs/ for a bug report."""
    import traceback
    from datetime import UTC, datetime

    from flows.config import Settings

    folder = Settings.resolve(getattr(args, "home", None)).home / "logs"
    where = folder / f"error-{datetime.now(UTC):%Y%m%dT%H%M%S}.txt"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        where.write_text("".join(traceback.format_exception(exc)), encoding="utf-8")
        saved = f"; the full trace is in {where}"
    except OSError:
        saved = ""
    return _fail(args.json, f"ddtune {args.command}: unexpected {type(exc).__name__}: {exc}{saved}", code=1)


_COMMANDS = {
    "store": _store,
    "gains": _gains,
    "sql": _sql,
    "export": _export,
    "ingest": _ingest,
    "tune": _tune,
    "demo": _demo,
    "simulate": _simulate,
}


if __name__ == "__main__":
    raise SystemExit(main())
