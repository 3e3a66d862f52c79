"""MCAP bags: real ROS 2 files, the ENU/FLU → NED/FRD conversion, truncated bags, bags without poses."""

import numpy as np
import pytest
from conftest import SHARED_DATA, shared_data

from ingest import IngestError
from ingest import lake as lake_mod
from ingest.frames import euler_from_quaternion
from ingest.pipeline import ingest_mcap
from ingest.rosbag import enu_flu_to_ned_frd, read_mcap_poses

DATA = SHARED_DATA / "mcap"


@pytest.fixture
def needs_data_fixture():
    return shared_data("mcap")


needs_data = pytest.mark.usefixtures("needs_data_fixture")


def _rot(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.mark.parametrize("seed", range(5))
def test_quaternion_conversion_is_the_frame_change(seed):
    """R_NED←FRD = T·R_ENU←FLU·F with T: ENU→NED (swap x, y, negate z) and F: FRD→FLU (negate y, z)."""
    q = np.random.default_rng(seed).standard_normal(4)
    q /= np.linalg.norm(q)
    T = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    F = np.diag([1.0, -1, -1])
    _, q_ned = enu_flu_to_ned_frd(np.zeros((1, 3)), q[None, :])
    np.testing.assert_allclose(_rot(q_ned[0]), T @ _rot(q) @ F, atol=1e-12)


def test_known_rotations():
    # FLU nose pointing north in ENU is a +90° yaw about ENU's z: in NED that is yaw 0
    half = np.pi / 4
    _, q = enu_flu_to_ned_frd(np.zeros((1, 3)), np.array([[np.cos(half), 0, 0, np.sin(half)]]))
    np.testing.assert_allclose(euler_from_quaternion(q)[0], [0.0, 0.0, 0.0], atol=1e-12)
    p, _ = enu_flu_to_ned_frd(np.array([[1.0, 2.0, 3.0]]), np.array([[1.0, 0, 0, 0]]))
    assert p.tolist() == [[2.0, 1.0, -3.0]]


@needs_data
def test_nav2_bag_odometry_and_tf(tmp_path):
    poses = read_mcap_poses(DATA / "evo_nav2_turtlebot.mcap", frame_pair=("odom", "base_link"))
    assert set(poses.sources) == {"/odom", "/tf:odom->base_link", "/amcl_pose"}
    assert len(poses.sources["/odom"]) == 2639 and len(poses.sources["/tf:odom->base_link"]) == 2639
    res = ingest_mcap(DATA / "evo_nav2_turtlebot.mcap", tmp_path, aircraft_id="turtlebot")
    frame = lake_mod.read_channel(tmp_path, "mocap_pose", res.log_id)
    odom = frame[frame["source"] == "/odom"]
    # header stamps run on sim time (~928 s) while log times are Unix epoch: kept apart, not mixed
    assert odom["timestamp_sample_us"].iloc[0] < 1e10 < odom["timestamp_us"].iloc[0]
    np.testing.assert_allclose(np.linalg.norm(odom[["qw", "qx", "qy", "qz"]].to_numpy(), axis=1), 1.0)
    assert (odom["z"].abs() < 1e-9).all()  # a ground robot: flat in any frame
    assert ingest_mcap(DATA / "evo_nav2_turtlebot.mcap", tmp_path, aircraft_id="turtlebot").already_ingested


def _mocap_bag(path, n=1200, chunk_size=4096):
    """A 120 Hz PoseStamped stream in many small chunks (a mocap node's bag)."""
    from simulate.mcap_writer import write_pose_bag

    ns = 1_000_000_000 + np.arange(n) * 8_333_333
    position = np.column_stack([0.001 * np.arange(n), np.zeros(n), np.ones(n)])
    write_pose_bag(path, ns, position, np.tile([1.0, 0, 0, 0], (n, 1)), topic="/vrpn/drone/pose", chunk_size=chunk_size)


def test_a_truncated_bag_keeps_its_complete_chunks(tmp_path):
    bag = tmp_path / "mocap.mcap"
    _mocap_bag(bag)
    full = read_mcap_poses(bag).sources["/vrpn/drone/pose"]
    assert len(full) == 1200
    np.testing.assert_allclose(full[["x", "y", "z"]].to_numpy()[10], [0.0, 0.010, -1.0])  # ENU → NED
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[: int(bag.stat().st_size * 0.6)])
    part = read_mcap_poses(cut)
    assert part.quality["truncated"] is True and part.warnings
    kept = part.sources["/vrpn/drone/pose"]
    assert 400 < len(kept) < 1200
    np.testing.assert_array_equal(kept[["x", "y", "z"]].to_numpy(), full[["x", "y", "z"]].to_numpy()[: len(kept)])


@needs_data
def test_a_real_bag_without_its_summary_is_read_linearly(tmp_path):
    src = (DATA / "evo_nav2_turtlebot.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src[: int(len(src) * 0.9)])  # the one chunk is whole, the index is gone
    part = read_mcap_poses(cut)
    assert part.quality["truncated"] is True and len(part.sources["/odom"]) == 2639


@needs_data
def test_bags_without_poses_are_refused_with_their_channels(tmp_path):
    with pytest.raises(IngestError, match=r"no pose stream.*_service_event"):
        ingest_mcap(DATA / "rosbag2_topics_and_service_events.mcap", tmp_path, aircraft_id="x")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(IngestError, match="empty"):
        read_mcap_poses(empty)


def test_a_bag_cut_before_its_first_chunk_says_it_is_truncated(tmp_path):
    bag = tmp_path / "mocap.mcap"
    _mocap_bag(bag)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:400])
    with pytest.raises(IngestError, match=r"truncated or damaged and no complete chunk .* re-copy the bag"):
        ingest_mcap(cut, tmp_path / "lake", aircraft_id="x")


@needs_data
def test_a_length_field_claiming_gigabytes_is_a_damaged_record(tmp_path):
    """Fuzzing found it: one flipped bit (byte 95 of the talker bag) made a record claim gigabytes, and the
    reader tried to allocate them (MemoryError). Now a read far past the end is a damaged record."""
    data = bytearray((DATA / "rosbag2_talker.mcap").read_bytes())
    data[95] ^= 1
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    try:
        ingest_mcap(bad, tmp_path / "lake", aircraft_id="x")
    except IngestError as exc:
        assert "flipped.mcap" in str(exc)
