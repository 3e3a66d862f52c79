"""Motion-capture poses from ROS 2 MCAP bags (mcap + mcap-ros2-support), in the lake's NED/FRD frames."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from .frames import normalise_quaternion
from .ulog import IngestError

__all__ = ["McapPoses", "enu_flu_to_ned_frd", "read_mcap_poses"]

POSE_SCHEMAS = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "mocap4r2_msgs/msg/RigidBodies",
    "px4_msgs/msg/VehicleOdometry",
)


@dataclass
class McapPoses:
    """Pose streams found in a bag, one DataFrame per source, plus what was skipped or lost."""

    path: Path
    sources: dict[str, pd.DataFrame] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    quality: dict[str, object] = field(default_factory=dict)


def enu_flu_to_ned_frd(position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ROS ENU world / FLU body to NED / FRD: (x, y, z) → (y, x, −z); (w, x, y, z) → (w+z, x+y, x−y, w−z)/√2.

    Examples
    --------
    >>> import numpy as np
    >>> from ingest.rosbag import enu_flu_to_ned_frd
    >>> p, q = enu_flu_to_ned_frd(np.array([[1.0, 2.0, 3.0]]), np.array([[1.0, 0.0, 0.0, 0.0]]))
    >>> p.tolist(), np.round(q, 6).tolist()       # facing east: yaw +90° in NED
    ([[2.0, 1.0, -3.0]], [[0.707107, 0.0, 0.0, 0.707107]])
    """
    p = np.asarray(position, dtype=float)
    w, x, y, z = (np.asarray(quaternion, dtype=float)[:, i] for i in range(4))
    q = np.column_stack([w + z, x + y, x - y, w - z]) / np.sqrt(2.0)
    return np.column_stack([p[:, 1], p[:, 0], -p[:, 2]]), normalise_quaternion(q)


def read_mcap_poses(path: str | os.PathLike, frame_pair: tuple[str, str] | None = None) -> McapPoses:
    """Every pose stream of a bag: PoseStamped, PoseWithCovarianceStamped, Odometry, /tf (by frame pair,
    or every pair), mocap4r2 RigidBodies (one source per body) and px4_msgs VehicleOdometry.

    CRCs are validated. A bag whose index is gone or cut short is read linearly up to the first
    damaged record, keeping every complete chunk; ``quality`` records it. Channels whose schema
    cannot be decoded (service events) are skipped with a warning.
    """
    p = Path(path)
    if not p.is_file() or p.stat().st_size == 0:
        raise IngestError(f"{p}: no such file, or it is empty")
    out = McapPoses(p, quality={"truncated": False, "messages": 0, "skipped_channels": []})
    factory = DecoderFactory()
    decoders: dict[int, object] = {}
    rows: dict[str, list[tuple]] = {}

    def handle(schema, channel, message) -> None:
        if schema is None or schema.name not in POSE_SCHEMAS:
            ignored = out.quality.setdefault("ignored_channels", [])
            if channel.topic not in ignored:
                ignored.append(channel.topic)
            return
        if channel.id not in decoders:
            try:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            except Exception as exc:  # the ROS 2 parser raises its own types on unreadable schemas
                decoders[channel.id] = None
                out.warnings.append(f"{channel.topic}: schema {schema.name} cannot be decoded ({exc}); skipped")
                out.quality["skipped_channels"].append(channel.topic)
        decode = decoders[channel.id]
        if decode is None:
            return
        msg = decode(message.data)
        out.quality["messages"] += 1
        for source, stamp, pos, quat, frame in _poses(schema.name, channel.topic, msg, frame_pair):
            rows.setdefault(source, []).append((message.log_time, stamp, *pos, *quat, frame))

    try:
        with open(p, "rb") as raw:
            reader = make_reader(_Bounded(raw), validate_crcs=True)
            if reader.get_summary() is None:
                raise McapError("no summary")
            for schema, channel, message in reader.iter_messages():
                handle(schema, channel, message)
    except Exception as exc:  # the mcap, zstd and lz4 readers raise their own types on damage
        out.warnings.append(
            f"indexed read failed ({type(exc).__name__}: {exc}): read linearly up to the first damaged record"
        )
        out.quality["truncated"] = True
        decoders.clear()
        rows.clear()
        out.quality["messages"] = 0
        _linear(p, handle, out)
    for source, items in rows.items():
        frame = pd.DataFrame(items, columns=["log_time_ns", "stamp_ns", "x", "y", "z", "qw", "qx", "qy", "qz", "frame"])
        enu = frame["frame"] == "enu"
        if enu.any():
            pos, quat = enu_flu_to_ned_frd(
                frame.loc[enu, ["x", "y", "z"]].to_numpy(), frame.loc[enu, ["qw", "qx", "qy", "qz"]].to_numpy()
            )
            frame.loc[enu, ["x", "y", "z"]] = pos
            frame.loc[enu, ["qw", "qx", "qy", "qz"]] = quat
        out.sources[source] = frame.drop(columns="frame").sort_values("log_time_ns").reset_index(drop=True)
    return out


_LOOKAHEAD = 1 << 20


class _Bounded:
    """A bag file whose reads may not ask for more than it holds: a damaged length field (one flipped bit
    makes a record claim gigabytes) is a damaged record, not a gigabyte allocation (found by fuzzing)."""

    def __init__(self, f) -> None:
        self._f = f
        self._size = os.fstat(f.fileno()).st_size

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        left = self._size - self._f.tell()
        # a short read near the end is a reader's look-ahead; a read far past the end is a damaged length
        if n is not None and n > left and n > _LOOKAHEAD:
            raise McapError(f"a record claims {n} bytes where the file has {max(left, 0)} left: the bag is damaged")
        return self._f.read(n)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()


def _linear(path: Path, handle, out: McapPoses) -> None:
    from mcap.records import Channel, Message, Schema

    schemas, channels = {}, {}
    with open(path, "rb") as raw:
        try:
            for record in StreamReader(_Bounded(raw), skip_magic=False, emit_chunks=False, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    channel = channels[record.channel_id]
                    handle(schemas.get(channel.schema_id), channel, record)
        except Exception as exc:  # a cut record: stop here, keep what came before
            out.warnings.append(f"stopped at a damaged record ({type(exc).__name__}: {exc})")


def _poses(schema: str, topic: str, msg, frame_pair):
    """(source, stamp ns, position, quaternion (w, x, y, z), frame) for each pose in one message."""

    def stamp(header) -> int:
        return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)

    def pq(pose) -> tuple[tuple, tuple]:
        o = pose.orientation
        return (pose.position.x, pose.position.y, pose.position.z), (o.w, o.x, o.y, o.z)

    if schema == "geometry_msgs/msg/PoseStamped":
        yield (topic, stamp(msg.header), *pq(msg.pose), "enu")
    elif schema in ("geometry_msgs/msg/PoseWithCovarianceStamped", "nav_msgs/msg/Odometry"):
        yield (topic, stamp(msg.header), *pq(msg.pose.pose), "enu")
    elif schema == "tf2_msgs/msg/TFMessage":
        for tf in msg.transforms:
            pair = (tf.header.frame_id, tf.child_frame_id)
            if frame_pair is not None and pair != tuple(frame_pair):
                continue
            t, r = tf.transform.translation, tf.transform.rotation
            yield (f"{topic}:{pair[0]}->{pair[1]}", stamp(tf.header), (t.x, t.y, t.z), (r.w, r.x, r.y, r.z), "enu")
    elif schema == "mocap4r2_msgs/msg/RigidBodies":
        for body in msg.rigidbodies:
            yield (f"{topic}:{body.rigid_body_name}", stamp(msg.header), *pq(body.pose), "enu")
    elif schema == "px4_msgs/msg/VehicleOdometry":
        # PX4's own odometry is already NED/FRD (pose_frame 1); its timestamp is in microseconds
        yield (topic, int(msg.timestamp) * 1000, tuple(msg.position), tuple(msg.q), "ned")
