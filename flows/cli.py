"""The ``ddtune`` command line: argparse, a dispatch table and output formatting; the work is in ``flows.work``."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from . import progress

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
    "runs": "every tuning run with its status and reason (rejected, uncertified and failed included)",
    "show": "one run in full: certificates (band, binding frequency), warnings, instrument, search trace",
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
    gains.add_argument("--param", help="a PX4 parameter name, as `ddtune gains` lists them")
    gains.add_argument("--since", help="only logs that started at or after this UTC date (YYYY-MM-DD or ISO 8601)")
    gains.add_argument("--status", default="recommended", help="run status to show, or 'all'")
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


class UsageError(Exception):
    """A mistake in what the user asked for: one line naming it, exit 2."""


INTERRUPTED = "interrupted; nothing half-written, run it again to finish"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ddtune`` console script; returns the process exit code."""
    args, rest = _parser().parse_known_args(argv)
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
    message = f"ddtune {args.command or ''}: {INTERRUPTED}".replace("  ", " ")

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

    server = sys.modules.get("prefect.server.api.server")
    for instance in list(getattr(getattr(server, "SubprocessASGIServer", None), "_instances", {}).values()):
        process = getattr(instance, "server_process", None)
        if process is not None:
            try:
                process.kill()
                process.wait(timeout=1.0)  # reaped here, not left a zombie for init
            except (OSError, subprocess.TimeoutExpired):
                pass


def _output_file(path: str, flag: str = "--out") -> Path:
    """``path`` as a file this command may write: its folder exists, and it is not a folder itself."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"{flag} {path}: is a folder; give a file name, e.g. {out / 'out.csv'}")
    if not out.parent.is_dir():
        raise UsageError(f"{flag} {path}: the folder {out.parent} does not exist; create it first")
    if not os.access(out.parent, os.W_OK):
        raise UsageError(f"{flag} {path}: the folder {out.parent} is not writable")
    return out


def _output_folder(path: Path, flag: str = "--out") -> Path:
    """``path`` as a folder this command may create and write into."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path}: exists and is not a folder; give a folder instead")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".ddtune-write-check"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write there ({exc.strerror or exc}); give another folder") from None
    return path


def _write_text(path: str, text: str, flag: str = "--out") -> Path:
    out = _output_file(path, flag)
    try:
        out.write_text(text)
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write ({exc.strerror or exc})") from None
    return out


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

    rows = queries.gain_rows(
        settings.engine(),
        aircraft=args.aircraft,
        configuration=args.config,
        parameter=args.param,
        since=args.since,
        status=None if args.status == "all" else args.status,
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
    lines = [
        f"{'run':>4}  {'time (UTC)':<16} {'aircraft':<14} {'loop pair':<15} {'kind':<22} {'status':<15}"
        f" {'ω_n i/o':>11} {'margin i/o':>11} {'cost J_i':>9}"
    ]
    lines.append("-" * len(lines[0]))
    for r in rows:
        wn = "/".join(_number(r[k]) or "–" for k in ("wn_inner", "wn_outer"))
        margins = "/".join("–" if _missing(r[k]) else f"{r[k]:.2f}" for k in ("margin_inner", "margin_outer"))
        when = "" if _missing(r["time"]) else r["time"].strftime("%Y-%m-%d %H:%M")
        lines.append(
            f"{r['run']:>4}  {when:<16} {aircraft_label(r['aircraft'], r['name']):<14} {r['loop']:<15} "
            f"{r['kind']:<22} {r['status']:<15} {wn:>11} {margins:>11} {_number(r['cost_inner']):>9}"
        )
        if r["status"] != "recommended" and r["reason"]:
            lines.append(f"      {r['reason']}")
    lines.append(f"\n{RUNS_LEGEND}\nddtune show RUN: one run in full")
    text = "\n".join(lines) + "\n"
    if args.out:
        _write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0


def _show(args: argparse.Namespace, settings) -> int:
    from store import queries

    run = queries.run_details(settings.engine(), args.run_id)
    if args.json:
        print(json.dumps(run, default=str))
        return 0
    sys.stdout.write(describe_run(run))
    return 0


def describe_run(run: dict) -> str:
    """A run's document as a control engineer reads it: what was tuned, the verdicts and why."""
    a = run["artefacts"]
    lines = [
        f"run {run['run']}: {run['status']} — {run['loop']} ({run['kind']}), log {run['log_id']}, aircraft "
        f"{run['aircraft_name'] or run['aircraft']}, window {run['window'][0]:g}–{run['window'][1]:g} s, "
        f"Ts {run['sample_time']:g} s",
        f"  method: {a.get('method', run['method'])}; ddtune {run['code_version']}; "
        f"log started {run['start_utc'] or 'unknown'}",
        f"  reason: {run['reason']}",
    ]
    if run["gains"]:
        lines.append("  gains (tuned ← in log):")
        for g in run["gains"]:
            old = "" if g["log_value"] is None else f" ← {g['log_value']:.6g}"
            lines.append(f"    {g['parameter']:<18} {g['value']:.6g}{old}")
    for loop, c in (a.get("certificates") or {}).items():
        band = [x for x in c.get("band") or [] if x is not None]
        figures = [
            f"sup|Δ| {_number(c['delta'])}, margin {_number(c['margin'])}" if c.get("delta") is not None else "",
            f"band {_number(band[0])}–{_number(band[1])} rad/s" if len(band) == 2 else "",
            f"binding at {_number(c['binding_frequency'])} rad/s" if c.get("binding_frequency") is not None else "",
        ]
        lines.append(f"  certificate {loop}: {'; '.join([c['status'], *filter(None, figures)])}")
        lines.append(f"    {c['reason']}")
        lines += [f"    assumes: {x}" for x in c.get("assumptions", [])]
    for loop, m in (a.get("reference_models") or {}).items():
        extra = "".join(f", {k} {_number(m[k])}" for k in ("zero", "pole") if m.get(k) is not None)
        lines.append(
            f"  reference {loop}: ω_n {_number(m.get('wn'))} rad/s, ζ {_number(m.get('zeta'))}, "
            f"delay {_number(m.get('delay_s'))} s{extra}"
        )
    if a.get("instrument"):
        lines.append(f"  instrument: {a['instrument']}")
    search = a.get("bandwidth_search") or []
    if search:
        lines.append("  bandwidth search (ω_n rad/s: verdict):")
        for step in search:
            why = "" if step["passed"] else f" — {step['reason']}"
            lines.append(f"    {_number(step['wn']):>6}: {step['status']}{why}")
    warnings = list(a.get("warnings", [])) + list(a.get("dataset_warnings", []))
    lines += [f"  warning: {w}" for w in warnings]
    lines += [f"  window: {d}" for d in a.get("detection", [])]
    shown = ("crossover", "phase_margin", "predicted_jmr_inner", "seconds")
    figures = {k: v for k, v in run["metrics"].items() if any(k.startswith(p) for p in shown)}
    if figures:
        lines.append("  " + ", ".join(f"{k} {_number(v)}" for k, v in sorted(figures.items())))
    return "\n".join(lines) + "\n"


def _missing(x) -> bool:
    return x is None or (isinstance(x, float) and x != x) or str(x) == "NaT"


def _sql(args: argparse.Namespace, settings) -> int:
    from ingest.lake import channel_views
    from store import sql

    views = channel_views(settings.lake)
    allowed = [settings.lake] if settings.lake.is_dir() else []
    return _emit(*_frame_rows(sql.run_sql(settings.engine(), args.query, views, allowed)), args)


def _export(args: argparse.Namespace, settings) -> int:
    from store import export

    if args.out:
        _output_file(args.out)
    engine = settings.engine()
    text = export.export_run(engine, args.run_id, args.format, vehicle_id=args.vehicle_id, force=args.force)
    if args.out:
        _write_text(args.out, text)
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
    elif args.out:
        changed = export.changed_gains(engine, args.run_id)
        print(f"wrote {args.out}: run {args.run_id}, {len(changed)} parameters ({args.format}): "
              + ", ".join(f"{p} {export.float32_text(v)}" for p, v in changed))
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

    with progress.on_terminal(not args.json):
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

    out = _output_folder(Path(args.out).absolute() if args.out else settings.home / "demo")
    with progress.on_terminal(not args.json):
        progress.report("starting Prefect", 0, 1, "a local API, no server")
        result = demo_flow(str(out), str(settings.home), str(settings.lake), settings.store_url)
    _print_runs(result, args.json)
    if not args.json and result.get("exports"):
        print("\n.params files (ddtune export RUN --out FILE):")
        for run_id, path in result["exports"].items():
            print(f"  run {run_id}: {path}")
    return 1 if result["failed"] else 0


RUNS_LEGEND = (
    "margin: the smaller of the two loops' certificate margins, (1 − α) − sup|Δ(e^jω)| over the excited band"
    " (> 0 certified; – not computed). cost J_i: the rate loop's virtual-reference cost. ω_n i/o: the inner"
    " and outer reference models' natural frequencies, rad/s."
)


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
            if r["previous"].get(k) != v  # a gain the tuning leaves as flown (PX4's K = 1) is not news
        )
        wn = r.get("wn") or {}
        bandwidths = "/".join(format(wn[k], ".3g") if wn.get(k) is not None else "–" for k in ("inner", "outer"))
        print(
            f"{r['run_id']:>4}  {aircraft_label(r['aircraft'], r['aircraft_name']):<14} {r['loop']:<15} "
            f"{r['kind']:<22} {r['status']:<15} {'–' if margin is None else format(margin, '.2f'):>6} "
            f"{_number(r.get('cost', {}).get('inner')):>9} {bandwidths:>11}  {shown}"
        )
        if r["status"] != "recommended":
            print(f"      {r['reason']}")
    if result["runs"]:
        print(f"\n{RUNS_LEGEND}")
    for f in result["failed"]:
        what = f"{f['loop']} not tuned" if f.get("loop") else "not tuned"
        reason, _, advice = f["reason"].partition("; to tune this aircraft, ")
        print(f"{f.get('path') or f.get('log_id')}: {what}: {reason}", file=sys.stderr)
        for loop, why in (f.get("loops") or {}).items():
            print(f"  {loop}: {why}", file=sys.stderr)
        if advice:
            print(f"  to tune this aircraft, {advice}", file=sys.stderr)


def aircraft_label(aircraft_id: str, name: str | None, width: int = 14) -> str:
    """The aircraft's name, else its id, fitted to ``width``: a long id keeps its distinguishing end.

    >>> aircraft_label("uuid-0000000000000000dd7e0000", None)
    '…00000dd7e0000'
    >>> aircraft_label("x", "bravo")
    'bravo'
    """
    text = name or aircraft_id
    return text if len(text) <= width else "…" + text[-(width - 1):]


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
    _output_folder(Path(args.out))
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


# a simulated hour at 250 Hz is ~1 GB of ULog; 1e9 s would ask for hundreds of GiB
MAX_SIMULATED_SECONDS = 3600.0


def _emit(rows: list[dict], columns: list[str], args: argparse.Namespace) -> int:
    """Rows as a table, CSV, Parquet or JSON (``--format``, ``--json``), to ``--out`` or standard output."""
    if not rows and not args.json and args.format == "table" and args.command == "gains":
        filters = {k: getattr(args, k) for k in ("aircraft", "config", "param", "since", "status") if getattr(args, k)}
        shown = ", ".join(f"--{k} {v}" for k, v in filters.items()) or "none"
        print(f"no gains match (filters: {shown}); `ddtune runs` lists every run and why it ended so", file=sys.stderr)
        return 0
    if args.json:
        print(json.dumps([{k: _json_value(r.get(k)) for k in columns} for r in rows]))
        return 0
    if args.format == "parquet":
        if not args.out:
            return _fail(False, f"ddtune {args.command}: --format parquet needs --out FILE")
        import pandas as pd

        pd.DataFrame(rows, columns=columns).to_parquet(_output_file(args.out), index=False)
        return 0
    text = _csv_text(rows, columns) if args.format == "csv" else _table_text(rows, columns)
    if args.out:
        _write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0


def _cell(x) -> str:
    if _missing(x):
        return ""
    if isinstance(x, float):
        return format(x, ".6g")
    return str(x)


def _table_text(rows: list[dict], columns: list[str]) -> str:
    """Right-aligned columns under their names; zero rows print the names and "0 rows"."""
    cells = [[_cell(r.get(c)) for c in columns] for r in rows]
    widths = [max([len(c), *(len(row[i]) for row in cells)]) for i, c in enumerate(columns)]
    lines = [" ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True))]
    lines += [" ".join(x.rjust(w) for x, w in zip(row, widths, strict=True)) for row in cells]
    if not rows:
        lines.append("0 rows")
    return "\n".join(lines) + "\n"


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([["" if _missing(r.get(c)) else r.get(c) for c in columns] for r in rows])
    return buffer.getvalue()


def _json_value(x):
    if _missing(x):
        return None
    if hasattr(x, "isoformat"):
        return x.isoformat()
    if hasattr(x, "item"):  # numpy scalars from a DuckDB frame
        return x.item()
    return x


def _frame_rows(frame) -> tuple[list[dict], list[str]]:
    return frame.to_dict("records"), [str(c) for c in frame.columns]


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
    "runs": _runs,
    "show": _show,
    "sql": _sql,
    "export": _export,
    "ingest": _ingest,
    "tune": _tune,
    "demo": _demo,
    "simulate": _simulate,
}


if __name__ == "__main__":
    raise SystemExit(main())
