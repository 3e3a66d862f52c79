"""The ``ddtune`` command line: the store's commands now, and the commands later issues add."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

__all__ = ["PLANNED_COMMANDS", "main"]

# Commands the architecture promises and later issues add, in data-flow order.
PLANNED_COMMANDS: dict[str, str] = {
    "tune": "tune a dataset's loops (VRFT, CbT, unfalsification) and store the run",
    "report": "HTML report: Bode and step responses against the reference model",
    "demo": "simulate flights, ingest, tune and report, end to end on the embedded defaults",
}
AVAILABLE: dict[str, str] = {
    "commands": "list the commands, available and still to come",
    "ingest": "ingest PX4 ULogs, ROS 2 MCAP pose bags and Motive/Vicon CSV takes into the lake and the store",
    "simulate": "write a synthetic flight (PX4 ULog, and a mocap MCAP bag) for a tuning scenario",
    "store": "results-store administration: `store upgrade`, `store current`",
    "gains": "gains versus aircraft configuration over time, from the results store",
    "sql": "analyst SQL (DuckDB) over the lake and the store, read-only",
    "export": "write a QGroundControl .params file or PX4 shell lines for a tuning run",
}


def version() -> str:
    """The installed distribution's version."""
    try:
        return metadata.version("ddtune")
    except metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "0+unknown"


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
    parser.add_argument("--version", action="version", version=f"ddtune {version()}")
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
    from simulate.flight import SCENARIOS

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
    export.add_argument("--vehicle-id", type=int, default=1)
    export.add_argument("--out", help="write to this file instead of standard output")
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
    from store import StoreSchemaError
    from store.queries import StoreQueryError
    from store.sql import ReadOnlyError

    try:
        return _run(args)
    except (StoreSchemaError, StoreQueryError, ReadOnlyError, LookupError) as exc:
        return _fail(args.json, f"ddtune {args.command}: {exc}")


def _run(args: argparse.Namespace) -> int:
    import sqlalchemy as sa

    import store
    from store import export, migrate, queries, sql

    if args.command == "store":
        engine = sa.create_engine(store.default_url(args.store, args.home))
        if args.action == "upgrade":
            if str(engine.url).startswith("sqlite:///"):
                Path(str(engine.url).removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
            before = migrate.current(engine)
            migrate.upgrade(engine)
            message = {"before": before, "after": migrate.current(engine), "head": migrate.head()}
        else:
            message = {"current": migrate.current(engine), "head": migrate.head()}
        print(json.dumps(message) if args.json else ", ".join(f"{k}: {v}" for k, v in message.items()))
        return 0
    if args.command == "ingest":
        return _ingest(args)
    if args.command == "simulate":
        return _simulate(args)
    engine = store.open_engine(args.store, home=args.home)
    if args.command == "gains":
        frame = queries.gains_over_time(
            engine,
            aircraft=args.aircraft,
            configuration=args.config,
            parameter=args.param,
            since=args.since,
            status=None if args.status == "all" else args.status,
        )
        return _emit(frame, args)
    if args.command == "sql":
        lake = args.lake or str(store.default_home(args.home) / "lake")
        return _emit(sql.run_sql(engine, args.query, lake), args)
    text = export.export_run(engine, args.run_id, args.format, vehicle_id=args.vehicle_id)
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


def _ingest(args: argparse.Namespace) -> int:
    """Exit 0 when every input was ingested (damaged ones included), 1 when some could not be."""
    import store
    from ingest import IngestError
    from ingest.ulog import file_sha256
    from store.writes import record_quarantine

    lake = Path(args.lake) if args.lake else store.default_home(args.home) / "lake"
    inputs: list[Path] = []
    for raw in args.paths:
        p = Path(raw)
        if p.is_dir():
            inputs += sorted(q for q in p.rglob("*") if q.suffix.lower() in _LOG_SUFFIXES)
        else:
            inputs.append(p)
    engine = store.open_engine(args.store, home=args.home)
    done, failed = [], []
    flight = None
    if args.pair_with:
        try:
            flight = _flight_log(args.pair_with, lake, engine, args.aircraft)
        except (IngestError, OSError) as exc:
            return _fail(args.json, f"ddtune ingest: --pair-with {args.pair_with}: {exc}")
    for path in inputs:
        suffix = path.suffix.lower()
        try:
            if suffix not in _LOG_SUFFIXES:
                raise IngestError(
                    f"{path.suffix or 'extensionless'} files are not logs ddtune reads (.ulg, .mcap, .csv)"
                )
            if suffix == ".ulg":
                done.append(_ingested(path, _ingest_ulog(path, lake, engine, args.aircraft)))
            else:
                done.append(_ingest_mocap(path, lake, args, flight))
        except (IngestError, OSError) as exc:
            failed.append({"path": str(path), "error": str(exc)})
            if path.is_file() and suffix in _LOG_SUFFIXES:
                record_quarantine(engine, str(path), file_sha256(path), str(exc))
    if args.json:
        print(json.dumps({"lake": str(lake), "ingested": done, "failed": failed}))
    else:
        for d in done:
            state = "already in the lake" if d["already_ingested"] else f"{len(d['groups'])} channel groups"
            damage = " (damaged: recorded)" if d["quality"].get("file_corruption") else ""
            paired = d.get("paired")
            if paired:
                state += (
                    f"; aligned to log {paired['flight_log_id']}: offset {1e3 * paired['offset_s']:.1f} ms,"
                    f" correlation {paired['quality']:.2f}"
                )
            print(f"{d['path']}: log {d['log_id']}, aircraft {d['aircraft_id']}, {state}{damage}")
        for f in failed:
            print(f"{f['path']}: not ingested: {f['error']}", file=sys.stderr)
    return 1 if failed else 0


_LOG_SUFFIXES = (".ulg", ".mcap", ".csv")


def _ingest_ulog(path: Path, lake: Path, engine, aircraft: str | None):
    """Ingest one ULog into the lake and register it and its configuration in the store."""
    from datetime import datetime

    from ingest import ingest_ulog
    from ingest import lake as ingest_lake
    from store.writes import ConfigurationRecord, LogRecord, record_log

    res = ingest_ulog(path, lake, aircraft_id=aircraft)
    meta = ingest_lake.read_meta(lake, res.log_id)
    start = datetime.fromisoformat(meta["start_utc"])
    record_log(
        engine,
        LogRecord(
            res.sha256,
            res.aircraft_id,
            start,
            meta["start_utc_source"],
            lake_path=str(Path("logs") / res.log_id),
            px4_version=meta["px4_version"],
            quality=res.quality,
            configuration=ConfigurationRecord(
                meta["configuration"]["fingerprint"], meta["configuration"]["attributes"], start
            ),
        ),
    )
    return res


def _flight_log(ref: str, lake: Path, engine, aircraft: str | None) -> dict:
    """The flight log to pair with: a .ulg path (ingested if needed) or a log id already in the lake."""
    from ingest import IngestError
    from ingest import lake as ingest_lake

    if Path(ref).suffix.lower() == ".ulg":
        res = _ingest_ulog(Path(ref), lake, engine, aircraft)
        return ingest_lake.read_meta(lake, res.log_id)
    meta = ingest_lake.read_meta(lake, ref)
    if meta is None:
        raise IngestError(
            f"no log {ref!r} in the lake at {lake}: give a .ulg path or the log id 'ddtune ingest' printed"
        )
    return meta


def _ingest_mocap(path: Path, lake: Path, args: argparse.Namespace, flight: dict | None) -> dict:
    from ingest import IngestError
    from ingest.pairing import pair_mocap
    from ingest.pipeline import ingest_mcap, ingest_mocap_csv

    aircraft = args.aircraft or (flight["aircraft_id"] if flight else None)
    if not aircraft:
        raise IngestError(f"{path}: mocap files carry no vehicle identity: give one with --aircraft or --pair-with")
    if path.suffix.lower() == ".mcap":
        if args.up == "y":
            raise IngestError(f"{path}: ROS bags are ENU, z up (REP 103); --up applies to CSV takes")
        res = ingest_mcap(path, lake, aircraft_id=aircraft, units=args.units or "m")
    else:
        res = ingest_mocap_csv(path, lake, aircraft_id=aircraft, units=args.units, up=args.up)
    out = _ingested(path, res)
    if flight is not None:
        pairing = pair_mocap(lake, flight["log_id"], res.log_id, body=args.body)
        out["paired"] = {
            "flight_log_id": pairing.flight_log_id,
            "source": pairing.source,
            "offset_s": pairing.alignment.offset,
            "quality": pairing.alignment.quality,
            "checks": pairing.checks,
        }
    return out


def _simulate(args: argparse.Namespace) -> int:
    from simulate.logs import write_scenario

    if args.duration is not None and not args.duration > 0:
        return _fail(args.json, f"ddtune simulate: --duration {args.duration:g}: must be > 0 seconds")
    if not args.lead >= 0:
        return _fail(args.json, f"ddtune simulate: --lead {args.lead:g}: must be >= 0 seconds")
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


def _ingested(path: Path, res) -> dict:
    return {
        "path": str(path),
        "log_id": res.log_id,
        "aircraft_id": res.aircraft_id,
        "groups": sorted(res.groups),
        "already_ingested": res.already_ingested,
        "quality": res.quality,
    }


def _emit(frame, args: argparse.Namespace) -> int:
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


def _fail(as_json: bool, message: str) -> int:
    if as_json:
        print(json.dumps({"error": message}))
    else:
        print(message, file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
