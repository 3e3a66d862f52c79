"""Parameter files of a run's gains: QGroundControl ``.params``, PX4 shell ``param set`` lines, ArduPilot ``.parm``."""

from __future__ import annotations

import numpy as np
import sqlalchemy as sa

from .queries import AUTOPILOT_FORMATS, StoreQueryError
from .schema import dataset, gain, log, tuning_run

__all__ = [
    "FORMATS",
    "changed_gains",
    "default_format",
    "export_run",
    "float32_text",
    "parse_parm",
    "parse_qgc",
    "run_autopilot",
]

FORMATS = ("qgc", "px4-shell", "ardupilot")

_REAL32 = 9  # MAVLink MAV_PARAM_TYPE_REAL32


def float32_text(value: float) -> str:
    """The shortest decimal that reads back as the same float32 (what the autopilot stores)."""
    return np.format_float_positional(np.float32(value), unique=True, trim="-")


def changed_gains(engine: sa.Engine, run_id: int) -> list[tuple[str, float]]:
    """(parameter, value) of the run's gains that differ, as float32, from the values in its log."""
    with engine.connect() as conn:
        run = conn.execute(sa.select(tuning_run.c.id, tuning_run.c.status).where(tuning_run.c.id == run_id)).first()
        if run is None:
            raise StoreQueryError(f"no tuning run {run_id} in the store: list runs with `ddtune runs`")
        rows = conn.execute(
            sa.select(gain.c.parameter, gain.c.value, gain.c.log_value)
            .where(gain.c.run_id == run_id)
            .order_by(gain.c.parameter)
        ).all()
    return [(p, float(v)) for p, v, old in rows if old is None or np.float32(v) != np.float32(old)]


def run_autopilot(engine: sa.Engine, run_id: int) -> str | None:
    """``"ardupilot"`` or ``"px4"``: whose log the run tuned (None: no such run)."""
    with engine.connect() as conn:
        row = conn.execute(
            sa.select(log.c.format)
            .select_from(
                tuning_run.join(dataset, dataset.c.id == tuning_run.c.dataset_id).join(
                    log, log.c.id == dataset.c.log_id
                )
            )
            .where(tuning_run.c.id == run_id)
        ).first()
    if row is None:
        return None
    return next((a for a, formats in AUTOPILOT_FORMATS.items() if row[0] in formats), "px4")


def default_format(engine: sa.Engine, run_id: int, out: str | None = None) -> str:
    """The format a run exports to when none is asked for: its autopilot's (``--out x.parm`` asks for ArduPilot's)."""
    if out is not None and str(out).lower().endswith((".parm", ".param")):
        return "ardupilot"
    return "ardupilot" if run_autopilot(engine, run_id) == "ardupilot" else "qgc"


def export_run(
    engine: sa.Engine,
    run_id: int,
    fmt: str = "qgc",
    vehicle_id: int = 1,
    component_id: int = 1,
    *,
    force: bool = False,
) -> str:
    """The run's changed gains as a QGroundControl ``.params`` file (``"qgc"``), ``"px4-shell"`` lines, or an
    ArduPilot parameter file (``"ardupilot"``: ``NAME,VALUE`` lines after ``#`` comments, which Mission
    Planner and MAVProxy load). A run's gains export only to its own autopilot's formats.

    QGC lines are ``vehicle_id<TAB>component_id<TAB>NAME<TAB>value<TAB>9`` (9 = REAL32), after
    ``#`` comment lines (REFERENCES.md section 4). Only a ``recommended`` run is exported unless
    ``force``: a rejected, uncertified or comparison-only tuning is refused naming its status.
    """
    with engine.connect() as conn:
        row = conn.execute(sa.select(tuning_run.c.status).where(tuning_run.c.id == run_id)).first()
    if row is None:
        raise StoreQueryError(f"no tuning run {run_id} in the store: list runs with `ddtune runs`")
    if row[0] != "recommended" and not force:
        raise StoreQueryError(
            f"run {run_id} is {row[0]!r}, not 'recommended': its gains are not offered for flight "
            "(pass --force to export them anyway)"
        )
    if not 1 <= int(vehicle_id) <= 255:
        raise StoreQueryError(f"vehicle id {vehicle_id} must be a MAVLink system id from 1 to 255")
    params = changed_gains(engine, run_id)
    if not params:
        raise StoreQueryError(f"run {run_id} changes no gain from the values in its log: there is nothing to export")
    # a forced export carries its status into the file, so it cannot pass for a recommendation later
    status = row[0]
    forced = []
    if status != "recommended":
        forced = [f"# NOT RECOMMENDED: run {run_id} is {status!r}, exported with --force"]
    if fmt not in FORMATS:
        raise StoreQueryError(f"export format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    autopilot = run_autopilot(engine, run_id)
    if (fmt == "ardupilot") != (autopilot == "ardupilot"):
        names = "ArduPilot's ATC_*" if autopilot == "ardupilot" else "PX4's"
        fits = "ardupilot (.parm)" if autopilot == "ardupilot" else "qgc or px4-shell"
        raise StoreQueryError(f"run {run_id} tuned {names} parameters: export it as {fits}, not {fmt}")
    if fmt == "ardupilot":
        lines = [f"# ArduPilot parameters tuned by ddtune run {run_id}", *forced]
        lines += [f"{p},{float32_text(v)}" for p, v in params]
    elif fmt == "qgc":
        lines = [
            f"# Onboard parameters for Vehicle {vehicle_id}, tuned by ddtune run {run_id}",
            *forced,
            "#",
            "# Vehicle-Id Component-Id Name Value Type",
        ]
        lines += [f"{vehicle_id}\t{component_id}\t{p}\t{float32_text(v)}\t{_REAL32}" for p, v in params]
    elif fmt == "px4-shell":
        lines = [f"# ddtune run {run_id}", *forced] + [f"param set {p} {float32_text(v)}" for p, v in params]
    return "\n".join(lines) + "\n"


def parse_qgc(text: str) -> dict[str, float]:
    """{NAME: value} from a QGroundControl ``.params`` text (comments skipped; five TAB-separated fields)."""
    out: dict[str, float] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        fields = line.split("\t")
        if len(fields) != 5:
            raise ValueError(f"line {number}: expected 5 TAB-separated fields, got {len(fields)}: {line!r}")
        out[fields[2]] = float(np.float32(fields[3]))
    return out


def parse_parm(text: str) -> dict[str, float]:
    """{NAME: value} from an ArduPilot parameter file (``NAME,VALUE`` or ``NAME VALUE`` lines; ``#`` comments)."""
    out: dict[str, float] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 2:
            raise ValueError(f"line {number}: expected NAME,VALUE, got {line!r}")
        out[fields[0]] = float(np.float32(fields[1]))
    return out
