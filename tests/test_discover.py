"""Finding logs: folders searched, flight logs before mocap files, what is not a log reported; pairing by name."""

from ingest.discover import discover, same_stem_flight_log


def test_flight_logs_come_first_and_what_is_not_a_log_is_said(tmp_path):
    for name in ("z/a.mcap", "z/a.ulg", "b.csv", "c.ULG", "notes.txt"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    found, refused = discover([tmp_path, tmp_path / "notes.txt", tmp_path / "gone.ulg", tmp_path / "z" / "a.ulg"])
    assert [p.relative_to(tmp_path).as_posix() for p in found] == ["c.ULG", "z/a.ulg", "b.csv", "z/a.mcap"]
    assert [(p.name, why) for p, why in refused] == [
        ("notes.txt", ".txt files are not logs ddtune reads (.ulg, .bin, .mcap, .csv)"),
        ("gone.ulg", "no such file or folder"),
    ]


def test_a_mocap_file_belongs_with_the_flight_log_of_its_name(tmp_path):
    (tmp_path / "f.ulg").write_bytes(b"")
    assert same_stem_flight_log(tmp_path / "f.mcap") == tmp_path / "f.ulg"  # beside it
    other = tmp_path / "elsewhere" / "g.ulg"
    assert same_stem_flight_log(tmp_path / "g.csv", [other]) == other  # among those given
    assert same_stem_flight_log(tmp_path / "h.mcap") is None
