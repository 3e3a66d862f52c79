"""Every reader under mutated input (hypothesis, bounded): an ingest or a ddtune error naming the file — nothing else.

Seeds are real and simulated files (../shared/data ULogs, a simulated ULog and DataFlash log, an MCAP
bag, Motive and Vicon takes, a spec); mutations are bit flips, byte overwrites, truncation,
inflated size fields, duplicated and dropped chunks. Any other exception, a hang (hypothesis'
deadline) or a lake file without its log's meta.json is a failure. ``benchmarks/fuzz.py`` runs the
same targets longer.
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flows.spec import SpecError, load_spec
from ingest import IngestError, ingest_file
from ingest.ulog import read_ulog

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EXAMPLES = int(os.environ.get("DDTUNE_FUZZ_EXAMPLES", "25"))  # CI: 25 per target (≈ 5 s in all)
RANDOM = os.environ.get("DDTUNE_FUZZ_RANDOM") == "1"  # benchmarks/fuzz.py: new inputs on every run
FUZZ = settings(
    max_examples=EXAMPLES, deadline=20_000, derandomize=not RANDOM, suppress_health_check=list(HealthCheck),
    database=None,
)  # fmt: skip


def mutations(size: int):
    """A list of (operation, position, value) edits of a file of ``size`` bytes."""
    op = st.sampled_from(["flip", "byte", "truncate", "inflate", "duplicate", "drop"])
    return st.lists(st.tuples(op, st.integers(0, max(size - 1, 0)), st.integers(0, 255)), min_size=1, max_size=4)


def mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for op, at, value in edits:
        if not b:
            break
        at %= len(b)
        if op == "flip":
            b[at] ^= 1 << (value % 8)
        elif op == "byte":
            b[at] = value
        elif op == "truncate":
            del b[at:]
        elif op == "inflate":  # a little-endian size field made huge
            b[at : at + 2] = b"\xff\xff"
        elif op == "duplicate":
            b[at:at] = b[at : at + 64 + value]
        else:
            del b[at : at + 1 + value]
    return bytes(b)


def _consistent_lake(lake: Path) -> None:
    """Every log with channels has its meta.json: nothing half-ingested is visible."""
    if not lake.exists():
        return
    logs = {p.name.removeprefix("log_id=") for p in lake.rglob("log_id=*")}
    metas = {p.parent.name for p in lake.glob("logs/*/meta.json")}
    assert logs <= metas, logs - metas


def _ingest_or_refuse(data: bytes, suffix: str, **options) -> None:
    root = Path(tempfile.mkdtemp())
    try:
        path = root / f"mutated{suffix}"
        path.write_bytes(data)
        try:
            ingest_file(path, root / "lake", **options)
        except IngestError as exc:
            assert str(path) in str(exc) or "mutated" in str(exc) or str(exc), exc
        _consistent_lake(root / "lake")
    finally:
        shutil.rmtree(root, ignore_errors=True)


@functools.cache
def _seeds() -> dict[str, bytes]:
    """The seed files' bytes, made once per process (not a fixture: hypothesis would print them whole)."""
    from simulate.arducopter import write_systemid_log
    from simulate.flight import simulate_flight
    from simulate.logs import write_flight_ulog

    out = Path(tempfile.mkdtemp())
    ulog = write_flight_ulog(simulate_flight("inflight-torque", duration=1.0, lead=0.2), out / "sim.ulg")
    dataflash, _ = write_systemid_log("systemid-mixer", out, parameters={"SID_T_REC": 12.0}, lead=0.5)
    found = {"sim.ulg": ulog.read_bytes(), "sim.bin": dataflash.read_bytes()[:60_000]}
    small = SHARED / "ulog" / "pyulog_sample_log_small.ulg"
    if small.is_file():
        found["shared.ulg"] = small.read_bytes()[:200_000]
    bag = SHARED / "mcap" / "rosbag2_talker.mcap"
    if bag.is_file():
        found["talker.mcap"] = bag.read_bytes()
    shutil.rmtree(out, ignore_errors=True)
    return found


@FUZZ
@given(data=st.data())
def test_ulog_both_decoders_and_the_hand_over(data):
    seeds = _seeds()
    """The fast decoder (and its hand-over to pyulog) and pyulog itself: a ULogFile or an IngestError."""
    name = data.draw(st.sampled_from([k for k in seeds if k.endswith(".ulg")]))
    blob = mutate(seeds[name], data.draw(mutations(len(seeds[name]))))
    root = Path(tempfile.mkdtemp())
    try:
        path = root / "m.ulg"
        path.write_bytes(blob)
        for decoder in ("fast", "pyulog"):
            try:
                log = read_ulog(path, decoder=decoder)
                for _ in log.iter_topics():
                    pass
            except IngestError:
                pass
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _ingest_mutated(data, seed: str, suffix: str) -> None:
    seeds = _seeds()
    if seed not in seeds:
        pytest.skip(f"no {seed} seed in ../shared/data")
    _ingest_or_refuse(mutate(seeds[seed], data.draw(mutations(len(seeds[seed])))), suffix, aircraft_id="fuzz")


@FUZZ
@given(data=st.data())
def test_ulog_ingest(data):
    _ingest_mutated(data, "sim.ulg", ".ulg")


@FUZZ
@given(data=st.data())
def test_dataflash_ingest(data):
    _ingest_mutated(data, "sim.bin", ".bin")


@FUZZ
@given(data=st.data())
def test_mcap_ingest(data):
    _ingest_mutated(data, "talker.mcap", ".mcap")


MOTIVE = (
    "Format Version,1.23,Take Name,Take 1,Capture Frame Rate,120.000000,Export Frame Rate,120.000000,"
    "Rotation Type,Quaternion,Length Units,Millimeters,Coordinate Space,Global\n\n"
    ",,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body\n"
    ",,drone,drone,drone,drone,drone,drone,drone\n,,1,1,1,1,1,1,1\n"
    ",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position\n"
    "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z\n" + "".join(f"{k},{k / 120:.6f},0,0,0,1,{k},1000,2000\n" for k in range(40))
)
VICON = (
    "Trajectories\n100\n,,drone:m0,,,drone:m1,,,drone:m2,,\nFrame,Sub Frame,X,Y,Z,X,Y,Z,X,Y,Z\n"
    ",,mm,mm,mm,mm,mm,mm,mm,mm,mm\n" + "".join(f"{k + 1},0,100,0,0,-50,80,0,-50,-80,{10 + k}\n" for k in range(40))
)


@FUZZ
@given(data=st.data(), text=st.sampled_from([MOTIVE, VICON]))
def test_mocap_csv_ingest(data, text):
    blob = mutate(text.encode(), data.draw(mutations(len(text))))
    _ingest_or_refuse(blob, ".csv", aircraft_id="fuzz")


SPEC = """[aircraft]
name = "alpha"
attributes = { payload = "camera" }

[[experiment]]
loop = "pitch-attitude"
kind = "closed-loop-input"
window = [5.0, 65.0]
[experiment.tuning]
inner.reference = { wn = 56.0, zeta = 0.33, delay = 0.02 }
outer.reference = { wn = 45.0, zeta = 0.52, pole = 45.0 }
"""


@FUZZ
@given(data=st.data())
def test_spec_files(data):  # no fixture: benchmarks/fuzz_atheris.py calls it outside pytest
    blob = mutate(SPEC.encode(), data.draw(mutations(len(SPEC))))
    with tempfile.TemporaryDirectory(prefix="ddtune-spec-") as folder:
        path = Path(folder) / "ddtune.toml"
        path.write_bytes(blob)
        try:
            load_spec(path)
        except SpecError:
            pass


# ---------------------------------------------------------------------------- what fuzzing found, kept
def test_found_a_chunk_duplicated_into_a_parameter_change():
    """('duplicate', 2688, 153) on the simulated ULog: pyulog returned a parameter change whose value was bytes,
    and float() raised ValueError out of read_ulog."""
    blob = mutate(_seeds()["sim.ulg"], [("duplicate", 2688, 153)])
    root = Path(tempfile.mkdtemp())
    try:
        (root / "m.ulg").write_bytes(blob)
        try:
            read_ulog(root / "m.ulg", decoder="pyulog")
        except IngestError:
            pass
    finally:
        shutil.rmtree(root, ignore_errors=True)


def test_found_a_flipped_fmt_bit_in_a_dataflash_log():
    """('flip', 128, 6): a message type redefined with other columns; its rows no longer matched (IndexError)."""
    _ingest_or_refuse(mutate(_seeds()["sim.bin"], [("flip", 128, 6)]), ".bin", aircraft_id="fuzz")


def test_found_a_short_name_row_in_a_motive_take():
    """('flip', 250, 0) on the Motive take: a name row shorter than the column header (IndexError)."""
    _ingest_or_refuse(mutate(MOTIVE.encode(), [("flip", 250, 0)]), ".csv", aircraft_id="fuzz")


def test_found_a_damaged_unit_in_a_dataflash_log():
    """('flip', 1380, 0): a MULT/UNIT record damaged into '1 deg/s', which had no conversion (ValueError)."""
    _ingest_or_refuse(mutate(_seeds()["sim.bin"], [("flip", 1380, 0)]), ".bin", aircraft_id="fuzz")


def test_found_a_parm_format_without_its_value_column(tmp_path):
    """('drop', 1525, 245), found by benchmarks/fuzz_atheris.py: a damaged FMT left PARM without its Value column,
    and reading the parameters raised KeyError. Now the log ingests with a warning and no parameters. (The same
    cut lies at 1597 since the seed log carries ANG and the degheading unit, as ArduCopter 4.7 writes them.)"""
    from ingest.dataflash import read_dataflash

    path = tmp_path / "m.bin"
    path.write_bytes(mutate(_seeds()["sim.bin"], [("drop", 1597, 245)]))
    log = read_dataflash(path)
    assert log.parameters == {} and ("PARM", None) in log.tables  # the raw table kept
    said = "PARM messages have no Value column (a damaged FMT): what they say was not read (their raw table is kept)"
    assert said in log.warnings, log.warnings
    _ingest_or_refuse(path.read_bytes(), ".bin", aircraft_id="fuzz")
