"""A log's meta.json as LogMeta: what ingest writes reads back typed, older lakes' files included."""

import json
from datetime import UTC, datetime

from ingest import lake
from ingest.meta import Configuration, LogMeta, read_log_meta, write_log_meta


def test_a_flight_logs_meta_round_trips_through_its_json_and_keeps_the_formats_own_facts(tmp_path):
    meta = LogMeta(
        log_id="0123456789abcdef",
        sha256="ab" * 32,
        aircraft_id="px4-0001",
        format="ulog",
        source_path="/logs/a.ulg",
        start_timestamp_us=1_000_000,
        start_utc=datetime(2026, 5, 1, 12, 30, tzinfo=UTC),
        start_utc_source="gps",
        px4_version="v1.15.4",
        configuration=Configuration("f" * 16, {"frame": "x500"}),
        groups={"angular_velocity": "vehicle_angular_velocity"},
        parameters={"MC_PITCHRATE_P": 0.15},
        changed_parameters=[[3_000_000, "MC_PITCHRATE_P", 0.2]],
        details={"info": {"sys_name": "PX4"}, "raw_topics": ["vehicle_angular_velocity_0"]},
    )
    write_log_meta(tmp_path, meta)
    document = json.loads(lake.meta_path(tmp_path, meta.log_id).read_text())
    # flat: the format's facts beside the typed keys, dates as ISO text, the configuration an object
    assert document["info"] == {"sys_name": "PX4"} and document["start_utc"] == "2026-05-01T12:30:00+00:00"
    assert document["configuration"] == {"fingerprint": "f" * 16, "attributes": {"frame": "x500"}}
    assert "details" not in document
    assert read_log_meta(tmp_path, meta.log_id) == meta
    assert read_log_meta(tmp_path, "fedcba9876543210") is None


def test_a_mocap_takes_meta_has_no_start_time_nor_configuration_and_reads_with_defaults(tmp_path):
    older = {  # a lake written before LogMeta: the keys it had, no more
        "sha256": "cd" * 32,
        "log_id": "cdcdcdcdcdcdcdcd",
        "aircraft_id": "rig",
        "source_path": "take.csv",
        "format": "motive-csv",
        "start_timestamp_us": 0,
        "quality": {"occluded_frames": 3},
        "settings": {"Format Version": "1.23"},
        "reader_options": {"units": "mm"},
        "groups": {"mocap_pose": "csv"},
    }
    lake.write_json_atomic(lake.meta_path(tmp_path, older["log_id"]), older)
    meta = read_log_meta(tmp_path, older["log_id"])
    assert meta.start_utc is None and meta.configuration is None and meta.parameters == {}
    assert meta.details == {"settings": {"Format Version": "1.23"}, "reader_options": {"units": "mm"}}
    assert meta.document() == {**older, "warnings": [], "parameters": {}, "changed_parameters": [], "dropouts": []}
