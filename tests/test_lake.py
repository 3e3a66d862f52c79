"""The lake's layout: log ids and their prefixes, a log's folder, atomic JSON, derived files beside meta.json."""

import json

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
