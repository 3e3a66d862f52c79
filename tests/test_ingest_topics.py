"""The topic map on the field layouts of each PX4 generation, including mocap/vision odometry."""

import numpy as np
import pytest

from ingest.topics import RULES, map_topic


def _rules(group, topic):
    return [r for r in RULES if r.group == group and r.topic == topic]


def _first(group, topic, fields):
    for rule in _rules(group, topic):
        out = map_topic(rule, fields)
        if out is not None:
            return rule, out
    return None, None


Q = {f"q[{i}]": np.array([v]) for i, v in enumerate((np.cos(0.1), 0.0, np.sin(0.1), 0.0))}  # 0.2 rad nose up


@pytest.mark.parametrize(
    ("topic", "fields", "layout"),
    [
        (
            "vehicle_mocap_odometry",
            {"position[0]": [1.0], "position[1]": [2.0], "position[2]": [-3.0], "pose_frame": [1.0], **Q},
            "v1.14+",
        ),
        ("vehicle_visual_odometry", {"position[0]": [1.0], "position[1]": [2.0], "position[2]": [-3.0], **Q}, "v1.14+"),
        ("vehicle_mocap_odometry", {"x": [1.0], "y": [2.0], "z": [-3.0], **Q}, "v1.10"),
        ("att_pos_mocap", {"x": [1.0], "y": [2.0], "z": [-3.0], **Q}, "v1.8"),
    ],
)
def test_odometry_layouts(topic, fields, layout):
    rule, out = _first("mocap_pose", topic, {k: np.asarray(v) for k, v in fields.items()})
    assert rule is not None and layout in rule.generations
    assert [out["x"][0], out["y"][0], out["z"][0]] == [1.0, 2.0, -3.0]
    assert out["pitch"][0] == pytest.approx(0.2, abs=1e-12) and out["source"][0] == topic
    assert out["time_offset_s"][0] == 0.0


def test_missing_fields_do_not_match():
    assert _first("mocap_pose", "vehicle_mocap_odometry", {"x": np.array([1.0])}) == (None, None)


def test_thrust_from_actuator_controls_is_negated():
    rule = next(r for r in RULES if r.group == "thrust_setpoint" and r.topic == "actuator_controls_0")
    assert map_topic(rule, {"control[3]": np.array([0.6])})["thrust_z"][0] == -0.6


def test_zero_quaternion_setpoints_become_nan():
    rule = next(r for r in RULES if r.group == "attitude_setpoint")
    fields = {f"q_d[{i}]": np.zeros(2) for i in range(4)}
    out = map_topic(rule, fields)
    assert np.isnan(out["qw_sp"]).all() and np.isnan(out["pitch_sp"]).all()


def test_older_setpoint_layout_falls_back_to_acc_x():
    rule = next(r for r in RULES if r.topic == "vehicle_local_position_setpoint")
    base = {"x": np.array([1.0]), "y": np.array([2.0]), "z": np.array([3.0])}
    assert map_topic(rule, {**base, "acc_x": np.array([0.5])})["ax_sp"][0] == 0.5
    both = map_topic(rule, {**base, "acc_x": np.array([0.5]), "acceleration[0]": np.array([0.7])})
    assert both["ax_sp"][0] == 0.7  # the named layout first
