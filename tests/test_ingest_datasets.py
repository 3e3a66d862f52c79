"""Dataset extraction: uniform grid, hold vs interpolation, refusing coarse logs and gaps, gains in force."""

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from ingest import ingest_ulog
from ingest import lake as lake_mod
from ingest.datasets import DatasetError, LakeLog, extract, parameters_in_force
from ingest.meta import LogMeta, write_log_meta

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ulog"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"the shared test logs are not at {DATA}")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """v1.11, angular velocity and torque at ~404 Hz, attitude ~205 Hz, rate setpoint ~51 Hz."""
    lake = tmp_path_factory.mktemp("lake")
    res = ingest_ulog(DATA / "pyulog_sample_log_small.ulg", lake)
    return LakeLog(lake, res.log_id)


@needs_data
def test_open_loop_rate_dataset(small):
    ds = extract(small, "pitch-attitude", "open-loop", window=(1.0, 6.0), sample_time=0.004)
    assert ds.t[0] == 1.0 and ds.t.size == 1251 and np.allclose(np.diff(ds.t), 0.004)
    rate = lake_mod.read_channel(small.lake, "angular_velocity", small.log_id)
    np.testing.assert_allclose(ds.signals["y_inner"], np.interp(ds.t, rate["t"], rate["q"]))
    torque = lake_mod.read_channel(small.lake, "torque_setpoint", small.log_id)
    held = torque["tau_y"].to_numpy()[np.searchsorted(torque["t"].to_numpy(), ds.t, side="right") - 1]
    np.testing.assert_array_equal(ds.signals["u"], held)  # commands are held, never interpolated
    assert "r_inner" not in ds.signals and any("rates_setpoint" in w for w in ds.warnings)
    assert ds.gains_in_force["MC_PITCHRATE_P"] > 0 and "IMU_DGYRO_CUTOFF" in ds.gains_in_force


@needs_data
def test_a_coarse_channel_is_refused_with_the_profile_to_log_it(small):
    coarse = r"rates_setpoint.q_sp \(from vehicle_rates_setpoint\) is logged every 19.\d ms.*HIGH_RATE \(bit 16\)"
    with pytest.raises(DatasetError, match=coarse):
        extract(small, "pitch-attitude", "closed-loop-reference", window=(1.0, 6.0), sample_time=0.004)


@needs_data
def test_a_default_profile_log_cannot_tune_a_rate_loop(tmp_path):
    res = ingest_ulog(DATA / "pyulog_sample.ulg", tmp_path, aircraft_id="sample")
    with pytest.raises(DatasetError, match=r"SYSTEM_IDENTIFICATION \(bit 8\)"):
        extract(LakeLog(tmp_path, res.log_id), "pitch-attitude", "open-loop", window=(10.0, 60.0), sample_time=0.004)


def _synthetic(tmp_path, gap_at=None):
    t = np.arange(0.0, 10.0, 0.004)
    if gap_at is not None:
        t = t[(t < gap_at) | (t > gap_at + 0.2)]
    for group, cols in (("torque_setpoint", ("tau_y",)), ("angular_velocity", ("q",)), ("attitude", ("pitch",))):
        table = pa.table({"t": t, "timestamp_us": (t * 1e6).astype(np.int64), **{c: np.sin(t) for c in cols}})
        lake_mod.write_table(lake_mod.channel_path(tmp_path, group, "ac", "L1"), table)
    write_log_meta(
        tmp_path,
        LogMeta(log_id="L1", sha256="ab" * 32, aircraft_id="ac", format="ulog", source_path="L1.ulg"),
    )
    return LakeLog(tmp_path, "L1")


def test_gaps_are_reported_and_long_ones_refused(tmp_path):
    log = _synthetic(tmp_path, gap_at=5.0)
    ds = extract(log, "pitch-attitude", "open-loop", window=(1.0, 9.0), sample_time=0.004, gap_limit=0.5)
    assert len(ds.gaps) == 3 and all(abs(b - a - 0.208) < 1e-6 for _, a, b in ds.gaps)
    with pytest.raises(DatasetError, match=r"208 ms gap in torque_setpoint\.tau_y at 4\.996 s"):
        extract(log, "pitch-attitude", "open-loop", window=(1.0, 9.0), sample_time=0.004)
    clean = extract(log, "pitch-attitude", "open-loop", window=(1.0, 4.0), sample_time=0.004)
    assert clean.gaps == ()


def test_gains_in_force_follow_the_parameter_changes():
    meta = LogMeta(
        log_id="0123456789abcdef",
        sha256="ab" * 32,
        aircraft_id="x",
        format="ulog",
        source_path="x.ulg",
        start_timestamp_us=1_000_000,
        parameters={"MC_PITCHRATE_P": 0.15, "MC_ROLLRATE_P": 0.1},
        changed_parameters=[(3_000_000, "MC_PITCHRATE_P", 0.2)],
    )
    assert parameters_in_force(meta, 1.0) == {"MC_PITCHRATE_P": 0.15, "MC_ROLLRATE_P": 0.1}
    assert parameters_in_force(meta, 2.5) == {"MC_PITCHRATE_P": 0.2, "MC_ROLLRATE_P": 0.1}


def test_bad_requests(tmp_path):
    log = _synthetic(tmp_path)
    with pytest.raises(DatasetError, match="unknown loop 'pitch'"):
        extract(log, "pitch", "open-loop", window=(1, 2))
    with pytest.raises(DatasetError, match="unknown experiment kind"):
        extract(log, "pitch-attitude", "flight", window=(1, 2))
    with pytest.raises(DatasetError, match=r"no open-loop experiment found in log L1.*is rich"):
        extract(log, "pitch-attitude", "open-loop")
    with pytest.raises(DatasetError, match="does not cover the window"):
        extract(log, "pitch-attitude", "open-loop", window=(5.0, 20.0), sample_time=0.004)
    with pytest.raises(DatasetError, match="not in the lake"):
        extract(LakeLog(tmp_path, "nope"), "pitch-attitude", "open-loop", window=(1, 2))
    with pytest.raises(DatasetError, match=r"has no attitude_setpoint\.pitch_sp for the u of x-position"):
        extract(log, "x-position", "open-loop", window=(1, 2))
