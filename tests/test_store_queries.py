"""Queries on a store filled with a known history: exact rows; errors that list close matches."""

from datetime import UTC, datetime

import numpy as np
import pytest
from conftest import run_record

from store import open_engine
from store.queries import StoreQueryError, drift, fleet_summary, gains_over_time, latest_recommended
from store.writes import ConfigurationRecord, GainRecord, LogRecord, record_log, record_run

NONE_14 = {"payload": "none", "firmware": "v1.14"}
CAM_14 = {"payload": "camera", "firmware": "v1.14"}
CAM_15 = {"payload": "camera", "firmware": "v1.15"}


def _day(month, day):
    return datetime(2026, month, day, tzinfo=UTC)


# (log sha, aircraft, name, start, configuration, attributes, run status, MC_PITCHRATE_P, MC_PITCH_P)
# fmt: off
HISTORY = [
    ("a1", "AC-1", "Alpha", _day(1, 5), "c1", NONE_14, "recommended", 0.090, 6.0),
    ("a2", "AC-1", "Alpha", _day(2, 5), "c1", NONE_14, "rejected", 0.200, 9.0),
    ("a3", "AC-1", "Alpha", _day(3, 5), "c2", CAM_14, "recommended", 0.110, 6.5),
    ("a4", "AC-1", "Alpha", _day(4, 5), "c3", CAM_15, "recommended", 0.115, 6.6),
    ("b1", "AC-2", "Bravo", _day(1, 10), "c1b", NONE_14, "recommended", 0.095, 6.1),
    ("b3", "AC-2", "Bravo", _day(1, 20), "c1b", NONE_14, "recommended", 0.097, 6.1),
    ("b4", "AC-2", "Bravo", _day(2, 20), "c1b", NONE_14, "recommended", 0.096, 6.1),
    ("b2", "AC-2", "Bravo", _day(3, 10), "c1b", NONE_14, "recommended", 0.098, 6.2),
    ("c1", "AC-3", "Charlie", _day(2, 1), "c1b", NONE_14, "recommended", 0.500, 6.0),
]
# fmt: on


@pytest.fixture
def history(store_url):
    engine = open_engine(store_url)
    for sha, ac, name, start, cfg, attrs, status, rate_p, att_p in HISTORY:
        sha = sha.ljust(64, "0")
        record_log(engine, LogRecord(sha, ac, start, "time_ref_utc", name, ConfigurationRecord(cfg, attrs, start)))
        gains = (
            GainRecord("pitch-rate", "MC_PITCHRATE_P", rate_p, 0.15),
            GainRecord("pitch-attitude", "MC_PITCH_P", att_p, 6.5),
        )
        record_run(engine, run_record(sha, gains, {"wn": 56}, status))
    yield engine
    engine.dispose()


def test_gains_over_time_exact_rows(history):
    frame = gains_over_time(history, aircraft="AC-1", parameter="MC_PITCHRATE_P")
    assert frame["value"].tolist() == [0.090, 0.110, 0.115]  # the rejected run is not offered
    assert frame["configuration"].tolist() == ["c1", "c2", "c3"]
    assert [t.month for t in frame["time"]] == [1, 3, 4]
    everything = gains_over_time(history, aircraft="Alpha", parameter="MC_PITCHRATE_P", status=None)
    assert everything["value"].tolist() == [0.090, 0.200, 0.110, 0.115]
    since = gains_over_time(history, parameter="MC_PITCH_P", since="2026-03-01")
    assert sorted(since["value"].tolist()) == [6.2, 6.5, 6.6]
    by_config = gains_over_time(history, configuration="c1b")
    assert len(by_config) == 10 and set(by_config["aircraft"]) == {"AC-2", "AC-3"}


def test_latest_recommended(history):
    latest = latest_recommended(history, aircraft="AC-1")
    assert dict(zip(latest["parameter"], latest["value"], strict=True)) == {"MC_PITCH_P": 6.6, "MC_PITCHRATE_P": 0.115}
    assert latest["run"].nunique() == 1
    with pytest.raises(StoreQueryError, match="an aircraft or a configuration"):
        latest_recommended(history)


def test_drift_reports_the_configuration_changes(history):
    d = drift(history, "AC-1", "MC_PITCHRATE_P")
    assert d["value"].tolist() == [0.090, 0.110, 0.115]
    np.testing.assert_allclose(d["change"].tolist()[1:], [0.020, 0.005])
    assert d["config_changed"].tolist() == [False, True, True]
    assert d["changed_attributes"].tolist() == ["", "payload", "firmware"]
    recent = drift(history, "AC-1", "MC_PITCHRATE_P", window="40D")
    assert recent["value"].tolist() == [0.110, 0.115]


def test_fleet_summary(history):
    summary = fleet_summary(history, "MC_PITCHRATE_P").set_index("configuration")
    assert summary.loc["c1b", "count"] == 5
    assert summary.loc["c1b", "median"] == pytest.approx(0.097)
    assert summary.loc["c1b", "iqr"] == pytest.approx(0.002)
    assert summary.loc["c1b", "outliers"] == 1  # Charlie's 0.5 against Bravo's 0.095–0.098
    assert summary.loc["c1", "count"] == 1


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"aircraft": "Alpah"}, "no aircraft 'Alpah' in the store; close matches: Alpha"),
        ({"parameter": "MC_PITCHRATE_Q"}, "close matches: MC_PITCHRATE_P"),
        ({"configuration": "c9"}, "no configuration 'c9'"),
        ({"since": "2026-13-01"}, "is not a date: use YYYY-MM-DD"),
    ],
)
def test_bad_names_list_close_matches(history, kwargs, message):
    with pytest.raises(StoreQueryError, match=message):
        gains_over_time(history, **kwargs)


def test_runs_lists_every_status_newest_log_first_with_names_matched_regardless_of_case(history):
    from store.queries import run_rows, runs

    every = run_rows(history)
    assert [r["status"] for r in every].count("rejected") == 1 and len(every) == len(HISTORY)
    assert [r["time"] for r in every] == sorted((r["time"] for r in every), reverse=True)
    alpha = runs(history, aircraft="alpha", status="rejected")
    assert alpha[["aircraft", "name", "status"]].values.tolist() == [["AC-1", "Alpha", "rejected"]]
    with pytest.raises(StoreQueryError, match="the store has 3 aircraft"):  # ids and names are one aircraft each
        run_rows(history, aircraft="Zulu")


def test_a_run_is_found_by_its_identity_and_read_back_whole(history):
    from store.queries import find_run, run_details
    from store.writes import spec_hash

    sha = "a3".ljust(64, "0")
    run_id = find_run(history, sha, "pitch-attitude", "open-loop", (5.0, 65.0), spec_hash({"wn": 56}), "0.1.0")
    assert run_id is not None
    assert find_run(history, sha, "pitch-attitude", "open-loop", (5.0, 65.0), spec_hash({"wn": 57}), "0.1.0") is None
    assert find_run(history, sha, "pitch-attitude", "open-loop", (5.0, 65.0), spec_hash({"wn": 56}), "0.2.0") is None
    d = run_details(history, run_id)
    assert (d["aircraft"], d["aircraft_name"], d["status"], d["window"]) == (
        "AC-1",
        "Alpha",
        "recommended",
        [5.0, 65.0],
    )
    # in the order the run listed them (the inner loop first), not by name: a re-shown run reads as it did fresh
    assert [(g["parameter"], g["value"], g["log_value"]) for g in d["gains"]] == [
        ("MC_PITCHRATE_P", 0.110, 0.15),
        ("MC_PITCH_P", 6.5, 6.5),
    ]
    assert isinstance(d["artefacts"], dict)
    with pytest.raises(StoreQueryError, match="no tuning run 999999 in the store: list runs with `ddtune runs`"):
        run_details(history, 999999)
