"""OptiTrack Motive CSV exports: rigid-body poses, with their header rows, units, rotation type and occlusions."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .csvtake import read_take_rows
from .frames import UP_AXES, normalise_quaternion
from .ulog import IngestError

__all__ = ["MotiveTake", "read_motive_csv"]

_UNITS = {"meters": 1.0, "millimeters": 1e-3, "centimeters": 1e-2}


@dataclass
class MotiveTake:
    """The rigid bodies of one take, as NED/FRD poses, and what the header said."""

    path: Path
    settings: dict[str, str]
    bodies: dict[str, pd.DataFrame] = field(default_factory=dict)
    occluded: dict[str, int] = field(default_factory=dict)


def read_motive_csv(path: str | os.PathLike, *, units: str | None = None, up: str = "y") -> MotiveTake:
    """Read a Motive CSV export (row 1 settings; Type / Name / ID / Rotation-Position rows; then
    ``Frame, Time (Seconds), X, Y, Z, W, X, Y, Z``). Positions in metres in NED, attitude
    quaternions body FRD → NED; frames where a body is occluded (blank cells) are dropped and
    counted. ``units`` overrides the file's ``Length Units``; ``up`` is the take's up axis
    (``"y"``, Motive's default, or ``"z"``: x forward, y left, z up).

    Raises IngestError naming the line or field that is wrong.
    """
    p, rows = read_take_rows(path, up)
    settings = {rows[0][i].strip(): rows[0][i + 1].strip() for i in range(0, len(rows[0]) - 1, 2)} if rows else {}
    if "Capture Frame Rate" not in settings and "Format Version" not in settings:
        raise IngestError(
            f"{p}: line 1 is not a Motive settings row (expected 'Format Version,…,Capture Frame Rate,…')"
        )
    header = next((i for i, r in enumerate(rows) if r and r[0].strip() == "Frame"), None)
    if header is None or header < 4:
        raise IngestError(f"{p}: no 'Frame, Time (Seconds), …' header row with Type/Name/ID/kind rows above it")
    rotation = settings.get("Rotation Type", "Quaternion")
    if rotation.lower() != "quaternion":
        raise IngestError(f"{p}: line 1: Rotation Type is {rotation!r}; export with Rotation Type = Quaternion")
    unit_name = (units or settings.get("Length Units", "Meters")).strip().lower()
    unit_name = {"m": "meters", "mm": "millimeters", "cm": "centimeters"}.get(unit_name, unit_name)
    if unit_name not in _UNITS:
        raise IngestError(f"{p}: length units {unit_name!r} unknown; give units as m, mm or cm")
    scale = _UNITS[unit_name]
    kinds, ids, names, types = rows[header - 1], rows[header - 2], rows[header - 3], rows[header - 4]
    axes = rows[header]
    data = rows[header + 1 :]
    columns: dict[str, dict[str, int]] = {}
    for j in range(2, len(axes)):
        if j >= len(types) or types[j].strip() != "Rigid Body":
            continue
        kind = kinds[j].strip() if j < len(kinds) else ""
        if kind not in ("Rotation", "Position"):
            continue
        if j >= len(names) or j >= len(ids):
            raise IngestError(
                f"{p}: line {header - 2}: the Name/ID header rows are shorter than the column header (column {j + 1} "
                "has no rigid body name): the export is damaged; export the take again"
            )
        body = names[j].strip() or ids[j].strip()
        columns.setdefault(body, {})[f"{kind[0]}{axes[j].strip()}"] = j
    if not columns:
        raise IngestError(f"{p}: no rigid body with Rotation and Position columns (markers alone cannot give a pose)")
    take = MotiveTake(p, settings)
    T = UP_AXES[up]
    for body, col in columns.items():
        need = ["RX", "RY", "RZ", "RW", "PX", "PY", "PZ"]
        missing = [n for n in need if n not in col]
        if missing:
            raise IngestError(f"{p}: rigid body {body!r} lacks columns {missing} in line {header + 1}")
        values = np.full((len(data), 8), np.nan)
        for k, r in enumerate(data):
            for m, name in enumerate(["time", *need]):
                j = 1 if name == "time" else col[name]
                cell = r[j].strip() if j < len(r) else ""
                if cell:
                    try:
                        values[k, m] = float(cell)
                    except ValueError:
                        raise IngestError(
                            f"{p}: line {header + 2 + k}, column {j + 1}: {cell!r} is not a number"
                        ) from None
        seen = np.isfinite(values).all(axis=1)
        take.occluded[body] = int((~seen).sum())
        v = values[seen]
        pos = (v[:, 5:8] * scale) @ T.T
        q = normalise_quaternion(np.column_stack([v[:, 4], v[:, 1:4] @ T.T]))
        take.bodies[body] = pd.DataFrame(
            {
                "time_s": v[:, 0],
                "x": pos[:, 0],
                "y": pos[:, 1],
                "z": pos[:, 2],
                "qw": q[:, 0],
                "qx": q[:, 1],
                "qy": q[:, 2],
                "qz": q[:, 3],
            }
        )
    return take
