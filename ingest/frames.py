"""Frame conventions of the lake: quaternions (w, x, y, z) body FRD → world NED, and ZYX Euler angles."""

from __future__ import annotations

import numpy as np

__all__ = ["UP_AXES", "euler_from_quaternion", "normalise_quaternion", "quaternion_from_matrix"]

# A mocap lab's world and body axes map onto NED/FRD by the proper rotation T (det +1), so vectors
# map as T·v and quaternions as (w, T·v). Y-up (Motive's default): x forward, y up, z right;
# Z-up (Vicon's default, Motive optional): x forward, y left, z up.
UP_AXES = {"y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]), "z": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])}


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


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w ≥ 0, of rotation matrices (..., 3, 3) (Shepperd's method).

    Examples
    --------
    >>> import numpy as np
    >>> from ingest.frames import quaternion_from_matrix
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> q = quaternion_from_matrix(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]))  # 0.3 rad pitch
    >>> np.round(q, 6).tolist() == np.round([np.cos(0.15), 0, np.sin(0.15), 0], 6).tolist()
    True
    """
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    trace = np.trace(m, axis1=1, axis2=2)
    # the largest of 4w², 4x², 4y², 4z² keeps the division well conditioned
    cand = np.stack([trace, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(m), 4))
    for case in range(4):
        r = m[k == case]
        if case == 0:
            s = 2.0 * np.sqrt(1.0 + np.trace(r, axis1=1, axis2=2))
            v = [0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s]
        else:
            i, j, m3 = case - 1, case % 3, (case + 1) % 3
            s = 2.0 * np.sqrt(1.0 + r[:, i, i] - r[:, j, j] - r[:, m3, m3])
            v = [None] * 4
            v[0] = (r[:, m3, j] - r[:, j, m3]) / s
            v[1 + i] = 0.25 * s
            v[1 + j] = (r[:, j, i] + r[:, i, j]) / s
            v[1 + m3] = (r[:, m3, i] + r[:, i, m3]) / s
        q[k == case] = np.stack(v, axis=1)
    return normalise_quaternion(q).reshape((*R.shape[:-2], 4))
