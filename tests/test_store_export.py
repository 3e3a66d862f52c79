"""QGroundControl and PX4-shell export of a run's changed gains; float32 round trip."""

from datetime import UTC, datetime

import numpy as np
import pytest
from conftest import run_record

from store import open_engine
from store.export import export_run, float32_text, parse_qgc
from store.queries import StoreQueryError
from store.writes import GainRecord, LogRecord, record_log, record_run

GAINS = (
    GainRecord("pitch-rate", "MC_PITCHRATE_P", 0.0914300012345, 0.15),
    GainRecord("pitch-rate", "MC_PITCHRATE_I", 0.2067, 0.2067),  # unchanged: not exported
    GainRecord("pitch-rate", "MC_PITCHRATE_D", 0.0016, 0.003),
    GainRecord("pitch-attitude", "MC_PITCH_P", 12.11, None),  # not in the log: exported
)


@pytest.fixture
def run(store_url):
    engine = open_engine(store_url)
    record_log(engine, LogRecord("a" * 64, "AC-1", datetime(2026, 1, 1, tzinfo=UTC)))
    run_id = record_run(engine, run_record("a" * 64, GAINS))
    yield engine, run_id
    engine.dispose()


def test_qgc_file_round_trips_through_float32(run):
    engine, run_id = run
    text = export_run(engine, run_id, "qgc", vehicle_id=3)
    lines = [line for line in text.splitlines() if not line.startswith("#")]
    assert all(len(line.split("\t")) == 5 and line.startswith("3\t1\t") and line.endswith("\t9") for line in lines)
    params = parse_qgc(text)
    assert set(params) == {"MC_PITCHRATE_P", "MC_PITCHRATE_D", "MC_PITCH_P"}
    for g in GAINS:
        if g.parameter in params:
            assert np.float32(params[g.parameter]) == np.float32(g.value)


def test_px4_shell_lines(run):
    engine, run_id = run
    lines = export_run(engine, run_id, "px4-shell").splitlines()[1:]
    assert lines == [
        "param set MC_PITCHRATE_D 0.0016",
        "param set MC_PITCHRATE_P 0.09143",
        "param set MC_PITCH_P 12.11",
    ]


def test_float32_text_is_the_shortest_round_trip():
    assert float32_text(0.1) == "0.1"
    for value in (0.0914300012345, 1e-7, 123456.789, 0.003):
        assert np.float32(float32_text(value)) == np.float32(value)


def test_errors(run):
    engine, _ = run
    with pytest.raises(StoreQueryError, match="no tuning run 999"):
        export_run(engine, 999)
    with pytest.raises(ValueError, match="line 1: expected 5 TAB-separated fields"):
        parse_qgc("1 1 MC_X 0.1 9")


def test_only_a_recommended_run_with_changed_gains_is_exported(store_url):
    engine = open_engine(store_url)
    record_log(engine, LogRecord("b" * 64, "AC-2", datetime(2026, 1, 1, tzinfo=UTC)))
    same = (GainRecord("pitch-rate", "MC_PITCHRATE_P", 0.15, 0.15),)  # the tuning kept the log's value
    unchanged = record_run(engine, run_record("b" * 64, same, {"wn": 1}))
    with pytest.raises(StoreQueryError, match=r"changes no gain from the values in its log"):
        export_run(engine, unchanged)
    rejected = record_run(engine, run_record("b" * 64, GAINS, {"wn": 2}, "rejected"))
    with pytest.raises(StoreQueryError, match=r"is 'rejected', not 'recommended'.*--force"):
        export_run(engine, rejected)
    assert "MC_PITCHRATE_P" in export_run(engine, rejected, force=True)
    with pytest.raises(StoreQueryError, match="1 to 255"):
        export_run(engine, rejected, vehicle_id=0, force=True)
    engine.dispose()
