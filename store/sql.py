"""Read-only analyst SQL with DuckDB over the store's tables and the lake's Parquet channels."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import duckdb
import pandas as pd
import pyarrow as pa
import sqlalchemy as sa

from .errors import ReadOnlyError
from .schema import metadata

if TYPE_CHECKING:
    from upath import UPath

__all__ = ["ReadOnlyError", "run_sql"]




def run_sql(
    engine: sa.Engine,
    query: str,
    views: Mapping[str, str] | None = None,
    allowed_directories: Sequence[str | os.PathLike | UPath] = (),
) -> pd.DataFrame:
    """Run one SELECT over the store's tables (by name) and the lake's channel groups (as views).

    Read-only by construction, three ways: (1) DuckDB's own parser must find exactly one
    statement and it must be a SELECT (so no INSERT, COPY, ATTACH, CREATE, SET, PRAGMA…); (2) the
    store's tables the query names are copied into the in-memory DuckDB as Arrow tables, so
    nothing a query does can reach the store's database; (3) after the lake's views are made, external access is
    switched off except for the lake folder and the configuration is locked, so no file outside
    the lake can be read and settings cannot be changed back.

    Each lake group ``<lake>/channels/<group>/**/*.parquet`` becomes a view named ``<group>``
    with its Hive partitions (``aircraft_id``, ``log_id``) as columns. An allowed directory on an
    fsspec filesystem (a ``UPath``: a lake in object storage) has its filesystem registered with
    DuckDB, and only its prefix may be read.
    """
    # no extension is fetched or loaded behind a query's back (sqlite_scan, read_csv from a URL…):
    # parse on this connection too, as the module-level parser's default connection would autoload
    con = duckdb.connect(
        ":memory:", config={"autoinstall_known_extensions": False, "autoload_known_extensions": False}
    )
    try:
        statements = con.extract_statements(query)
        if len(statements) != 1:
            raise ReadOnlyError(f"give exactly one SQL statement; got {len(statements)}")
        if statements[0].type != duckdb.StatementType.SELECT:
            # DuckDB files INSTALL under LOAD: name the statement as the user wrote it
            words = statements[0].query.split()
            given = words[0].upper() if words else statements[0].type.name
            raise ReadOnlyError(f"only SELECT queries run here (got {given}): the store and the lake are read-only")
        # copy only the store tables the query names (DuckDB's parser lists them): a one-table query on a
        # fleet-sized store does not pay for copying every table
        named = {name.lower() for name in con.get_table_names(query)}
        with engine.connect() as conn:
            for table in metadata.sorted_tables:
                if table.name not in named:
                    # an empty stand-in with the table's columns, so the catalog (information_schema,
                    # DESCRIBE) lists every store table a query can name, without copying it
                    con.register(table.name, _empty(table))
                    continue
                rows = conn.execute(sa.select(table)).mappings().all()
                frame = pd.DataFrame(rows, columns=[c.name for c in table.columns])
                for column in table.columns:  # JSON columns reach DuckDB as text (json_extract works on it)
                    if isinstance(column.type, sa.JSON):
                        frame[column.name] = frame[column.name].map(lambda v: None if v is None else json.dumps(v))
                con.register(table.name, pa.Table.from_pandas(frame, preserve_index=False))
        allowed = []
        for directory in allowed_directories:
            if isinstance(directory, str | os.PathLike):
                allowed.append(str(Path(directory).resolve()))
            else:  # a UPath: DuckDB reads it through fsspec (before the views bind); "/" keeps a sibling out
                con.register_filesystem(directory.fs)
                # as written and as the filesystem's listings spell it (memory:///b for memory://b)
                names = {str(directory), directory.fs.unstrip_protocol(directory.path)}
                allowed += [name.rstrip("/") + "/" for name in sorted(names)]
        for name, pattern in (views or {}).items():
            view = name.replace('"', '""')
            glob = str(pattern).replace("'", "''")
            # union_by_name: a column only some logs carry (timestamp_sample_us, p_dot…) is NULL elsewhere
            con.execute(
                f'CREATE VIEW "{view}" AS SELECT * FROM '
                f"read_parquet('{glob}', hive_partitioning = true, union_by_name = true)"
            )
        con.execute(f"SET allowed_directories = {allowed!r}")
        con.execute("SET enable_external_access = false")
        con.execute("SET lock_configuration = true")
        return con.execute(query).df()
    except duckdb.Error as exc:
        # a URL outside a registered filesystem's prefix falls to httpfs, which is never loaded here
        found = re.search(r"File (\S+) requires the extension httpfs", str(exc))
        if found:
            readable = ", ".join(str(d) for d in allowed_directories) or "nothing"
            raise ReadOnlyError(f"{found.group(1)} is outside the lake: only {readable} can be read") from None
        raise
    finally:
        con.close()


def _arrow_type(column: sa.Column) -> pa.DataType:
    kind = column.type
    if isinstance(kind, sa.Integer):
        return pa.int64()
    if isinstance(kind, sa.Float):
        return pa.float64()
    if isinstance(kind, sa.DateTime):
        return pa.timestamp("us", tz="UTC")
    return pa.string()  # String, Text, and JSON (reaching DuckDB as text)


def _empty(table: sa.Table) -> pa.Table:
    return pa.schema([pa.field(c.name, _arrow_type(c)) for c in table.columns]).empty_table()
