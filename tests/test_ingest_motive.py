"""Motive CSV: header rows, units, Y-up → NED/FRD, occlusions, and errors naming the line."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ingest import IngestError
from ingest.frames import euler_from_quaternion
from ingest.motive import read_motive_csv

SETTINGS = (
    "Format Version,1.23,Take Name,Take 1,Capture Frame Rate,120.000000,Export Frame Rate,120.000000,"
    "Rotation Type,Quaternion,Length Units,{units},Coordinate Space,Global"
)


def _write(path, rows, units="Millimeters", rotation="Quaternion"):
    lines = [
        SETTINGS.format(units=units).replace("Quaternion", rotation),
        "",
        ",,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Marker",
        ",,drone,drone,drone,drone,drone,drone,drone,drone:Marker1",
        ",,1,1,1,1,1,1,1,2",
        ",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Position",
        "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,X",
    ]
    lines += [",".join(str(c) for c in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_y_up_millimetres_to_ned_metres(tmp_path):
    # Motive Y-up: x forward (north), y up, z right (east). A body 1 m up, 2 m east, 3 m north,
    # pitched 10° nose up about Motive's z (right) axis.
    q = Rotation.from_euler("z", 10, degrees=True).as_quat()  # x, y, z, w
    rows = [[0, 0.0, *q, 3000.0, 1000.0, 2000.0, 0.0], [1, 1 / 120, *q, 3000.0, 1000.0, 2000.0, 0.0]]
    take = read_motive_csv(_write(tmp_path / "take.csv", rows))
    body = take.bodies["drone"]
    np.testing.assert_allclose(body[["x", "y", "z"]].to_numpy()[0], [3.0, 2.0, -1.0])  # north, east, down
    roll, pitch, yaw = euler_from_quaternion(body[["qw", "qx", "qy", "qz"]].to_numpy())[0]
    assert pitch == pytest.approx(np.radians(10.0)) and abs(roll) < 1e-12 and abs(yaw) < 1e-12
    assert take.settings["Capture Frame Rate"] == "120.000000"


def test_occlusions_are_dropped_and_counted(tmp_path):
    rows = [
        [0, 0.0, 0, 0, 0, 1, 0, 0, 0, 0],
        [1, 0.008, "", "", "", "", "", "", "", 0],
        [2, 0.017, 0, 0, 0, 1, 0, 0, 0, 0],
    ]
    take = read_motive_csv(_write(tmp_path / "take.csv", rows, units="Meters"))
    assert len(take.bodies["drone"]) == 2 and take.occluded["drone"] == 1


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(IngestError, match="Rotation Type is 'XYZ'"):
        read_motive_csv(_write(tmp_path / "a.csv", [], rotation="XYZ"))
    with pytest.raises(IngestError, match="line 8, column 3: 'abc' is not a number"):
        read_motive_csv(_write(tmp_path / "b.csv", [[0, 0.0, "abc", 0, 0, 1, 0, 0, 0, 0]]))
    bad = tmp_path / "c.csv"
    bad.write_text("time,x,y,z\n0,1,2,3\n")
    with pytest.raises(IngestError, match="line 1 is not a Motive settings row"):
        read_motive_csv(bad)
    with pytest.raises(IngestError, match="length units 'furlongs'"):
        read_motive_csv(_write(tmp_path / "d.csv", [], units="Furlongs"))


def test_ingest_into_the_lake(tmp_path):
    from ingest import lake
    from ingest.pipeline import ingest_mocap_csv

    rows = [[k, k / 120, 0, 0, 0, 1, 1000.0 * k, 0, 0, 0] for k in range(5)]
    src = _write(tmp_path / "take.csv", rows)
    res = ingest_mocap_csv(src, tmp_path / "lake", aircraft_id="quad-1")
    frame = lake.read_channel(tmp_path / "lake", "mocap_pose", res.log_id)
    assert frame["source"].unique().tolist() == ["take.csv:drone"]
    np.testing.assert_allclose(frame["x"], [0.0, 1.0, 2.0, 3.0, 4.0])
    assert ingest_mocap_csv(src, tmp_path / "lake", aircraft_id="quad-1").already_ingested
