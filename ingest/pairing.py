"""Pairing a mocap log with a flight log in the lake: align the clocks, check units and axes against the gyro.

The aligned poses become part of the flight log (``channels/mocap_pose/.../log_id=<flight>/
part-mocap-<mocap log id>.parquet``, ``t`` on the flight log's clock, ``time_offset_s`` the
applied offset), so a position-loop dataset can take its position from motion capture.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
import pyarrow as pa

from . import lake
from .align import Alignment, estimate_offset
from .meta import read_log_meta, write_log_meta
from .ulog import IngestError

__all__ = ["Pairing", "aligned_poses", "body_rates", "pair_mocap"]

_AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Pairing:
    """A mocap stream aligned to a flight log, and what the sanity checks found."""

    flight_log_id: str
    mocap_log_id: str
    source: str
    alignment: Alignment
    checks: dict[str, object] = field(default_factory=dict)


def body_rates(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame angular velocity [rad/s] between successive attitudes (w, x, y, z), at the midpoints.

    ω_b ≈ 2·vec(q_k⁻¹ ⊗ q_{k+1})/Δt, the small-rotation form (exact to second order at mocap rates).

    Examples
    --------
    >>> import numpy as np
    >>> from ingest.pairing import body_rates
    >>> t = np.array([0.0, 0.01]); a = 0.01  # a 1 rad/s pitch rotation
    >>> q = np.array([[1.0, 0, 0, 0], [np.cos(a / 2), 0, np.sin(a / 2), 0]])
    >>> np.round(body_rates(t, q)[1], 4).tolist()  # 2·sin(a/2)/Δt: exact to second order
    [[0.0, 1.0, 0.0]]
    """
    q = np.asarray(q, float)
    a, b = q[:-1], q[1:]
    b = np.where(np.sum(a * b, axis=1, keepdims=True) < 0, -b, b)  # the same rotation, the short way
    w1, x1, y1, z1 = a[:, 0], -a[:, 1], -a[:, 2], -a[:, 3]  # conj(a)
    w2, x2, y2, z2 = b.T
    vec = np.column_stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )
    t = np.asarray(t, float)
    return 0.5 * (t[1:] + t[:-1]), 2.0 * vec / np.diff(t)[:, None]


def pair_mocap(
    lake_root: str | os.PathLike,
    flight_log_id: str,
    mocap_log_id: str,
    *,
    body: str | None = None,
    estimate_drift: bool = False,
    min_quality: float = 0.8,
    max_offset: float = 2.0,
) -> Pairing:
    """Align a mocap log's rigid body to a flight log and store the aligned poses with the flight log.

    The offset comes from :func:`ingest.align.estimate_offset` (|ω| of the mocap quaternions
    against the gyro). Then two checks use the aligned streams:

    * axes: each gyro axis that moved must match the same mocap body axis with the same sign
      (correlation > 0.5); a Y-up take read as Z-up, or a rigid body defined facing another
      way, fails here.
    * units: the mocap speed's spread against the flight log's estimated speed (when the log
      has ``local_position``); a ratio near 1000 or 1/1000 means millimetres read as metres
      (or the reverse).

    Raises
    ------
    IngestError
        A log is missing, the body is ambiguous or unknown, the clocks do not align
        (:class:`ingest.align.AlignmentError`), or a check fails; the message says which
        option to change.
    """
    flight = read_log_meta(lake_root, flight_log_id)
    mocap = read_log_meta(lake_root, mocap_log_id)
    for name, meta, log_id in (("flight", flight, flight_log_id), ("mocap", mocap, mocap_log_id)):
        if meta is None:
            raise IngestError(f"the {name} log {log_id} is not in the lake at {lake_root}: ingest it first")
    if "angular_velocity" not in flight.groups:
        raise IngestError(f"flight log {flight_log_id} has no angular velocity to align the mocap stream to")
    poses = lake.read_channel(lake_root, "mocap_pose", mocap_log_id)
    sources = sorted(poses["source"].unique())
    chosen = [s for s in sources if body is None or s == body or s.endswith(f":{body}") or s.endswith(f"/{body}")]
    if body is None and len(sources) > 1:
        raise IngestError(f"mocap log {mocap_log_id} has several bodies ({', '.join(sources)}): choose one with --body")
    if not chosen:
        raise IngestError(f"mocap log {mocap_log_id} has no body {body!r}; it has {', '.join(sources)}")
    source = chosen[0]
    pose = poses[poses["source"] == source].sort_values("t")
    tm = pose["t"].to_numpy()
    qm = pose[["qw", "qx", "qy", "qz"]].to_numpy()
    gyro = lake.read_channel(lake_root, "angular_velocity", flight_log_id).sort_values("t")
    tg = gyro["t"].to_numpy()
    wg = gyro[["p", "q", "r"]].to_numpy()
    alignment = estimate_offset(
        tm, qm, tg, wg, estimate_drift=estimate_drift, min_quality=min_quality, max_offset=max_offset
    )
    aligned_t = tm + alignment.offset + alignment.drift * tm
    checks = {"axes": _check_axes(aligned_t, qm, tg, wg)}
    units = _check_units(lake_root, flight_log_id, aligned_t, pose[["x", "y", "z"]].to_numpy())
    if units is not None:
        checks["speed_ratio"] = units
    frame = pose.drop(columns=[c for c in ("aircraft_id", "log_id") if c in pose]).assign(
        t=aligned_t, time_offset_s=alignment.offset, source=f"mocap:{mocap_log_id}:{source}"
    )
    path = lake.channel_path(lake_root, "mocap_pose", flight.aircraft_id, flight_log_id, part=f"mocap-{mocap_log_id}")
    lake.write_table(path, pa.Table.from_pandas(frame.reset_index(drop=True), preserve_index=False))
    pairing = {
        "source": source,
        "offset_s": alignment.offset,
        "drift": alignment.drift,
        "quality": alignment.quality,
        "checks": checks,
    }
    pairings = {**flight.details.get("pairings", {}), mocap_log_id: pairing}
    groups = {"mocap_pose": f"paired:{mocap_log_id}", **flight.groups}
    write_log_meta(lake_root, replace(flight, groups=groups, details={**flight.details, "pairings": pairings}))
    return Pairing(flight_log_id, mocap_log_id, source, alignment, checks)


def _check_axes(t_mocap: np.ndarray, q: np.ndarray, t_gyro: np.ndarray, gyro: np.ndarray) -> dict[str, float]:
    mid, w_mocap = body_rates(t_mocap, q)
    inside = (mid >= t_gyro[0]) & (mid <= t_gyro[-1])
    if inside.sum() < 20:
        raise IngestError("the aligned mocap stream and the flight log overlap by fewer than 20 samples")
    # the gyro at each mocap interval's midpoint, where body_rates puts the interval's mean rate
    w_gyro = np.column_stack([np.interp(mid[inside], t_gyro, gyro[:, k]) for k in range(3)])
    w_mocap = w_mocap[inside]
    spread = w_gyro.std(axis=0)
    found = {}
    for k in np.flatnonzero(spread > 0.2 * spread.max()):
        corr = [_correlation(w_gyro[:, k], w_mocap[:, j]) for j in range(3)]
        best = int(np.argmax(np.abs(corr)))
        found[_AXES[k]] = corr[k]
        if best != k or corr[k] < 0.5:
            sign = "−" if corr[best] < 0 else ""
            raise IngestError(
                f"the mocap body axes do not match the gyro: gyro {_AXES[k]} moves with mocap {sign}{_AXES[best]} "
                f"(correlation {corr[best]:.2f}): check --up (y or z) and that the rigid body faces +X when defined"
            )
    return found


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation; 0 when either signal is constant (an axis that did not move)."""
    a, b = a - a.mean(), b - b.mean()
    den = float(np.sqrt(np.dot(a, a) * np.dot(b, b)))
    return float(np.dot(a, b)) / den if den > 0 else 0.0


def _check_units(lake_root, flight_log_id: str, t: np.ndarray, xyz: np.ndarray) -> float | None:
    try:
        est = lake.read_channel(lake_root, "local_position", flight_log_id).sort_values("t")
    except FileNotFoundError:
        return None
    if est.empty or not {"vx", "vy", "vz"} <= set(est):
        return None
    mid = 0.5 * (t[1:] + t[:-1])
    v_mocap = np.linalg.norm(np.diff(xyz, axis=0) / np.diff(t)[:, None], axis=1)
    inside = (mid >= est["t"].iloc[0]) & (mid <= est["t"].iloc[-1])
    v_log = np.linalg.norm(
        np.column_stack([np.interp(mid[inside], est["t"], est[c]) for c in ("vx", "vy", "vz")]), axis=1
    )
    if inside.sum() < 20 or v_log.std() < 0.05:
        return None  # the aircraft barely moved: nothing to compare
    ratio = float(np.percentile(v_mocap[inside], 90) / max(np.percentile(v_log, 90), 1e-9))
    if not 0.3 < ratio < 3.0:
        hint = "--units mm" if ratio > 30 else "--units m" if ratio < 1 / 30 else "--units and the body"
        raise IngestError(
            f"the mocap speed is {ratio:.3g}× the flight log's estimated speed: the position units look wrong; "
            f"check {hint}"
        )
    return ratio


def aligned_poses(lake_root: str | os.PathLike, flight_log_id: str, source: str | None = None) -> pd.DataFrame:
    """The mocap poses paired with a flight log (one source), on the flight log's clock."""
    try:
        poses = lake.read_channel(lake_root, "mocap_pose", flight_log_id)
    except FileNotFoundError:
        poses = pd.DataFrame({"source": pd.Series(dtype=str)})
    paired = poses[poses["source"].astype(str).str.startswith("mocap:")]
    sources = sorted(paired["source"].unique())
    if not sources:
        raise IngestError(
            f"log {flight_log_id} has no paired mocap stream: ingest one with --pair-with {flight_log_id}"
        )
    if source is None:
        if len(sources) > 1:
            raise IngestError(
                f"log {flight_log_id} has several paired mocap streams ({', '.join(sources)}): choose one"
            )
        source = sources[0]
    match = [s for s in sources if s == source or s.endswith(f":{source}") or f":{source}:" in s]
    if not match:
        raise IngestError(f"log {flight_log_id} has no paired mocap stream {source!r}; it has {', '.join(sources)}")
    return paired[paired["source"] == match[0]].sort_values("t").reset_index(drop=True)
