"""Demo flow, ddtune's main job on the embedded defaults: simulate a small fleet, ingest, tune, certify,
store every loop pair, export a parameter file for each recommended run (QGroundControl's .params,
an ArduPilot .parm), and write every run's report and the fleet's page."""

from __future__ import annotations

from pathlib import Path

from . import progress
from ._prefect import flow
from .fleet import DEMO_FLEET, write_specs
from .tasks import export_task, report_task, simulate_task
from .tune_flow import tune_flow

__all__ = ["demo_flow"]

_SUFFIX = {"px4": "params", "ardupilot": "parm"}  # QGroundControl's parameter file, ArduPilot's


@flow(name="ddtune-demo")
def demo_flow(out: str, home: str, lake: str, store_url: str) -> dict:
    """{"runs", "failed", "exports", "reports"}: the JSON of ``ddtune demo``."""
    root = Path(out)
    write_specs(root)
    flights = [
        simulate_task.submit(
            f.scenario,
            str(f.folder(root)),
            f.seed,
            {"sys_uuid": f.sys_uuid, "start_utc": f"{f.day}T12:00:00+00:00", **dict(f.options)},
        )
        for f in DEMO_FLEET
    ]
    for number, future in enumerate(flights):
        progress.report("simulating", number, len(flights), "a small fleet's flights")
        future.result()
    progress.report("simulating", len(flights), len(flights))
    result = tune_flow([str(root / "flights")], home, lake, store_url)
    exports = {
        r["run_id"]: export_task.submit(
            r["run_id"], str(root / "params" / f"run-{r['run_id']}.{_SUFFIX[r['autopilot']]}"), home, lake, store_url
        )
        for r in result["runs"]
        if r["status"] == "recommended"
    }
    written = {}
    for number, (run_id, future) in enumerate(exports.items()):
        progress.report("exporting .params", number, len(exports), f"run {run_id}")
        written[run_id] = future.result()
    progress.report("exporting .params", len(exports), len(exports))
    pages = {r["run_id"]: root / "reports" / f"run-{r['run_id']}.html" for r in result["runs"]}
    futures = {k: report_task.submit(k, str(p), home, lake, store_url) for k, p in pages.items()}
    futures["fleet"] = report_task.submit(None, str(root / "reports" / "fleet.html"), home, lake, store_url)
    reports = {}
    for number, (key, future) in enumerate(futures.items()):
        progress.report("writing reports", number, len(futures), f"run {key}" if key != "fleet" else "the fleet")
        reports[key] = future.result()
    progress.report("writing reports", len(futures), len(futures))
    return {**result, "exports": written, "reports": reports}
