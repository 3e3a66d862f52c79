"""The ``ddtune`` command line: a dispatch table, Ctrl-C and mistakes handled; arguments in ``flows.arguments``,
text in ``flows.render``, the work in ``flows.work``."""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from . import fleet_commands, progress, render
from .arguments import AVAILABLE, PLANNED_COMMANDS, parser, version
from .usage import UsageError, output_file, output_folder, write_text

__all__ = ["PLANNED_COMMANDS", "main"]


INTERRUPTED = "interrupted; nothing half-written, run it again to finish"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ddtune`` console script; returns the process exit code."""
    args, rest = parser().parse_known_args(argv)
    if argv is None:  # the console script, not a caller's main([...]) in its own process
        _stop_on_interrupt(args)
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
    except (UsageError, StoreSchemaError, StoreQueryError, ReadOnlyError, LookupError) as exc:
        return _fail(args.json, f"ddtune {args.command}: {exc}")
    except Exception as exc:  # a query's or a library's error is a message; anything else is a bug, logged
        if type(exc).__module__.split(".")[0] in ("duckdb", "_duckdb"):
            return _fail(args.json, f"ddtune {args.command}: {str(exc).splitlines()[0]}")
        return _unexpected(args, exc)


def _stop_on_interrupt(args: argparse.Namespace) -> None:
    """Ctrl-C (or SIGTERM) ends the command at once with one line and exit 130.

    Stopping at once is safe because every write is atomic: a lake file is written to a hidden
    temporary name and renamed, ``meta.json`` last, and each store write is one transaction that
    the database rolls back if the process dies in it; a re-run skips what was finished. Python's
    KeyboardInterrupt would instead surface wherever the main thread is (inside an import, a
    Prefect engine waiting on a worker thread) and Prefect's local API server, a child process,
    would be left running or dead under a flow that keeps retrying it.
    """
    message = f"{'ddtune ' + args.command if args.command else 'ddtune'}: {INTERRUPTED}"

    def stop(signum: int, _frame) -> None:
        _stop_prefect_server()
        try:
            sys.stdout.flush()
        except Exception:
            pass
        if args.json:
            os.write(1, (json.dumps({"error": message}) + "\n").encode())
        else:
            os.write(2, f"\n{message}\n".encode())
        os._exit(130 if signum == signal.SIGINT else 128 + signum)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)


def _stop_prefect_server() -> None:
    """Kill the local Prefect API server a flow started (a child process that outlives an os._exit)."""
    import subprocess

    if "flows.server" in sys.modules:  # the server `ddtune serve` started
        sys.modules["flows.server"].stop_children()

    server = sys.modules.get("prefect.server.api.server")
    for instance in list(getattr(getattr(server, "SubprocessASGIServer", None), "_instances", {}).values()):
        process = getattr(instance, "server_process", None)
        if process is not None:
            try:
                process.kill()
                process.wait(timeout=1.0)  # reaped here, not left a zombie for init
            except (OSError, subprocess.TimeoutExpired):
                pass


def _run(args: argparse.Namespace) -> int:
    from flows.config import Settings

    settings = Settings.resolve(args.home, args.lake, args.store)
    if args.command not in _STORE_ONLY and not isinstance(settings.lake, Path):  # its bucket first, in one line
        from ingest.location import LocationError, check_reachable

        try:
            check_reachable(settings.lake)
        except LocationError as exc:
            raise UsageError(f"--lake {exc}") from None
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

    rows = queries.gain_rows(
        settings.engine(),
        aircraft=args.aircraft,
        configuration=args.config,
        parameter=args.param,
        since=args.since,
        status=None if args.status == "all" else args.status,
        autopilot=args.autopilot,
    )
    return _emit(rows, queries.GAIN_COLUMNS, args)


def _runs(args: argparse.Namespace, settings) -> int:
    from store import queries

    rows = queries.run_rows(settings.engine(), aircraft=args.aircraft, status=args.status)
    if not rows and not args.json and args.format == "table":
        filters = ", ".join(f"--{k} {getattr(args, k)}" for k in ("aircraft", "status") if getattr(args, k))
        print(f"no runs{f' match ({filters})' if filters else ' in the store yet: ddtune tune LOG'}", file=sys.stderr)
        return 0
    if args.format != "table" or args.json:
        return _emit(rows, queries.RUN_COLUMNS, args)
    text = render.run_rows_text(rows)
    if args.out:
        write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0


def _show(args: argparse.Namespace, settings) -> int:
    from store import queries

    run = queries.run_details(settings.engine(), args.run_id)
    if args.json:
        print(json.dumps(run, default=str))
        return 0
    sys.stdout.write(render.describe_run(run))
    return 0


def _sql(args: argparse.Namespace, settings) -> int:
    from ingest.lake import channel_views
    from store import sql

    views = channel_views(settings.lake)
    allowed = [settings.lake] if settings.lake.is_dir() else []
    return _emit(*_frame_rows(sql.run_sql(settings.engine(), args.query, views, allowed)), args)


def _export(args: argparse.Namespace, settings) -> int:
    from store import export

    if args.out:
        output_file(args.out)
    engine = settings.engine()
    fmt = args.format or export.default_format(engine, args.run_id, args.out)
    text = export.export_run(engine, args.run_id, fmt, vehicle_id=args.vehicle_id, force=args.force)
    if args.out:
        write_text(args.out, text)
    if args.json:
        print(
            json.dumps(
                {
                    "run": args.run_id,
                    "format": fmt,
                    "out": args.out,
                    "parameters": dict(export.changed_gains(engine, args.run_id)),
                }
            )
        )
    elif args.out:
        changed = export.changed_gains(engine, args.run_id)
        print(
            f"wrote {args.out}: run {args.run_id}, {len(changed)} parameters ({fmt}): "
            + ", ".join(f"{p} {export.float32_text(v)}" for p, v in changed)
        )
    else:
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
    with progress.on_terminal(not args.json):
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
            print(render.ingest_line(d))
        for f in failed:
            print(f"{f['path']}: not ingested: {f['reason']}", file=sys.stderr)
    return 1 if failed else 0


def _print_runs(result: dict, as_json: bool, hint: bool = True) -> None:
    if as_json:
        print(json.dumps(result, default=str))
        return
    sys.stdout.write(render.tune_runs_text(result["runs"]))
    if hint and result["runs"]:
        print(render.report_hint(result["runs"]))
    sys.stderr.write(render.failures_text(result["failed"]))


def _tune(args: argparse.Namespace, settings) -> int:
    """Exit 0 when every input was processed (a rejected tuning is a result), 1 when some input failed."""
    from flows import work

    with progress.on_terminal(not args.json):
        if args.flow:
            from flows._prefect import quiet_local_server
            from flows.tune_flow import tune_flow

            quiet_local_server()

            result = tune_flow(
                [str(x) for x in args.logs],
                str(settings.home),
                str(settings.lake),
                settings.store_url,
                args.spec,
                args.aircraft,
            )
        else:
            result = work.tune_paths(args.logs, settings, spec=args.spec, aircraft_id=args.aircraft)
    _print_runs(result, args.json)
    return 1 if result["failed"] else 0


def _report(args: argparse.Namespace, settings) -> int:
    """Write one run's report, or with --fleet the fleet's page; print where."""
    if args.fleet == (args.run is not None):
        raise UsageError("give a RUN_ID (see ddtune runs) or --fleet, not both and not neither")
    if args.aircraft and not args.fleet:
        raise UsageError("--aircraft goes with --fleet (a run's report is of its own aircraft)")
    out = output_file(args.out, "--out")
    from report import fleet_report, run_report

    engine = settings.engine()
    text = fleet_report(engine, args.aircraft) if args.fleet else run_report(engine, settings.lake, args.run)
    write_text(out, text)
    if args.json:
        print(json.dumps({"out": str(out), "run": args.run, "fleet": args.fleet}))
    else:
        print(f"wrote {out}")
    return 0


def _check(args: argparse.Namespace, settings) -> int:
    """Exit 0 when every log was checked (whatever the verdicts), 1 when some could not be."""
    from flows.field_check import check_paths

    with progress.on_terminal(not args.json):
        result = check_paths(args.logs, settings, aircraft_id=args.aircraft)
    if args.json:
        print(json.dumps(result, default=str))
    else:
        sys.stdout.write(render.checks_text(result["checks"]))
        sys.stderr.write(render.failures_text(result["failed"]))
    return 1 if result["failed"] else 0


def _demo(args: argparse.Namespace, settings) -> int:
    from flows._prefect import quiet_local_server
    from flows.demo_flow import demo_flow

    out = output_folder(Path(args.out).absolute() if args.out else settings.home / "demo")
    with progress.on_terminal(not args.json):
        progress.report("starting Prefect", 0, 1, "a local API, no server")
        quiet_local_server()
        result = demo_flow(str(out), str(settings.home), str(settings.lake), settings.store_url)
    _print_runs(result, args.json, hint=False)  # the demo writes the reports itself
    if not args.json and result.get("exports"):
        print("\nparameter files (ddtune export RUN --out FILE):")
        for run_id, path in result["exports"].items():
            print(f"  run {run_id}: {path}")
    if not args.json and result.get("reports"):
        fleet = result["reports"].get("fleet")
        runs = [k for k in result["reports"] if k != "fleet"]
        folder = Path(fleet).parent if fleet else ""
        print(f"\nreports (ddtune report RUN --out FILE): {folder}/run-<run>.html for runs "
              f"{', '.join(map(str, runs))}; the fleet's page: {fleet}")  # fmt: skip
    return 1 if result["failed"] else 0


def _simulate(args: argparse.Namespace, settings) -> int:
    from simulate.logs import write_scenario

    if args.duration is not None and not args.duration > 0:
        return _fail(args.json, f"ddtune simulate: --duration {args.duration:g}: must be > 0 seconds")
    if not args.lead >= 0:
        return _fail(args.json, f"ddtune simulate: --lead {args.lead:g}: must be >= 0 seconds")
    if args.seed < 0:
        return _fail(args.json, f"ddtune simulate: --seed {args.seed}: must be a whole number >= 0")
    if args.duration is not None and args.duration > MAX_SIMULATED_SECONDS:
        return _fail(
            args.json,
            f"ddtune simulate: --duration {args.duration:g}: at most {MAX_SIMULATED_SECONDS:g} s (an hour of 250 Hz"
            " logging); a longer flight is a series of logs",
        )
    if args.sys_uuid is not None and not re.fullmatch(r"[0-9a-fA-F]{24}", args.sys_uuid):
        return _fail(args.json, f"ddtune simulate: --sys-uuid {args.sys_uuid}: give 24 hex digits (PX4's sys_uuid)")
    parameters = None
    if args.params:
        from store.export import parse_parm, parse_qgc

        parse = parse_parm if args.params.lower().endswith((".parm", ".param")) else parse_qgc
        try:
            parameters = parse(Path(args.params).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            return _fail(args.json, f"ddtune simulate: --params {args.params}: {getattr(exc, 'strerror', None) or exc}")
    output_folder(Path(args.out))
    from simulate.scenarios import SYSTEMID_SCENARIOS

    if args.scenario in SYSTEMID_SCENARIOS:
        return _simulate_arducopter(args, parameters)
    logs = write_scenario(
        args.scenario,
        args.out,
        seed=args.seed,
        duration=args.duration,
        profile=args.profile,
        offset_s=args.mocap_offset,
        attitude=args.attitude,
        lead=args.lead,
        sys_uuid=args.sys_uuid.lower() if args.sys_uuid else None,
        parameters=parameters,
    )
    written = {"ulog": str(logs.ulog), "mcap": str(logs.mcap) if logs.mcap else None, "truth": str(logs.truth)}
    if args.json:
        print(json.dumps({**written, "mocap_offset_s": logs.mocap_offset_s}))
    else:
        for kind, path in written.items():
            if path:
                print(f"{kind}: {path}")
    return 0


def _simulate_arducopter(args: argparse.Namespace, parameters: dict[str, float] | None) -> int:
    """An ArduCopter SYSTEMID flight as a DataFlash log (``--duration``: SID_T_REC; ``--sys-uuid``: the board UID)."""
    from simulate.arducopter import write_systemid_log

    overrides = dict(parameters or {})
    if args.duration is not None:
        overrides["SID_T_REC"] = args.duration
    log, truth = write_systemid_log(
        args.scenario, args.out, seed=args.seed, parameters=overrides, lead=max(args.lead, 0.0),
        board_id=args.sys_uuid,
    )  # fmt: skip
    written = {"dataflash": str(log), "truth": str(truth)}
    if args.json:
        print(json.dumps(written))
    else:
        for kind, path in written.items():
            print(f"{kind}: {path}")
    return 0


# a simulated hour at 250 Hz is ~1 GB of ULog; 1e9 s would ask for hundreds of GiB
MAX_SIMULATED_SECONDS = 3600.0


def _emit(rows: list[dict], columns: list[str], args: argparse.Namespace) -> int:
    """Rows as a table, CSV, Parquet or JSON (``--format``, ``--json``), to ``--out`` or standard output."""
    if not rows and not args.json and args.format == "table" and args.command == "gains":
        names = ("aircraft", "config", "param", "since", "status", "autopilot")
        filters = {k: getattr(args, k) for k in names if getattr(args, k, None)}
        shown = ", ".join(f"--{k} {v}" for k, v in filters.items()) or "none"
        print(f"no gains match (filters: {shown}); `ddtune runs` lists every run and why it ended so", file=sys.stderr)
        return 0
    if args.json:
        print(json.dumps([{k: render.json_value(r.get(k)) for k in columns} for r in rows]))
        return 0
    if args.format == "parquet":
        if not args.out:
            return _fail(False, f"ddtune {args.command}: --format parquet needs --out FILE")
        import pandas as pd

        pd.DataFrame(rows, columns=columns).to_parquet(output_file(args.out), index=False)
        return 0
    text = render.csv_text(rows, columns) if args.format == "csv" else render.table_text(rows, columns)
    if args.out:
        write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0


def _frame_rows(frame) -> tuple[list[dict], list[str]]:
    return frame.to_dict("records"), [str(c) for c in frame.columns]


def _commands(as_json: bool) -> int:
    if as_json:
        print(json.dumps({"version": version(), "available": AVAILABLE, "planned": PLANNED_COMMANDS}))
        return 0
    print(f"ddtune {version()}\n\navailable:")
    for name, text in AVAILABLE.items():
        print(f"  {name:<10} {text}")
    if PLANNED_COMMANDS:
        print("\nstill to come:")
        for name, text in PLANNED_COMMANDS.items():
            print(f"  {name:<10} {text}")
    return 0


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


# the commands that read the store only: a lake in object storage is not reached (a round trip, or a refusal
# without its credentials) for them
_STORE_ONLY = frozenset({"store", "gains", "runs", "show", "export"})

_COMMANDS = {
    "store": _store,
    "gains": _gains,
    "runs": _runs,
    "show": _show,
    "sql": _sql,
    "export": _export,
    "ingest": _ingest,
    "tune": _tune,
    "check": _check,
    "report": _report,
    "backfill": fleet_commands.backfill,
    "retune": fleet_commands.retune,
    "serve": fleet_commands.serve,
    "demo": _demo,
    "simulate": _simulate,
}


if __name__ == "__main__":
    raise SystemExit(main())
