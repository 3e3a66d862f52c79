"""Frame conventions of the lake: quaternions (w, x, y, z) body FRD → world NED, and ZYX Euler angles."""

from __future__ import annotations

import numpy as np

__all__ = ["euler_from_quaternion", "normalise_quaternion"]


def normalise_quaternion(q: np.ndarray) -> np.ndarray:
    """Unit quaternions, rows (w, x, y, z), with w ≥ 0 (the shorter of the two equal rotations)."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):  # an all-zero quaternion (no setpoint yet) becomes NaN
        q = np.where(norm > 0, q / norm, np.nan)
    return np.where(q[..., :1] < 0, -q, q)


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [rad], ZYX convention (PX4's), from rows (w, x, y, z).

    Examples
    --------
    >>> import numpy as np
    >>> from ingest.frames import euler_from_quaternion
    >>> half = np.radians(10.0) / 2
    >>> np.degrees(euler_from_quaternion(np.array([[np.cos(half), 0.0, np.sin(half), 0.0]]))).round(6).tolist()
    [[0.0, 10.0, 0.0]]
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)
