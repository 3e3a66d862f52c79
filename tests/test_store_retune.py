"""A retune's store: watermarks that only move forward, drift metrics once, the previous gains per configuration."""

from datetime import UTC, datetime, timedelta

import sqlalchemy as sa
from conftest import run_record

from store import open_engine
from store.queries import previous_recommended, watermarks
from store.writes import ConfigurationRecord, GainRecord, LogRecord, record_log, record_retune, record_run

DAY = datetime(2026, 6, 1, 12, tzinfo=UTC)


def _flight(engine, n: int, fingerprint: str, p: float, status: str = "recommended") -> int:
    sha = f"{n:x}" * 64
    start = DAY + timedelta(days=n)
    record_log(engine, LogRecord(sha[:64], "AC1", start, configuration=ConfigurationRecord(fingerprint, {}, start)))
    gains = (GainRecord("pitch-rate", "MC_PITCHRATE_P", p), GainRecord("pitch-rate", "MC_PITCHRATE_I", 2 * p))
    return record_run(engine, run_record(sha[:64], gains, status=status))


def test_the_previous_gains_are_the_latest_earlier_recommended_of_the_same_configuration(store_url):
    engine = open_engine(store_url)
    first = _flight(engine, 1, "cfg-a", 0.10)
    _flight(engine, 2, "cfg-a", 0.50, status="rejected")  # not recommended: never a baseline
    second = _flight(engine, 3, "cfg-a", 0.12)
    camera = _flight(engine, 4, "cfg-b", 0.20)  # a new configuration
    after = _flight(engine, 5, "cfg-a", 0.13)
    assert previous_recommended(engine, first) == {}
    assert previous_recommended(engine, second) == {"MC_PITCHRATE_P": (0.10, first), "MC_PITCHRATE_I": (0.20, first)}
    assert previous_recommended(engine, camera) == {}  # a new baseline
    assert previous_recommended(engine, after)["MC_PITCHRATE_P"] == (0.12, second)
    engine.dispose()


def test_watermarks_move_forward_only_and_drift_metrics_are_written_once(store_url):
    engine = open_engine(store_url)
    run = _flight(engine, 1, "cfg-a", 0.10)
    record_retune(engine, {"AC1": DAY + timedelta(days=3)}, {run: {"drift_MC_PITCHRATE_P": 0.2}})
    record_retune(engine, {"AC1": DAY + timedelta(days=2)}, {run: {"drift_MC_PITCHRATE_P": 0.9}})  # older: kept
    assert watermarks(engine) == {"AC1": DAY + timedelta(days=3)}
    record_retune(engine, {"AC1": DAY + timedelta(days=4)}, {})
    assert watermarks(engine) == {"AC1": DAY + timedelta(days=4)}
    with engine.connect() as conn:
        rows = conn.execute(sa.text("SELECT name, value FROM metric WHERE name LIKE 'drift_%'")).all()
    assert [tuple(r) for r in rows] == [("drift_MC_PITCHRATE_P", 0.2)]
    engine.dispose()
