"""Vicon Nexus trajectory CSV exports: marker trajectories → rigid-body poses (Kabsch), occlusions, units.

A Nexus "Trajectories" section is: the word ``Trajectories``, the frame rate, a row of
``Subject:Marker`` names (one per X/Y/Z triple), ``Frame, Sub Frame, X, Y, Z, …``, a units row
(``mm``), then one row per frame; blank cells are occluded markers. Nexus exports markers, not
rigid bodies, so each subject's pose is fitted per frame: position is the centroid of its markers
and attitude the rotation (Kabsch / orthogonal Procrustes) that carries its marker constellation
from the first fully visible frame onto the current one. The body frame is therefore the world
frame at that reference frame: start the take with the aircraft level and facing +X.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .csvtake import read_take_rows
from .frames import UP_AXES, quaternion_from_matrix
from .ulog import IngestError

__all__ = ["ViconTrial", "is_vicon_csv", "read_vicon_csv"]

_UNITS = {"mm": 1e-3, "m": 1.0, "cm": 1e-2}


@dataclass
class ViconTrial:
    """The subjects of one Nexus trial as NED/FRD poses (``time_s, x, y, z, qw, qx, qy, qz``)."""

    path: Path
    rate: float
    bodies: dict[str, pd.DataFrame] = field(default_factory=dict)
    occluded: dict[str, int] = field(default_factory=dict)


def is_vicon_csv(path: str | os.PathLike) -> bool:
    """Whether a CSV file has a Nexus ``Trajectories`` section (a Motive take is known by its line 1)."""
    with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:
        for number, row in enumerate(csv.reader(f)):
            cells = [c.strip() for c in row]
            if cells and cells[0] == "Trajectories":
                return True
            if number == 0 and ("Format Version" in cells or "Capture Frame Rate" in cells):
                return False  # the reader would parse the whole take a second time to find nothing
    return False


def read_vicon_csv(path: str | os.PathLike, *, units: str | None = None, up: str = "z") -> ViconTrial:
    """Read a Nexus trajectories export into rigid-body poses (NED, metres; body FRD → NED).

    ``units`` overrides the file's units row; ``up`` is the lab's up axis (``"z"``, Nexus's
    default, or ``"y"``). A frame where fewer than three of a subject's markers are visible is
    dropped and counted in ``occluded``.

    Raises IngestError naming the line that is wrong.
    """
    p, rows = read_take_rows(path, up)
    start = next((i for i, r in enumerate(rows) if r and r[0].strip() == "Trajectories"), None)
    if start is None:
        raise IngestError(f"{p}: no 'Trajectories' section (export trajectories from Nexus as CSV)")
    try:
        rate = float(rows[start + 1][0])
    except (IndexError, ValueError):
        raise IngestError(f"{p}: line {start + 2}: expected the frame rate in Hz after 'Trajectories'") from None
    if len(rows) < start + 5:
        lines = f"lines {start + 3}–{start + 5}"
        raise IngestError(f"{p}: the Trajectories section lacks its marker, axis and units rows ({lines})")
    names, axes, unit_row = rows[start + 2], rows[start + 3], rows[start + 4]
    if [a.strip() for a in axes[:2]] != ["Frame", "Sub Frame"]:
        raise IngestError(f"{p}: line {start + 4}: expected 'Frame,Sub Frame,X,Y,Z,…'")
    unit = (units or next((u.strip() for u in unit_row[2:] if u.strip()), "mm")).lower()
    if unit not in _UNITS:
        raise IngestError(f"{p}: line {start + 5}: length units {unit!r} unknown; give units as m or mm")
    markers: dict[str, dict[str, int]] = {}
    for j in range(2, len(axes) - 2, 3):
        name = names[j].strip() if j < len(names) else ""
        if [a.strip().upper() for a in axes[j : j + 3]] != ["X", "Y", "Z"] or not name:
            raise IngestError(f"{p}: line {start + 3}, column {j + 1}: expected a marker name over X, Y, Z columns")
        subject, _, marker = name.rpartition(":")
        markers.setdefault(subject or name, {})[marker or name] = j
    body_rows = []
    for i in range(start + 5, len(rows)):
        if not rows[i] or not rows[i][0].strip():
            break  # a blank line ends the section
        body_rows.append((i, rows[i]))
    if not body_rows:
        raise IngestError(f"{p}: the Trajectories section has no frames")
    width = len(axes)
    values = np.full((len(body_rows), width), np.nan)
    for k, (i, row) in enumerate(body_rows):
        for j, cell in enumerate(row[:width]):
            if cell.strip():
                try:
                    values[k, j] = float(cell)
                except ValueError:
                    raise IngestError(f"{p}: line {i + 1}, column {j + 1}: {cell!r} is not a number") from None
    time_s = (values[:, 0] - values[0, 0]) / rate + np.nan_to_num(values[:, 1]) / rate
    T = UP_AXES[up]
    trial = ViconTrial(p, rate)
    for subject, columns in markers.items():
        if len(columns) < 3:
            raise IngestError(f"{p}: subject {subject!r} has {len(columns)} markers; a pose needs at least 3")
        cloud = np.stack([values[:, j : j + 3] for j in columns.values()], axis=1) * _UNITS[unit]  # (n, m, 3)
        cloud = cloud @ T.T  # lab axes → NED
        position, rotation, ok = _fit_poses(cloud)
        trial.occluded[subject] = int((~ok).sum())
        if not ok.any():
            raise IngestError(f"{p}: subject {subject!r} never has three markers visible in the same frame")
        q = quaternion_from_matrix(rotation[ok])
        trial.bodies[subject] = pd.DataFrame(
            {
                "time_s": time_s[ok],
                "x": position[ok, 0],
                "y": position[ok, 1],
                "z": position[ok, 2],
                "qw": q[:, 0],
                "qx": q[:, 1],
                "qy": q[:, 2],
                "qz": q[:, 3],
            }
        )
    return trial


def _fit_poses(cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroids, rotations from the reference constellation, and which frames had ≥ 3 markers."""
    visible = ~np.isnan(cloud).any(axis=2)
    full = np.flatnonzero(visible.all(axis=1))
    n = len(cloud)
    position = np.full((n, 3), np.nan)
    rotation = np.tile(np.eye(3), (n, 1, 1))
    ok = visible.sum(axis=1) >= 3
    if not full.size:
        return position, rotation, np.zeros(n, bool)
    reference = cloud[full[0]]
    # frames with the same visible markers share one batched SVD
    for mask in np.unique(visible[ok], axis=0):
        rows = np.flatnonzero(ok & (visible == mask).all(axis=1))
        ref = reference[mask] - reference[mask].mean(axis=0)
        cur = cloud[rows][:, mask]
        centre = cur.mean(axis=1, keepdims=True)
        H = np.einsum("mi,nmj->nij", ref, cur - centre)  # Σ ref·curᵀ per frame
        U, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", Vt, U)))
        D = np.zeros((len(rows), 3, 3))
        D[:, 0, 0] = D[:, 1, 1] = 1.0
        D[:, 2, 2] = d
        R = np.einsum("nji,njk,nlk->nil", Vt, D, U)  # V·D·Uᵀ: cur ≈ R·ref
        rotation[rows] = R
        # centroid of the whole constellation, from the visible markers and the fitted rotation
        offset = reference.mean(axis=0) - reference[mask].mean(axis=0)
        position[rows] = centre[:, 0] + np.einsum("nij,j->ni", R, offset)
    return position, rotation, ok
