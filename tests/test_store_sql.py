"""Analyst SQL: store tables and lake channels in one DuckDB query, and nothing can be written."""

from datetime import UTC, datetime

import duckdb
import pandas as pd
import pytest
from conftest import run_record

from ingest.lake import channel_views
from store import open_engine
from store.sql import ReadOnlyError, run_sql
from store.writes import GainRecord, LogRecord, record_log, record_run


@pytest.fixture
def filled(store_url, tmp_path):
    engine = open_engine(store_url)
    record_log(engine, LogRecord("a" * 64, "AC-1", datetime(2026, 1, 1, tzinfo=UTC), lake_path="logs/L1"))
    record_run(engine, run_record("a" * 64, (GainRecord("pitch-rate", "MC_PITCHRATE_P", 0.09),), {"wn": 56}))
    lake = tmp_path / "lake"
    part = lake / "channels" / "angular_velocity" / "aircraft_id=AC-1" / "log_id=L1"
    part.mkdir(parents=True)
    pd.DataFrame({"t": [0.0, 0.004, 0.008], "q": [0.1, 0.2, 0.3]}).to_parquet(part / "part-0.parquet")
    yield engine, lake
    engine.dispose()


def test_store_tables_and_lake_views_in_one_query(filled):
    engine, lake = filled
    frame = run_sql(engine, "SELECT g.parameter, g.value, r.status FROM gain g JOIN tuning_run r ON g.run_id = r.id")
    assert frame.to_dict("records") == [{"parameter": "MC_PITCHRATE_P", "value": 0.09, "status": "recommended"}]
    lake_rows = run_sql(
        engine,
        "SELECT aircraft_id, log_id, max(q) AS qmax FROM angular_velocity GROUP BY 1, 2",
        channel_views(lake),
        [lake],
    )
    assert lake_rows.to_dict("records") == [{"aircraft_id": "AC-1", "log_id": "L1", "qmax": 0.3}]
    joined = run_sql(
        engine,
        "SELECT count(*) AS n FROM angular_velocity v JOIN log l ON l.lake_path = 'logs/' || v.log_id",
        channel_views(lake),
        [lake],
    )
    assert int(joined["n"].iloc[0]) == 3
    spec = run_sql(engine, "SELECT json_extract(spec, '$.wn') AS wn FROM tuning_run")
    assert float(spec["wn"].iloc[0]) == 56.0


@pytest.mark.parametrize(
    ("query", "message"),
    [
        ("DELETE FROM gain", "only SELECT"),
        ("INSERT INTO gain VALUES (1)", "only SELECT"),
        ("COPY gain TO 'out.csv'", "only SELECT"),
        ("ATTACH 'other.db'", "only SELECT"),
        ("SET enable_external_access = true", "only SELECT"),
        ("SELECT 1; DROP TABLE gain", "exactly one SQL statement"),
    ],
)
def test_writes_are_refused(filled, query, message):
    engine, lake = filled
    with pytest.raises(ReadOnlyError, match=message):
        run_sql(engine, query, channel_views(lake), [lake])


def test_files_outside_the_lake_cannot_be_read(filled, tmp_path):
    engine, lake = filled
    outside = tmp_path / "secret.csv"
    outside.write_text("a\n1\n")
    with pytest.raises(Exception, match=r"disabled by configuration|Permission"):
        run_sql(engine, f"SELECT * FROM read_csv('{outside}')", channel_views(lake), [lake])


def test_a_column_only_a_later_log_has_can_be_queried(filled):
    """Views read with union_by_name: L1 has no q_dot (a v1.13 log), L2 has it (v1.14+): NULL for L1."""
    engine, lake = filled
    part = lake / "channels" / "angular_velocity" / "aircraft_id=AC-1" / "log_id=L2"
    part.mkdir(parents=True)
    pd.DataFrame({"t": [0.0], "q": [0.5], "q_dot": [2.0]}).to_parquet(part / "part-0.parquet")
    rows = run_sql(
        engine,
        "SELECT log_id, count(q_dot) AS n, max(q_dot) AS q_dot FROM angular_velocity GROUP BY 1 ORDER BY 1",
        channel_views(lake),
        [lake],
    )
    assert rows["log_id"].tolist() == ["L1", "L2"] and rows["n"].tolist() == [0, 1]
    assert pd.isna(rows["q_dot"].iloc[0]) and rows["q_dot"].iloc[1] == 2.0


def test_a_lake_in_object_storage_is_queried_and_only_its_prefix_is_readable(filled, tmp_path):
    """A UPath lake (here fsspec's ``memory://``) is read through its filesystem; a sibling prefix is not."""
    import uuid

    from ingest.location import folder

    engine, local = filled
    bucket = folder(f"memory://sql-{uuid.uuid4().hex}")
    remote, sibling = bucket / "lake", bucket / "lake2"
    for root in (remote, sibling):
        for path in local.rglob("*.parquet"):
            target = root / path.relative_to(local).as_posix()
            target.fs.put_file(str(path), target.path)
    query = "SELECT aircraft_id, log_id, max(q) AS qmax FROM angular_velocity GROUP BY 1, 2"
    rows = run_sql(engine, query, channel_views(remote), [remote])
    assert rows.to_dict("records") == [{"aircraft_id": "AC-1", "log_id": "L1", "qmax": 0.3}]
    one = "channels/angular_velocity/aircraft_id=AC-1/log_id=L1/part-0.parquet"
    spellings = (f"{sibling}/{one}", sibling.fs.unstrip_protocol(f"{sibling.path}/{one}"))
    unrestricted = duckdb.connect(":memory:")
    unrestricted.register_filesystem(sibling.fs)
    for outside in spellings:  # readable where nothing restricts it: the refusal below is run_sql's
        assert unrestricted.execute(f"SELECT max(q) FROM read_parquet('{outside}')").fetchone() == (0.3,)
    for outside in (*spellings, f"{remote}/../lake2/{one}"):
        # DuckDB refuses a file outside the allowed prefix, or its glob shows no file there
        with pytest.raises(Exception, match=r"disabled by configuration|No files found"):
            run_sql(engine, f"SELECT * FROM read_parquet('{outside}')", channel_views(remote), [remote])
