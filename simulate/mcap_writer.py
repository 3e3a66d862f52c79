"""A ROS 2 MCAP writer for motion-capture pose streams (``geometry_msgs/PoseStamped``), via mcap-ros2-support."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["POSE_STAMPED", "write_pose_bag"]

# The message definition as ROS 2 bags store it (ros2 msg show geometry_msgs/msg/PoseStamped, expanded).
POSE_STAMPED = """std_msgs/Header header
geometry_msgs/Pose pose
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""


def write_pose_bag(
    path: str | os.PathLike,
    stamps_ns: np.ndarray,
    position: np.ndarray,
    quaternion: np.ndarray,
    *,
    topic: str = "/vrpn_mocap/drone/pose",
    frame_id: str = "world",
    log_times_ns: np.ndarray | None = None,
    chunk_size: int = 64 * 1024,
) -> Path:
    """Write a PoseStamped stream to an MCAP bag and return its path.

    Parameters
    ----------
    stamps_ns : (n,) int array
        Header stamps [ns] on the mocap system's clock.
    position : (n, 3) array
        Positions [m] in the bag's world frame (ENU for a ROS mocap node).
    quaternion : (n, 4) array
        Orientations (w, x, y, z), body FLU → world ENU; written in ROS order (x, y, z, w).
    log_times_ns : (n,) int array, optional
        When the recorder received each message; default the header stamps.
    chunk_size : int
        MCAP chunk size in bytes (small chunks make truncation tests meaningful).

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> from simulate.mcap_writer import write_pose_bag
    >>> with tempfile.TemporaryDirectory() as d:
    ...     level = np.array([[1.0, 0, 0, 0]] * 2)
    ...     p = write_pose_bag(f"{d}/m.mcap", np.array([0, 8_333_333]), np.zeros((2, 3)), level)
    ...     p.stat().st_size > 0
    True
    """
    from mcap_ros2.writer import Writer

    stamps = np.asarray(stamps_ns, dtype=np.int64)
    logged = stamps if log_times_ns is None else np.asarray(log_times_ns, dtype=np.int64)
    pos = np.asarray(position, float)
    q = np.asarray(quaternion, float)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "wb") as f:
        writer = Writer(f, chunk_size=chunk_size)
        schema = writer.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED)
        for k in range(len(stamps)):
            ns = int(stamps[k])
            writer.write_message(
                topic,
                schema,
                {
                    "header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame_id},
                    "pose": {
                        "position": {"x": pos[k, 0], "y": pos[k, 1], "z": pos[k, 2]},
                        "orientation": {"x": q[k, 1], "y": q[k, 2], "z": q[k, 3], "w": q[k, 0]},
                    },
                },
                log_time=int(logged[k]),
                publish_time=int(logged[k]),
            )
        writer.finish()
    return p
