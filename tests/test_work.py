"""The composition's plain helpers: what `ddtune tune` was given, results into runs and failures, mocap beside."""

from flows import work


def test_split_refs_sorts_files_log_ids_and_what_is_neither(tmp_path):
    from ingest import lake

    lake.write_json_atomic(lake.meta_path(tmp_path / "lake", "3f9c0a1b2c3d4e5f"), {"log_id": "3f9c0a1b2c3d4e5f"})
    (tmp_path / "f.ulg").write_bytes(b"")
    files, log_ids, failed = work.split_refs([str(tmp_path / "f.ulg"), "3f9c0a", "nowhere.ulg"], tmp_path / "lake")
    assert files == [tmp_path / "f.ulg"] and log_ids == ["3f9c0a1b2c3d4e5f"]
    assert failed == [{"path": "nowhere.ulg", "reason": "no such file, and no log with that id in the lake"}]


def test_outcomes_and_the_mocap_files_beside_a_flight(tmp_path):
    runs, failed = work.outcomes([{"run": {"run_id": 1}}, {"failed": {"reason": "x"}}, {"run": {"run_id": 2}}])
    assert [r["run_id"] for r in runs] == [1, 2] and failed == [{"reason": "x"}]
    for name in ("a.ulg", "a.mcap", "b.ulg", "c.csv"):
        (tmp_path / name).write_bytes(b"")
    found = work.with_mocap_beside([tmp_path / "a.ulg", tmp_path / "b.ulg"])
    assert found == [tmp_path / "a.ulg", tmp_path / "b.ulg", tmp_path / "a.mcap"]


def test_nothing_to_tune_says_ordinary_flight_and_lists_each_loop():
    survey = {
        "notes": [
            ["pitch-attitude", "no closed-loop-input experiment (no 2 s stretch is rich)"],
            ["x-position", "no x"],
        ],
        "causes": {"pitch-attitude": "no experiment", "x-position": "channels"},
        "refused": None,
    }
    entry = work.nothing_to_tune("L1", survey)
    assert entry["reason"].startswith("ordinary flight: no experiment found") and "SDLOG_PROFILE 25" in entry["reason"]
    assert entry["loops"] == {"pitch-attitude": "no closed-loop-input experiment (no 2 s stretch is rich)",
                              "x-position": "no x"}  # fmt: skip
    logging = work.nothing_to_tune("L1", {**survey, "causes": {"pitch-attitude": "logging"}})
    assert logging["reason"].startswith("no experiment can be found: the log does not record")
    refused = work.nothing_to_tune("L1", {"notes": [], "refused": "not a multirotor: …"})
    assert refused == {"log_id": "L1", "reason": "not a multirotor: …", "loops": {}}
