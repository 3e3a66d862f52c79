"""The fleet commands: ``ddtune backfill`` and ``ddtune retune`` (a flow each, on the task runner asked for) and
``ddtune serve`` (both as Prefect deployments)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from . import progress, render
from .usage import UsageError

__all__ = ["backfill", "retune", "serve"]


def backfill(args: argparse.Namespace, settings) -> int:
    """Exit 0 when every file was ingested or known and every log tuned or explained, 1 when some failed."""
    root = _fleet_folder(args.root, "backfill takes the fleet's log folder or URL; ddtune tune takes files")
    runner = _task_runner(args)  # a mistake in the options is told before Prefect is imported
    settings.engine().dispose()  # the store opened (made, migrated) once, before its tasks: its error told at once
    from flows.backfill_flow import backfill_flow

    where = (root, str(settings.home), str(settings.lake), settings.store_url)
    result = _run(args, runner, backfill_flow, (*where, args.glob, args.spec, args.aircraft))
    return _print(args, result, render.backfill_text(args.root, result))


def _fleet_folder(source: str, what: str) -> str:
    """A fleet folder as the flows take it: a URL that lists (``s3://bucket/prefix``), or an absolute folder."""
    from ingest import IngestError
    from ingest.location import is_url
    from ingest.remote import check_folder

    if is_url(source):
        try:
            check_folder(source)
        except IngestError as exc:
            raise UsageError(f"{exc} ({what})") from None
        return source.rstrip("/")
    if not Path(source).is_dir():
        raise UsageError(f"{source}: not a folder ({what})")
    # abspath, not Path.absolute: ".." folded, so the paths printed and stored read as the user's
    return os.path.abspath(source)


def _run(args: argparse.Namespace, runner, flow, parameters: tuple) -> dict:
    """``flow(*parameters)`` on ``runner``, with progress on a terminal."""
    from flows._prefect import quiet_local_server

    with progress.on_terminal(not args.json):
        server = os.environ.get("PREFECT_API_URL")
        progress.report("starting Prefect", 0, 1, f"the server at {server}" if server else "a local API, no server")
        quiet_local_server()
        return flow.with_options(task_runner=runner)(*parameters)


def _print(args: argparse.Namespace, result: dict, text: str) -> int:
    """The result as JSON, or its text and the failures; exit 1 when some input failed."""
    if args.json:
        print(json.dumps(result, default=str))
    else:
        sys.stdout.write(text)
        sys.stderr.write(render.failures_text(result["failed"]))
    return 1 if result["failed"] else 0


def _task_runner(args: argparse.Namespace):
    from flows.runners import RunnerError, task_runner

    processes = args.processes is not None
    try:
        return task_runner(args.processes if processes else args.workers, processes, args.dask_address, args.dask_local)
    except RunnerError as exc:
        raise UsageError(str(exc)) from None


def retune(args: argparse.Namespace, settings) -> int:
    """Exit 0 when every new log was tuned or explained, 1 when some input failed."""
    source = _retune_source(args, settings)
    threshold = args.drift_threshold  # None: each log's spec's [drift] threshold, else 0.25
    if threshold is not None and not threshold > 0:
        raise UsageError(f"--drift-threshold {threshold:g}: must be > 0 (0.25 flags a gain moved by a quarter)")
    from store.queries import parse_since

    parse_since(args.since)  # a bad date is a usage error here, not a failed flow
    runner = _task_runner(args)
    settings.engine().dispose()  # as backfill: the store made once, before its tasks
    from flows.retune_flow import retune_flow

    where = (source, str(settings.home), str(settings.lake), settings.store_url)  # source: absolute already
    result = _run(args, runner, retune_flow, (*where, args.aircraft, args.since, threshold))
    return _print(args, result, render.retune_text(source, result))


def serve(args: argparse.Namespace, settings) -> int:
    """Serve ``retune`` on a cron schedule and ``backfill`` on demand until stopped (Prefect's ``serve``)."""
    source = _retune_source(args, settings)
    started = None
    if not os.environ.get("PREFECT_API_URL"):
        from flows.server import ServerError, start_local_server, stop_children

        print("serve: no PREFECT_API_URL: starting a local Prefect server (it stops with this command)", flush=True)
        try:
            started = start_local_server()
        except ServerError as exc:
            raise UsageError(f"{exc}; start one yourself (prefect server start) and set PREFECT_API_URL") from None
        os.environ["PREFECT_API_URL"] = started  # before Prefect is first imported: its settings are read then
    from flows._prefect import serve as prefect_serve  # Prefect configured (quiet, no analytics) first
    from flows.backfill_flow import backfill_flow
    from flows.retune_flow import retune_flow

    where = {"home": str(settings.home), "lake": str(settings.lake), "store_url": settings.store_url}
    retune = retune_flow.to_deployment(name="retune", cron=args.cron, parameters={"source": source, **where})
    backfill_deployment = backfill_flow.to_deployment(name="backfill", parameters={"root": source, **where})
    for deployment in (retune, backfill_deployment):
        deployment.apply()  # registered before the line below says they are there (serve registers them again)
    print(
        f"serve: retune of {source} on '{args.cron}' and backfill on demand, at {os.environ['PREFECT_API_URL']}\n"
        "  trigger a backfill: prefect deployment run ddtune-backfill/backfill [--param root=DIR]\n"
        "  watch it:           prefect flow-run ls   (or the Prefect UI)",
        flush=True,
    )
    try:
        prefect_serve(retune, backfill_deployment, print_starting_message=False)
    finally:
        if started:
            stop_children()
    return 0


def _retune_source(args: argparse.Namespace, settings) -> str:
    source = args.source or _home_setting(settings.home, "retune", "source")
    if source is None:
        where = settings.home / "ddtune.toml"
        raise UsageError(f"give the fleet's incoming folder or URL: --from DIR, or [retune] source in {where}")
    return _fleet_folder(source, "the fleet's incoming logs")


def _home_setting(home: Path, section: str, key: str) -> str | None:
    """``[section] key`` of ``<home>/ddtune.toml`` (None when the file or the key is absent)."""
    import tomllib

    path = home / "ddtune.toml"
    if not path.is_file():
        return None
    try:
        value = tomllib.loads(path.read_text(encoding="utf-8")).get(section, {}).get(key)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{path}: not valid TOML ({exc})") from None
    return None if value is None else str(value)
