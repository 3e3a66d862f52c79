"""The lake's layout: log ids and their prefixes, a log's folder, atomic JSON, derived files beside meta.json."""

import json
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from ingest import lake


def _log(root, log_id: str) -> None:
    lake.write_json_atomic(lake.meta_path(root, log_id), {"log_id": log_id})


def test_a_unique_prefix_names_a_log_and_an_ambiguous_one_lists_the_candidates(tmp_path):
    for log_id in ("3f9c0a1b2c3d4e5f", "3f9c0a1b99999999", "aaaa000011112222"):
        _log(tmp_path, log_id)
    assert lake.resolve_log_id(tmp_path, "3f9c0a1b2c3d4e5f") == "3f9c0a1b2c3d4e5f"  # whole
    assert lake.resolve_log_id(tmp_path, "aaaa") == "aaaa000011112222"
    assert lake.resolve_log_id(tmp_path, "AAAA0000") == "aaaa000011112222"  # hex digits in any case
    with pytest.raises(ValueError, match=r"prefix '3f9c0a1' is ambiguous: 2 logs match \(3f9c0a1b2c3d4e5f, 3f9c"):
        lake.resolve_log_id(tmp_path, "3f9c0a1")
    assert lake.resolve_log_id(tmp_path, "abc") is None  # under four digits: no guessing
    assert lake.resolve_log_id(tmp_path, "beef") is None
    assert lake.resolve_log_id(tmp_path, "not-hex") is None


def test_a_logs_folder_holds_its_meta_and_what_is_derived_from_it(tmp_path):
    assert lake.log_folder("0123456789abcdef") == "logs/0123456789abcdef"
    assert lake.meta_path(tmp_path, "0123456789abcdef") == tmp_path / "logs/0123456789abcdef/meta.json"
    derived = lake.derived_path(tmp_path, "0123456789abcdef", "survey-x.json")
    assert derived.parent == lake.meta_path(tmp_path, "0123456789abcdef").parent
    lake.write_json_atomic(derived, {"b": 1, "a": [1.5]})
    assert json.loads(derived.read_text()) == {"a": [1.5], "b": 1}
    assert not list(derived.parent.glob(".*.tmp"))  # no temporary left behind
    assert lake.log_id_of("ab" * 32) == "ab" * 8


def test_one_column_reads_as_float64_in_logged_order_with_null_and_nan_rows_dropped(tmp_path):
    log_id = "0123456789abcdef"
    part0 = pa.table(
        {
            "t": pa.array([0.0, 0.1, 0.2, 0.15, None], pa.float64()),
            "rate": pa.array([1.0, None, float("nan"), 4.0, 5.0], pa.float64()),
            "landed": pa.array([True, False, None, True, False], pa.bool_()),
        }
    )
    part1 = pa.table({"t": pa.array([0.3], pa.float64()), "rate": pa.array([6], pa.int32())})
    lake.write_table(lake.channel_path(tmp_path, "g", "a1", log_id), part0.slice(1).slice(0, 4).combine_chunks())
    lake.write_table(lake.channel_path(tmp_path, "g", "a1", log_id, part="1"), part1)
    t, rate = lake.read_column(tmp_path, "g", log_id, "rate")
    assert t.tolist() == [0.15, 0.3] and rate.tolist() == [4.0, 6.0]  # logged order, not sorted
    assert rate.dtype == t.dtype == float
    t, landed = lake.read_column(tmp_path, "g", log_id, "landed")
    assert t.tolist() == [0.1, 0.15] and landed.tolist() == [0.0, 1.0]  # the part without the column skipped
    t, rate = lake.read_column(tmp_path, "g", log_id, "rate", keep_nan=True)
    assert t.tolist()[:3] == [0.1, 0.2, 0.15] and np.isnan(rate[:2]).all() and rate[2] == 4.0
    assert lake.read_column(tmp_path, "g", log_id, "absent") is None
    assert lake.read_column(tmp_path, "nothing", log_id, "rate") is None
    assert lake.read_column(tmp_path, "g", "fedcba9876543210", "rate") is None
    # what a tune reads of the lake costs no pandas import (≈ 0.2 s of a 2 s tune)
    code = (
        "import sys; from ingest import lake; "
        f"lake.read_column({str(tmp_path)!r}, 'g', {log_id!r}, 'rate'); print('pandas' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"


def test_a_file_written_a_row_group_at_a_time_appears_whole_or_not_at_all(tmp_path):
    import pyarrow.parquet as pq

    from ingest.lake import TableWriter

    def part(a: int, b: int) -> pa.Table:
        return pa.table({"t": np.arange(a, b, dtype=np.float64)})

    whole, broken = tmp_path / "g" / "whole.parquet", tmp_path / "g" / "broken.parquet"
    with TableWriter() as writer:
        writer.put(whole, part(0, 3), more=True)
        writer.put(whole, part(3, 5), more=True)
        writer.put(whole, part(5, 6))
    file = pq.ParquetFile(whole)
    assert file.metadata.num_row_groups == 3 and file.read().column("t").to_pylist() == [0, 1, 2, 3, 4, 5]
    with pytest.raises(ValueError, match="schema"), TableWriter() as writer:
        writer.put(broken, part(0, 3), more=True)
        writer.put(broken, pa.table({"other": [1]}), more=True)  # a schema the open file cannot take
    assert sorted(p.name for p in whole.parent.iterdir()) == ["whole.parquet"]  # no temporary left, nothing half


def test_a_lake_on_an_fsspec_url_is_written_and_read_as_a_local_one(tmp_path, monkeypatch):
    """The same calls on ``memory://`` (fsspec's in-process object store) as on a folder: the same tables back."""
    import tempfile
    import uuid

    from ingest.location import folder

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where the local copies wait for their upload
    remote, local = folder(f"memory://lake-{uuid.uuid4().hex}/fleet"), tmp_path / "lake"
    log_id = "0123456789abcdef"
    table = pa.table({"t": np.arange(6, dtype=np.float64) / 10, "q": np.arange(6, dtype=np.float64) ** 2})
    for root in (remote, local):
        lake.write_json_atomic(lake.meta_path(root, log_id), {"log_id": log_id})
        with lake.TableWriter() as writer:
            writer.put(lake.channel_path(root, "angular_velocity", "a1", log_id), table.slice(0, 4), more=True)
            writer.put(lake.channel_path(root, "angular_velocity", "a1", log_id), table.slice(4))
        lake.write_table(lake.channel_path(root, "vehicle_status", "a1", log_id, raw=True), table.slice(0, 2))
    assert str(lake.meta_path(remote, log_id)) == f"{remote}/logs/{log_id}/meta.json"
    for root in (remote, local):
        assert lake.read_meta(root, log_id) == {"log_id": log_id}
        assert lake.resolve_log_id(root, "0123") == log_id and lake.resolve_log_id(root, "beef") is None
        t, q = lake.read_column(root, "angular_velocity", log_id, "q")
        assert t.tolist() == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5] and q.tolist() == [0, 1, 4, 9, 16, 25]
        frame = lake.read_channel(root, "angular_velocity")
        assert frame["q"].tolist() == q.tolist() and set(frame["aircraft_id"]) == {"a1"}
        assert lake.read_channel(root, "vehicle_status", log_id, raw=True)["t"].tolist() == [0.0, 0.1]
        assert list(lake.channel_views(root)) == ["angular_velocity"]
    assert lake.channel_views(remote)["angular_velocity"] == f"{remote}/channels/angular_velocity/**/*.parquet"
    with pytest.raises(ValueError, match="schema"), lake.TableWriter() as writer:
        broken = lake.channel_path(remote, "broken", "a1", log_id)
        writer.put(broken, table, more=True)
        writer.put(broken, pa.table({"other": [1]}), more=True)
    assert not (remote / "channels" / "broken").exists()  # no object half-written
    assert list(scratch.iterdir()) == []  # every local copy uploaded or removed


def test_a_write_callbacks_own_error_stays_its_own_and_the_lakes_writes_name_the_file(tmp_path):
    """write_atomic's callback may read from elsewhere (the mirror's download): its error is not a WriteError;
    what the lake writes itself (JSON, text, Parquet) fails as a WriteError naming the file. Nothing is left."""
    import errno
    import os

    def download(tmp: str) -> None:
        raise ConnectionError("the server went away")

    with pytest.raises(ConnectionError, match="the server went away"):
        lake.write_atomic(tmp_path / "x.ulg", download)

    def full(tmp: str) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(lake.WriteError, match=rf"^cannot write {tmp_path}/y.json: No space left on device$"):
        lake._write_own(tmp_path / "y.json", full)
    assert list(tmp_path.iterdir()) == []
