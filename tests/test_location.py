"""Where files live: local folders and fsspec URLs, and the one-line errors for a URL this machine cannot use."""

from pathlib import Path

import pytest

from ingest.location import LocationError, check_reachable, folder, is_local, is_url


def test_a_local_path_is_an_absolute_path_and_a_url_keeps_its_scheme(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert folder("lake") == tmp_path / "lake" and is_local(folder("lake"))
    assert folder(Path("lake")) == tmp_path / "lake"
    assert folder(f"file://{tmp_path}/lake") == tmp_path / "lake"
    remote = folder("memory://bucket/lake")
    assert not is_local(remote) and str(remote) == "memory://bucket/lake" and folder(remote) is remote
    assert [is_url(u) for u in ("s3://b/p", "gs://b", "file:///x", "/x", "x://")] == [True, True, False, False, False]


def test_a_protocol_nothing_reads_is_one_line():
    with pytest.raises(LocationError, match=r"^nosuch://b/lake: .*nosuch"):
        folder("nosuch://b/lake")


def test_a_missing_bucket_is_named_and_an_existing_one_passes():
    import uuid

    name = f"loc-{uuid.uuid4().hex}"
    lake = folder(f"memory://{name}/lake")
    message = rf"^memory://{name}/lake: no such bucket '{name}', or not one the credentials in use can see$"
    with pytest.raises(LocationError, match=message):
        check_reachable(lake)
    (folder(f"memory://{name}") / "marker").write_text("x")
    check_reachable(lake)  # the bucket is there; the lake's prefix is made by its first write
