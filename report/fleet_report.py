"""The fleet's page: every aircraft's recommended gains over time, configuration changes, drift and field checks."""

from __future__ import annotations

from collections import defaultdict

from . import figures
from .html import page, paragraph, section, table

__all__ = ["fleet_report"]


def fleet_report(engine, aircraft: str | None = None, drift_threshold: float = 0.25) -> str:
    """The HTML page of ``ddtune report --fleet``: one section per aircraft (or only ``aircraft``, by id or name).

    A gain whose stored drift metric (``drift_<parameter>``, its relative change from the previous
    recommended gain of the same configuration) exceeds ``drift_threshold`` is ringed.
    """
    from store.queries import drift_changes, field_checks, gain_rows

    rows = gain_rows(engine, aircraft=aircraft)
    drift = drift_changes(engine)
    checks = field_checks(engine)
    run_aircraft = {r["run"]: r["aircraft"] for r in rows}
    by_aircraft: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_aircraft[r["aircraft"]].append(r)
    parts = [
        paragraph(
            f"{len(by_aircraft)} aircraft, {len({r['run'] for r in rows})} recommended runs; rings: a "
            f"gain moved by more than {drift_threshold:.0%} since the previous recommended run of the same "
            "configuration"
        )
    ]
    if not rows:
        parts.append(paragraph("no recommended run in the store yet: tune some logs (ddtune tune, backfill, retune)"))
    for aircraft_id, mine in sorted(by_aircraft.items()):
        series: dict[str, tuple[list, list]] = defaultdict(lambda: ([], []))
        drifted, changes, previous = [], [], None
        for r in mine:
            if r["time"] is None:
                continue
            series[r["parameter"]][0].append(r["time"])
            series[r["parameter"]][1].append(abs(r["value"]))
            if abs(drift.get((r["run"], r["parameter"]), 0.0)) > drift_threshold:
                drifted.append((r["time"], abs(r["value"])))
            if previous is not None and r["configuration"] != previous:
                changes.append(r["time"])
            previous = r["configuration"]
        body = [figures.gains_figure(series, sorted(set(changes)), drifted, f"{aircraft_id}: |gain| over time")]
        mine_checks = [c for c in checks if run_aircraft.get(c["run_id"]) == aircraft_id]
        timed = [c for c in mine_checks if c["start_utc"] is not None and c["matching_error"] is not None]
        if timed:
            points: dict[str, list] = defaultdict(list)
            for c in timed:
                points[c["loop"]].append((c["start_utc"], c["matching_error"]))
            body.append(figures.checks_figure(points, 0.15, f"{aircraft_id}: field checks of its recommended gains"))
        if mine_checks:
            body.append(
                table(
                    ["flight", "run", "loop", "verdict", "error"],
                    [(c["log_id"], c["run_id"], c["loop"], c["verdict"], c["matching_error"]) for c in mine_checks],
                    ["", "", "", "verdict"],
                )
            )
        latest = {}
        for r in mine:
            latest[r["parameter"]] = (r["parameter"], r["configuration"], r["value"], r["run"])
        body.append(table(["parameter", "configuration", "latest recommended", "run"], sorted(latest.values())))
        parts.append(section(f"Aircraft {aircraft_id}", *body))
    return page("Fleet: recommended gains over time", parts)
