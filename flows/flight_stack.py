"""What the flight stack itself chose for a tuned loop pair, to put beside ddtune's gains.

A PX4 log of an autotune flight holds the autotuner's own result: the gains it computed for each
axis (its status topic's ``kc``, ``ki``, ``kd``, ``att_p``, at the end of the axis's excitation)
and, when it applied them and the log ran on past disarm (``SDLOG_MODE`` 2), the parameters it
saved. An ArduCopter log's gains in force are the flown ones, already shown beside each tuned
gain; nothing more is recorded for it here.
"""

from __future__ import annotations

import numpy as np

from ingest import lake as lake_io
from ingest.datasets import Dataset
from ingest.location import Folder
from ingest.meta import LogMeta

__all__ = ["flight_stack_choice"]

_STATUS_GAINS = ("kc", "ki", "kd", "att_p")


def flight_stack_choice(lake: Folder, meta: LogMeta, data: Dataset, tuned: dict[str, float]) -> dict | None:
    """PX4's autotuner's result for the gains ddtune tuned (``tuned``: PX4 name → value), or None.

    Returns ``{"source", "gains", "computed", "saved_at_s"}``: ``gains`` are the parameters it
    saved after the experiment (the later changes of the tuned names in the log), else the ones
    its status reports it computed; ``computed`` the latter, by PX4 name; ``saved_at_s`` when it
    saved them (None: not saved in this log). None for other logs and experiments.
    """
    from tuning import px4

    if meta.format != "ulog" or "autotune_status" not in meta.groups or data.kind != "closed-loop-reference":
        return None
    axis = data.loop.split("-")[0]
    if axis not in ("roll", "pitch", "yaw"):
        return None
    end = data.window[1]
    computed = _computed_at(lake, meta.log_id, end)
    computed_gains = px4.autotuner_parameters(axis, **computed) if computed else {}
    start_us = meta.start_timestamp_us
    saved, saved_at = {}, None
    for ts, name, value in meta.changed_parameters:
        at = (ts - start_us) / 1e6
        if at > end and (name in tuned or name in computed_gains) and isinstance(value, int | float):
            saved[name], saved_at = float(value), at
    if not saved and not computed_gains:
        return None
    shown = saved or computed_gains
    return {
        "source": "PX4's autotuner",
        "gains": {k: shown[k] for k in tuned if k in shown},  # in the order ddtune lists its own
        "computed": {k: computed_gains[k] for k in tuned if k in computed_gains},
        "saved_at_s": saved_at,
    }


def _computed_at(lake: Folder, log_id: str, end: float) -> dict[str, float] | None:
    """The status's gains at its first sample after ``end`` (the autotuner designs when an axis's state ends)."""
    columns = {}
    for name in _STATUS_GAINS:
        found = lake_io.read_column(lake, "autotune_status", log_id, name)
        if found is None:
            return None
        columns[name] = found
    t, kc = columns["kc"]
    after = np.flatnonzero((t >= end) & (kc > 0))
    if not after.size:
        return None
    k = after[0]
    values = {}
    for name, (tn, vn) in columns.items():
        j = int(np.argmin(np.abs(tn - t[k])))
        values[name] = float(vn[j]) if np.isfinite(vn[j]) else 0.0
    return values
