"""One tuning run's report: the experiment, the loops against their reference models, the certificate, the gains."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import figures
from .html import page, paragraph, section, table

if TYPE_CHECKING:
    from ingest.location import Folder

__all__ = ["run_report"]

_STEP_S = 0.5  # how much of each step response is drawn [s]
# the experiment's signals, by panel: (role, label) as ingest.datasets names the roles
_PANELS = {
    "plant input u": (("u", "u"),),
    "inner loop": (("r_inner", "setpoint"), ("y_inner", "measured")),
    "outer loop": (("r_outer", "setpoint"), ("y_outer", "measured")),
}


def run_report(engine, lake: Folder, run_id: int) -> str:
    """The HTML report of one stored run (``ddtune report RUN_ID``).

    Raises ``store.queries.StoreQueryError`` for a run the store does not have.
    """
    from store.queries import field_checks, run_details

    run = run_details(engine, run_id)
    documents = run["artefacts"]
    Ts = float(run["sample_time"])
    title = f"Run {run_id}: {run['loop']} of {run.get('aircraft_name') or run['aircraft']} — {run['status']}"
    parts = [_summary(run), _experiment(lake, run), *_loops(documents, Ts)]
    parts += _certificates(documents)
    if documents.get("bandwidth_search"):
        parts.append(
            section(
                "Bandwidth search",
                figures.search_figure(documents["bandwidth_search"]),
                paragraph(
                    "each ω_n tried, the certified ones kept; the chosen is the fastest certified "
                    "times the automatic fraction"
                ),
            )
        )
    parts.append(_gains(run))
    if documents.get("scorecard"):
        parts.append(_scorecard(documents["scorecard"]))
    checks = field_checks(engine, run_id)
    if checks:
        parts.append(_field_checks(checks))
    parts.append(_words(run, documents))
    return page(title, parts)


def _field_checks(checks: list[dict]) -> str:
    """Later flights of these gains: the verdicts, and each estimated step (with its spread) against the promise."""
    rows = [(c["log_id"], c["loop"], c["verdict"], c["matching_error"], c["reason"]) for c in checks]
    parts = [table(["flight", "loop", "verdict", "error", "why"], rows, ["", "", "verdict"])]
    for c in checks:
        step = c["metrics"].get("step") or {}
        if not step.get("estimated") or None in step["estimated"]:
            continue
        t = float(step["dt"]) * np.arange(len(step["estimated"]))
        mean, spread = np.asarray(step["estimated"], float), np.asarray(step["spread"], float)
        curves = {"estimated from the flight (mean of the windows)": (t, mean)}
        if step.get("expected"):
            curves[f"expected ({c['metrics'].get('against', 'promise')})"] = (t, np.asarray(step["expected"], float))
        band = {"± one standard deviation over the windows": (t, mean - spread, mean + spread)}
        title = f"{c['loop']} on flight {c['log_id']}: {c['verdict']}"
        parts.append(figures.step_figure(curves, title, band))
    return section("Field checks (later flights of these gains)", *parts)


def _summary(run: dict) -> str:
    rows = [
        ("status", run["status"]),
        ("reason", run.get("reason") or ""),
        ("method", run["method"]),
        ("aircraft", f"{run.get('aircraft_name') or ''} ({run['aircraft']})"),
        ("log", f"{run['log_id']} (started {run.get('start_utc') or 'at an unknown UTC time'})"),
        (
            "experiment",
            f"{run['kind']}, window {run['window'][0]:.2f}–{run['window'][1]:.2f} s, "
            f"Ts {1e3 * float(run['sample_time']):.1f} ms",
        ),
    ]
    return section("Summary", table(["", ""], rows, ["", "status"]))


def _experiment(lake: Folder, run: dict) -> str:
    """The experiment's time histories, the window marked: the log's widest span that holds its signals."""
    from ingest.datasets import DatasetError, LakeLog, extract, span

    where = LakeLog(lake, run["log_id"])
    try:
        wide = span(where, run["loop"], run["kind"])
        data = extract(
            where, run["loop"], run["kind"], window=wide, sample_time=float(run["sample_time"]), gap_limit=float("inf")
        )
    except (DatasetError, OSError) as exc:
        return section("Experiment", paragraph(f"the log's signals could not be read from the lake: {exc}", "note"))
    panels = {
        title: {label: data.signals[role] for role, label in roles if role in data.signals}
        for title, roles in _PANELS.items()
    }
    panels = {k: v for k, v in panels.items() if v}
    return section("Experiment", figures.time_history_figure(data.t, panels, tuple(run["window"])))


def _loops(documents: dict, Ts: float) -> list[str]:
    """Per loop: the reference model against the tuned loop predicted on the model identified from the data."""
    from tuning.px4_cascade import model_from_document, reference_from_document

    parts = []
    predicted = documents.get("predicted_closed_loop") or {}
    for role, name in (("inner", "Inner loop"), ("outer", "Outer loop")):
        model = (documents.get("reference_models") or {}).get(role)
        if not model:
            continue
        curves = {
            f"reference model M (ω_n {model['wn']:.3g} rad/s, ζ {model['zeta']:.2g})": reference_from_document(
                model, Ts
            )
        }
        if predicted.get(role):
            curves["tuned loop, predicted on the data's model"] = model_from_document(predicted[role])
        t = np.arange(round(_STEP_S / Ts)) * Ts
        steps = {label: (t, _step(T, t)) for label, T in curves.items()}
        parts.append(
            section(
                f"{name}: reference model and tuned loop",
                figures.bode_figure(curves, name),
                figures.step_figure(steps, f"{name}: unit-step response"),
            )
        )
    if predicted:
        import control

        poles = {role: control.poles(model_from_document(doc)) for role, doc in predicted.items() if doc}
        stable = all(np.all(np.abs(p) < 1) for p in poles.values())
        note = "every pole inside the unit circle" if stable else "a pole on or outside the unit circle: unstable"
        parts.append(
            section("Closed-loop poles on the data's model", figures.poles_figure(poles, note), paragraph(note))
        )
    return parts


def _step(T, t: np.ndarray) -> np.ndarray:
    import control

    return np.asarray(control.step_response(T, T=t).outputs, dtype=float).ravel()


def _certificates(documents: dict) -> list[str]:
    parts = []
    for role, c in (documents.get("certificates") or {}).items():
        curve = c.get("curve") or {}
        body = [paragraph(f"{c['status']}: {c['reason']}")]
        band = c.get("band") or [None, None]
        if band[0] is not None:
            body.append(paragraph(f"excited band {band[0]:.3g}–{band[1]:.3g} rad/s", "note"))
        if curve.get("w"):
            body.insert(
                0,
                figures.certificate_figure(
                    curve["w"],
                    curve["delta"],
                    c.get("threshold") or 0.95,
                    c.get("binding_frequency"),
                    f"{role} loop: the data-driven stability test",
                    curve.get("upper"),
                    c.get("confidence"),
                ),
            )
        parts.append(section(f"Certificate, {role} loop", *body))
    return parts


def _gains(run: dict) -> str:
    """The gains table: in the log, tuned, the change, and what the flight stack itself chose where it did."""
    stack = (run.get("artefacts") or {}).get("flight_stack") or {}
    chose = stack.get("gains") or {}
    rows = []
    for g in run["gains"]:
        before, after = g.get("log_value"), g["value"]
        change = f"{(after - before) / abs(before):+.0%}" if before not in (None, 0) else ""
        theirs = (chose.get(g["parameter"]),) if chose else ()
        rows.append((g["parameter"], g["loop"], before, after, change, *theirs))
    columns = ["parameter", "loop", "in the log", "tuned", "change", *((f"{stack['source']} chose",) if chose else ())]
    return section("Gains", table(columns, rows))


def _scorecard(card: dict) -> str:
    """Tuned against flown on the data's model: the figures ``recommended`` rests on, and the verdict."""
    from tuning.scorecard import FIGURES

    rows = [(f"{label} [{unit}]", card["tuned"].get(key), card["flown"].get(key)) for key, label, unit in FIGURES]
    return section(
        "Tuned against flown", table(["on the data's model", "tuned", "flown"], rows), paragraph(card["verdict"])
    )


def _words(run: dict, documents: dict) -> str:
    items = list(documents.get("warnings") or [])
    for role, c in (documents.get("certificates") or {}).items():
        items += [f"{role} certificate assumes: {a}" for a in c.get("assumptions") or []]
    if run["status"] in ("rejected", "uncertified", "keep current", "failed"):
        items.insert(0, f"what to do next: {run.get('reason') or 'see the certificates above'}")
    if not items:
        return ""
    return section("Warnings, assumptions, next steps", *(paragraph(i) for i in items))
