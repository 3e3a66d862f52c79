"""What the command line prints: run tables with their legend, a run in full, ingest lines, CSV and JSON cells.

Pure text from the plain data the commands return (``flows.work`` entries, ``store.queries``
rows): no store, no lake, no printing.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

__all__ = [
    "RUNS_LEGEND",
    "aircraft_label",
    "backfill_text",
    "csv_text",
    "describe_run",
    "failures_text",
    "flight_stack_line",
    "ingest_line",
    "json_value",
    "missing",
    "number",
    "run_rows_text",
    "scorecard_line",
    "table_text",
    "tune_runs_text",
]

RUNS_LEGEND = (
    "margin: the smaller of the two loops' certificate margins, 0.95 − the largest 95 % upper bound of"
    " |Δ(e^jω)| over the frequencies the data resolve (> 0 certified; – not computed). cost J_i: the rate"
    " loop's virtual-reference cost. ω_n i/o: the inner"
    " and outer reference models' natural frequencies, rad/s."
)


def tune_runs_text(runs: list[dict]) -> str:
    """The runs of ``ddtune tune`` / ``ddtune demo``: one row each, the reason of any not recommended, a legend."""
    if not runs:
        return ""
    head = (
        f"{'run':>4}  {'aircraft':<14} {'loop pair':<15} {'kind':<22} {'status':<15} {'margin':>6} {'cost J_i':>9}"
        f" {'ω_n i/o':>11}  gains (tuned ← in log)"
    )
    lines = [head, "-" * len(head)]
    for r in runs:
        margin = r["certificate"].get("margin")
        shown = ", ".join(
            f"{k} {v:.4g} ← {r['previous'][k]:.4g}" if r["previous"].get(k) is not None else f"{k} {v:.4g}"
            for k, v in r["gains"].items()
            if r["previous"].get(k) != v  # a gain the tuning leaves as flown (PX4's K = 1) is not news
        )
        wn = r.get("wn") or {}
        bandwidths = "/".join(format(wn[k], ".3g") if wn.get(k) is not None else "–" for k in ("inner", "outer"))
        lines.append(
            f"{r['run_id']:>4}  {aircraft_label(r['aircraft'], r['aircraft_name']):<14} {r['loop']:<15} "
            f"{r['kind']:<22} {r['status']:<15} {'–' if margin is None else format(margin, '.2f'):>6} "
            f"{number(r.get('cost', {}).get('inner')):>9} {bandwidths:>11}  {shown}"
        )
        stack = flight_stack_line(r.get("flight_stack"))
        if stack:
            lines.append(f"      {stack}")
        card = scorecard_line(r.get("scorecard"))
        if card:
            lines.append(f"      {card}")
        if r["status"] != "recommended":
            lines.append(f"      {r['reason']}")
    lines.append(f"\n{RUNS_LEGEND}")
    return "\n".join(lines) + "\n"


def scorecard_line(card: dict | None) -> str:
    """ "tuned ← flown on the data's model: crossover 25.6 ← 42 rad/s, …": the scorecard in one line, or ""."""
    if not card:
        return ""
    from tuning.scorecard import FIGURES

    shown = [
        f"{label} {number(card['tuned'].get(key))} ← {number(card['flown'].get(key))} {unit}"
        for key, label, unit in FIGURES[:5]
    ]
    return "tuned ← flown, on the data's model: " + ", ".join(shown)


def flight_stack_line(choice: dict | None) -> str:
    """ "PX4's autotuner chose (saved at 93.3 s): MC_ROLLRATE_P 0.1021, …": the stack's own gains, or ""."""
    if not choice or not choice.get("gains"):
        return ""
    when = f"saved at {choice['saved_at_s']:.1f} s" if choice.get("saved_at_s") is not None else "computed, not saved"
    gains = ", ".join(f"{k} {v:.4g}" for k, v in choice["gains"].items())
    return f"{choice['source']} chose ({when}): {gains}"


def report_hint(runs: list[dict]) -> str:
    """How to see a run in full: the report command (``ddtune tune``'s last line)."""
    ids = [str(r["run_id"]) for r in runs if r.get("run_id") is not None]
    example = ids[0] if ids else "RUN"
    return f"report of a run (Bode, steps, certificate, gains): ddtune report {example} --out run-{example}.html" + (
        f"  (runs {', '.join(ids)})" if len(ids) > 1 else ""
    )


def failures_text(failed: list[dict]) -> str:
    """Each input not tuned, with its reason; a log with nothing to tune lists its loop pairs and the advice."""
    lines = []
    for f in failed:
        if f.get("store"):  # a flow's closing step the store was not there for
            lines.append(f"the store at {f['store']}: {f['reason']}")
            continue
        what = f"{f['loop']} not tuned" if f.get("loop") else "not tuned"
        reason, _, advice = f["reason"].partition("; to tune this aircraft, ")
        lines.append(f"{f.get('path') or f.get('log_id')}: {what}: {reason}")
        lines += [f"  {loop}: {why}" for loop, why in (f.get("loops") or {}).items()]
        if advice:
            lines.append(f"  to tune this aircraft, {advice}")
    return "".join(f"{line}\n" for line in lines)


def backfill_text(root: str, result: dict) -> str:
    """A backfill's summary line, its duplicates, and the runs table (``ddtune backfill``)."""
    counts = {k: len(result[k]) for k in ("ingested", "skipped", "duplicates", "failed")}
    lines = [
        f"backfill {root}: {counts['ingested']} ingested, {counts['skipped']} already in the lake, "
        f"{counts['duplicates']} duplicates, {counts['failed']} failed; {len(result['runs'])} runs"
    ]

    def shown(path: str) -> str:  # a path under DIR (or a URL's prefix) as the user sees it, relative to DIR
        if "://" in root:
            return path.removeprefix(root.rstrip("/") + "/")
        p, base = Path(path), Path(root).absolute()
        return str(p.relative_to(base)) if p.is_relative_to(base) else path

    lines += [f"  duplicate: {shown(d['path'])} has the bytes of {shown(d['same_as'])}" for d in result["duplicates"]]
    text = "".join(f"{line}\n" for line in lines)
    return text + ("\n" + tune_runs_text(result["runs"]) if result["runs"] else "")


def retune_text(source: str, result: dict) -> str:
    """A retune's summary line, the gains that drifted, the watermarks and the runs table (``ddtune retune``)."""
    tuned = {r["log_id"] for r in result["runs"]}
    lines = [
        f"retune {source}: {len(result['ingested'])} new files, {len(tuned)} logs tuned, "
        f"{len(result['left'])} left (not after the watermark, before --since, or no start time), "
        f"{len(result['drift'])} gains drifted"
    ]
    lines += [
        f"  drift: run {d['run_id']} {aircraft_label(d['aircraft'], None)} {d['parameter']} {d['previous']:.4g} → "
        f"{d['new']:.4g} ({d['change']:+.0%} since run {d['previous_run']})"
        for d in result["drift"]
    ]
    lines += [
        f"  field check: run {c['run_id']} {c['loop']} on {c['log_id']}: {c['verdict']}"
        + (f" ({c['matching_error']:.0%} RMS from the {c['against']})" if c.get("matching_error") is not None else "")
        for c in result.get("checks", [])
    ]
    lines += [f"  watermark: {aircraft_label(a, None)} {t}" for a, t in result["watermarks"].items()]
    text = "".join(f"{line}\n" for line in lines)
    return text + ("\n" + tune_runs_text(result["runs"]) if result["runs"] else "")


def aircraft_label(aircraft_id: str, name: str | None, width: int = 14) -> str:
    """The aircraft's name, else its id, fitted to ``width``: a long id keeps its distinguishing end.

    >>> aircraft_label("uuid-0000000000000000dd7e0000", None)
    '…00000dd7e0000'
    >>> aircraft_label("x", "bravo")
    'bravo'
    """
    text = name or aircraft_id
    return text if len(text) <= width else "…" + text[-(width - 1) :]


def run_rows_text(rows: list[dict]) -> str:
    """The rows of ``ddtune runs`` (:func:`store.queries.run_rows`) as a table with the reasons and a legend."""
    lines = [
        f"{'run':>4}  {'time (UTC)':<16} {'aircraft':<14} {'loop pair':<15} {'kind':<22} {'status':<15}"
        f" {'ω_n i/o':>11} {'margin i/o':>11} {'cost J_i':>9}"
    ]
    lines.append("-" * len(lines[0]))
    for r in rows:
        wn = "/".join(number(r[k]) or "–" for k in ("wn_inner", "wn_outer"))
        margins = "/".join("–" if missing(r[k]) else f"{r[k]:.2f}" for k in ("margin_inner", "margin_outer"))
        when = "" if missing(r["time"]) else r["time"].strftime("%Y-%m-%d %H:%M")
        lines.append(
            f"{r['run']:>4}  {when:<16} {aircraft_label(r['aircraft'], r['name']):<14} {r['loop']:<15} "
            f"{r['kind']:<22} {r['status']:<15} {wn:>11} {margins:>11} {number(r['cost_inner']):>9}"
        )
        if r["status"] != "recommended" and r["reason"]:
            lines.append(f"      {r['reason']}")
    lines.append(f"\n{RUNS_LEGEND}\nddtune show RUN: one run in full")
    return "\n".join(lines) + "\n"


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
    stack = flight_stack_line(a.get("flight_stack"))
    if stack:
        lines.append(f"  {stack}")
    card = scorecard_line(a.get("scorecard"))
    if card:
        lines += [f"  {card}", f"    {a['scorecard']['verdict']}"]
    for loop, c in (a.get("certificates") or {}).items():
        band = [x for x in c.get("band") or [] if x is not None]
        figures = [
            f"sup|Δ| {number(c['delta'])}, margin {number(c['margin'])}" if c.get("delta") is not None else "",
            f"band {number(band[0])}–{number(band[1])} rad/s" if len(band) == 2 else "",
            f"binding at {number(c['binding_frequency'])} rad/s" if c.get("binding_frequency") is not None else "",
        ]
        lines.append(f"  certificate {loop}: {'; '.join([c['status'], *filter(None, figures)])}")
        lines.append(f"    {c['reason']}")
        lines += [f"    assumes: {x}" for x in c.get("assumptions", [])]
    for loop, m in (a.get("reference_models") or {}).items():
        extra = "".join(f", {k} {number(m[k])}" for k in ("zero", "pole") if m.get(k) is not None)
        lines.append(
            f"  reference {loop}: ω_n {number(m.get('wn'))} rad/s, ζ {number(m.get('zeta'))}, "
            f"delay {number(m.get('delay_s'))} s{extra}"
        )
    if a.get("instrument"):
        lines.append(f"  instrument: {a['instrument']}")
    search = a.get("bandwidth_search") or []
    if search:
        lines.append("  bandwidth search (ω_n rad/s: verdict):")
        for step in search:
            why = "" if step["passed"] else f" — {step['reason']}"
            lines.append(f"    {number(step['wn']):>6}: {step['status']}{why}")
    warnings = list(a.get("warnings", [])) + list(a.get("dataset_warnings", []))
    lines += [f"  warning: {w}" for w in warnings]
    lines += [f"  window: {d}" for d in a.get("detection", [])]
    shown = ("crossover", "phase_margin", "predicted_jmr_inner", "seconds")
    figures = {k: v for k, v in run["metrics"].items() if any(k.startswith(p) for p in shown)}
    if figures:
        lines.append("  " + ", ".join(f"{k} {number(v)}" for k, v in sorted(figures.items())))
    return "\n".join(lines) + "\n"


def missing(x) -> bool:
    return x is None or (isinstance(x, float) and x != x) or str(x) == "NaT"


def ingest_line(d: dict) -> str:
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


def _cell(x) -> str:
    if missing(x):
        return ""
    if isinstance(x, float):
        return format(x, ".6g")
    return str(x)


def table_text(rows: list[dict], columns: list[str]) -> str:
    """Right-aligned columns under their names; zero rows print the names and "0 rows"."""
    cells = [[_cell(r.get(c)) for c in columns] for r in rows]
    widths = [max([len(c), *(len(row[i]) for row in cells)]) for i, c in enumerate(columns)]
    lines = [" ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True))]
    lines += [" ".join(x.rjust(w) for x, w in zip(row, widths, strict=True)) for row in cells]
    if not rows:
        lines.append("0 rows")
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict], columns: list[str]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([["" if missing(r.get(c)) else r.get(c) for c in columns] for r in rows])
    return buffer.getvalue()


def json_value(x):
    if missing(x):
        return None
    if hasattr(x, "isoformat"):
        return x.isoformat()
    if hasattr(x, "item"):  # numpy scalars from a DuckDB frame
        return x.item()
    return x


def number(x) -> str:
    return "" if x is None else f"{x:.3g}"


def checks_text(checks: list[dict]) -> str:
    """Field checks as a table (``ddtune check``): log, loop, run, verdict, error, rise and overshoot, then why."""
    if not checks:
        return "no loop of these logs moved its setpoint or flies a tuned run's gains: nothing to check\n"

    def ms(value) -> str:
        return "-" if value is None or value != value else f"{1e3 * value:.0f} ms"

    def pct(value) -> str:  # a fraction
        return "-" if value is None or value != value else f"{value:.0%}"

    def percent(value) -> str:  # already in percent (step_info's overshoot)
        return "-" if value is None or value != value else f"{value:.0f}%"

    header = f"{'log':<17} {'loop':<15} {'run':>5} {'verdict':<22} {'error':>6} {'rise':>7} {'overshoot':>9}"
    lines = [header]
    for c in checks:
        # a flight of gains ddtune did not tune is held to another run's model: "(2)" names that run
        run = "-" if c["run_id"] is None else str(c["run_id"])
        if c["run_id"] is None and c.get("model_run_id"):
            run = f"({c['model_run_id']})"
        lines.append(
            f"{c['log_id']:<17} {c['loop']:<15} {run:>5} {c['verdict']:<22} {pct(c['matching_error']):>6} "
            f"{ms(c.get('estimated_rise_time')):>7} {percent(c.get('estimated_overshoot')):>9}"
        )
    lines += [f"  {c['loop']} of {c['log_id']}: {c['reason']}" for c in checks if c["verdict"] != "delivered"]
    if any(c.get("model_run_id") and c["run_id"] is None for c in checks):
        lines.append("(N): the gains in force are no run's; they are held to their prediction on run N's plant model")
    return "".join(f"{line}\n" for line in lines)
