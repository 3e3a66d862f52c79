"""Vicon Nexus trajectory CSV: marker constellations → poses, occlusions, units, and errors with their line."""

import numpy as np
import pytest

from ingest import IngestError
from ingest import lake as lake_mod
from ingest.frames import euler_from_quaternion
from ingest.pipeline import ingest_mocap_csv
from ingest.vicon import read_vicon_csv

MARKERS = np.array([[0.10, 0.0, 0.0], [-0.05, 0.08, 0.0], [-0.05, -0.08, 0.01], [0.0, 0.0, 0.05]])  # body, m


def _nexus(path, angles, rate=100.0, occlude=(), unit="mm", extra_rows=()):
    """A Z-up Nexus export of one subject pitching by ``angles`` [rad] about the lab's y axis."""
    lines = ["Trajectories", f"{rate:g}", ",," + ",,,".join(f"drone:m{i}" for i in range(len(MARKERS))) + ",,"]
    lines.append("Frame,Sub Frame," + ",".join(["X,Y,Z"] * len(MARKERS)))
    lines.append(",," + ",".join([unit] * 3 * len(MARKERS)))
    scale = 1000.0 if unit == "mm" else 1.0
    for k, a in enumerate(angles):
        # lab Z-up (x fwd, y left, z up); nose up by a: rotation about lab −y... positive NED pitch
        c, s = np.cos(a), np.sin(a)
        R = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
        pts = (MARKERS @ R.T + [1.0, 2.0, 0.5 + 0.01 * k]) * scale
        cells = [f"{v:.6f}" for v in pts.ravel()]
        for m in occlude if k % 10 == 3 else ():
            cells[3 * m : 3 * m + 3] = ["", "", ""]
        lines.append(f"{k + 1},0," + ",".join(cells))
    lines += list(extra_rows)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_poses_from_markers(tmp_path):
    angles = 0.3 * np.sin(np.linspace(0, 3, 50))
    trial = read_vicon_csv(_nexus(tmp_path / "t.csv", angles, occlude=(1,)))
    pose = trial.bodies["drone"]
    assert trial.rate == 100.0 and trial.occluded == {"drone": 0} and len(pose) == 50
    euler = euler_from_quaternion(pose[["qw", "qx", "qy", "qz"]].to_numpy())
    # the body frame is the lab frame at the first frame (angle angles[0] = 0), so pitch is recovered
    np.testing.assert_allclose(euler[:, 1], angles, atol=1e-7)  # the file keeps 1e-6 mm
    np.testing.assert_allclose(euler[:, [0, 2]], 0.0, atol=1e-7)
    # centroid in NED: lab (x, y, z) → (x, −y, −z), millimetres → metres
    centroid = MARKERS.mean(axis=0)
    np.testing.assert_allclose(pose["x"].iloc[0], 1.0 + centroid[0], atol=1e-9)
    np.testing.assert_allclose(pose["y"].iloc[0], -(2.0 + centroid[1]), atol=1e-9)
    # the constellation turns about its own origin, so the centroid swings with the pitch
    lab_z = [0.5 + 0.01 * k + (np.sin(a) * centroid[0] + np.cos(a) * centroid[2]) for k, a in enumerate(angles)]
    np.testing.assert_allclose(pose["z"], -np.array(lab_z), atol=1e-9)
    np.testing.assert_allclose(pose["time_s"].diff().iloc[1:], 0.01)


def test_frames_with_fewer_than_three_markers_are_dropped(tmp_path):
    trial = read_vicon_csv(_nexus(tmp_path / "t.csv", np.zeros(30), occlude=(0, 1)))
    assert trial.occluded == {"drone": 3} and len(trial.bodies["drone"]) == 27


def test_ingest_and_units_override(tmp_path):
    src = _nexus(tmp_path / "t.csv", np.zeros(10), unit="m")
    res = ingest_mocap_csv(src, tmp_path / "lake", aircraft_id="quad-1", units="mm")
    frame = lake_mod.read_channel(tmp_path / "lake", "mocap_pose", res.log_id)
    assert frame["source"].iloc[0] == "t.csv:drone"
    np.testing.assert_allclose(frame["x"].iloc[0], (1.0 + MARKERS.mean(axis=0)[0]) / 1000)
    assert lake_mod.read_meta(tmp_path / "lake", res.log_id)["format"] == "vicon-csv"


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        (["Trajectories", "abc"], r"line 2: expected the frame rate"),
        (
            ["Trajectories", "100", ",,drone:a,,,", "Frame,Sub Frame,X,Y,Z", ",,mm,mm,mm", "1,0,1,2,x"],
            r"line 6, column 5: 'x' is not a number",
        ),
        (
            ["Trajectories", "100", ",,drone:a,,,", "Frame,Sub Frame,X,Y,Z", ",,mm,mm,mm", "1,0,1,2,3"],
            r"subject 'drone' has 1 markers; a pose needs at least 3",
        ),
        (
            ["Trajectories", "100", ",,drone:a,,,", "Frame,X,Y,Z", ",,mm,mm,mm", "1,0,1,2,3"],
            r"line 4: expected 'Frame,Sub Frame",
        ),
    ],
)
def test_bad_files_name_the_line(tmp_path, rows, match):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(IngestError, match=match):
        read_vicon_csv(path)
