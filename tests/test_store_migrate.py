"""Store schema migrations on SQLite and PostgreSQL: upgrade from empty, round trip, refusing newer schemas."""

import pytest
import sqlalchemy as sa

from store import StoreSchemaError, migrate, open_engine
from store.schema import metadata


def test_upgrade_from_empty_creates_every_table(store_url):
    engine = sa.create_engine(store_url)
    assert migrate.current(engine) is None
    migrate.upgrade(engine)
    assert migrate.current(engine) == migrate.head() == "0006"
    names = set(sa.inspect(engine).get_table_names())
    assert {t.name for t in metadata.sorted_tables} <= names
    engine.dispose()


def test_first_migration_round_trip(store_url):
    engine = sa.create_engine(store_url)
    migrate.upgrade(engine)
    migrate.downgrade(engine, "base")
    assert migrate.current(engine) is None
    assert not {t.name for t in metadata.sorted_tables} & set(sa.inspect(engine).get_table_names())
    migrate.upgrade(engine)
    assert migrate.current(engine) == "0006"
    engine.dispose()


def test_the_migration_matches_the_schema_module(store_url):
    """The frozen first migration and store/schema.py describe the same columns."""
    engine = open_engine(store_url)
    inspector = sa.inspect(engine)
    for table in metadata.sorted_tables:
        assert {c["name"] for c in inspector.get_columns(table.name)} == {c.name for c in table.columns}
    engine.dispose()


def test_refuses_a_newer_schema(store_url):
    engine = open_engine(store_url)
    with engine.begin() as conn:
        conn.execute(sa.text("UPDATE alembic_version SET version_num = '9999'"))
    with pytest.raises(StoreSchemaError, match="revision 9999, newer than this ddtune knows"):
        open_engine(store_url)
    engine.dispose()


def test_0002_fills_log_id_for_existing_logs_and_a_store_behind_opens_only_for_upgrade(store_url):
    """A store at 0001 with a log: the upgrade adds log.log_id = the sha256's first 16 hex digits."""
    engine = _store_with_a_log_at(store_url, "0001", sha256="ab" * 32)
    engine.dispose()
    with pytest.raises(StoreSchemaError, match="behind this ddtune's 0006: run `ddtune store upgrade`"):
        open_engine(store_url)
    engine = open_engine(store_url, for_upgrade=True)
    migrate.upgrade(engine)
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT log_id FROM log")).scalar_one() == "ab" * 8
    engine.dispose()


def test_the_known_revisions_are_alembics_scripts():
    """migrate.REVISIONS (read without importing Alembic) lists the migration scripts, oldest first."""
    from alembic.script import ScriptDirectory

    scripts = ScriptDirectory(str(migrate._SCRIPTS))
    assert list(migrate.REVISIONS) == [s.revision for s in reversed(list(scripts.walk_revisions()))]
    assert migrate.head() == scripts.get_current_head()


def test_0003_admits_the_new_statuses_and_its_downgrade_folds_them_into_uncertified(store_url):
    """ "out of range" and "keep current" are refused at 0002 and stored from 0003; a downgrade keeps the rows."""
    engine = sa.create_engine(store_url)
    migrate.upgrade(engine)
    insert = sa.text(
        "INSERT INTO tuning_run (dataset_id, spec, spec_hash, code_version, method, status, reason, started_at, "
        "finished_at) VALUES (:d, '{}', 'h', 'v', 'vrft', :s, '', CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
    )
    with engine.begin() as conn:
        conn.execute(sa.text("INSERT INTO aircraft (id, created_at) VALUES ('AC', CURRENT_TIMESTAMP)"))
        conn.execute(
            sa.text(
                "INSERT INTO log (sha256, log_id, aircraft_id, quality, ingested_at) "
                "VALUES (:s, :i, 'AC', '{}', CURRENT_TIMESTAMP)"
            ),
            {"s": "cd" * 32, "i": "cd" * 8},
        )
        log_id = conn.execute(sa.text("SELECT id FROM log")).scalar_one()
        conn.execute(
            sa.text(
                "INSERT INTO dataset (log_id, loop, kind, window_start, window_end, sample_time) "
                "VALUES (:l, 'pitch-attitude', 'open-loop', 0, 1, 0.004)"
            ),
            {"l": log_id},
        )
        dataset_id = conn.execute(sa.text("SELECT id FROM dataset")).scalar_one()
        conn.execute(insert, {"d": dataset_id, "s": "out of range"})
    migrate.downgrade(engine, "0002")
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT status FROM tuning_run")).scalar_one() == "uncertified"
    with pytest.raises(sa.exc.IntegrityError), engine.begin() as conn:
        conn.execute(insert, {"d": dataset_id, "s": "keep current"})
    engine.dispose()


def test_0004_renames_log_vehicle_to_format_keeping_the_values(store_url):
    engine = _store_with_a_log_at(store_url, "0003", sha256="cd" * 32, log_id="cd" * 8, vehicle="motive-csv")
    migrate.upgrade(engine)
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT format FROM log")).scalar_one() == "motive-csv"
    migrate.downgrade(engine, "0003")
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT vehicle FROM log")).scalar_one() == "motive-csv"
    engine.dispose()


def _store_with_a_log_at(store_url: str, revision: str, **columns: str) -> sa.Engine:
    """A store migrated to ``revision`` holding one aircraft and one log with ``columns`` (that revision's)."""
    engine = sa.create_engine(store_url)
    migrate.upgrade(engine, revision)
    names = ", ".join(columns)
    values = ", ".join(f":{k}" for k in columns)
    with engine.begin() as conn:
        conn.execute(sa.text("INSERT INTO aircraft (id, created_at) VALUES ('AC', CURRENT_TIMESTAMP)"))
        conn.execute(
            sa.text(
                f"INSERT INTO log ({names}, aircraft_id, quality, ingested_at) "
                f"VALUES ({values}, 'AC', '{{}}', CURRENT_TIMESTAMP)"
            ),
            columns,
        )
    return engine
