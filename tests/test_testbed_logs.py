"""The thesis's test bed (section 6.1.1) through files and the installed command: every held-out log is certified.

Plant (6.5) on a test bed, controllers off, a PRBS pitching moment for 60 s at 250 Hz, PX4's
IMU_DGYRO_CUTOFF 30 Hz; the logs are experiment from their first sample (no rest before the
PRBS, so the record starts mid-response), with gyro noise 0.005–0.02 rad/s and PRBS holds of 1–5
samples. Each goes simulate → ULog → ``ddtune tune`` → store, and the gains are judged on the true plant.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import ddtune

from simulate.flight import SCENARIOS, simulate_flight
from simulate.logs import write_flight_ulog
from tuning import controllers, px4, validate

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

TS = 0.004
PLANT = px4.thesis_pitch_plant(TS)
FLOWN = controllers.px4_rate(TS, d_filter=30.0)
THESIS_SPEC = """
[[experiment]]
loop = "pitch-attitude"
kind = "open-loop"
[experiment.tuning]
inner.reference = { wn = 56.0, zeta = 0.33, delay = 0.02 }
outer.reference = { wn = 45.0, zeta = 0.52, delay = 0.02, pole = 45.0 }
"""
# (seed, PRBS hold in samples, gyro noise in rad/s): ten logs over the settings a user's rig may have
LOGS = [(100 + k, 1 + k % 5, (0.005, 0.01, 0.02)[k % 3]) for k in range(10)]


def _write_logs(folder: Path, logs) -> None:
    folder.mkdir(parents=True)
    for seed, hold, noise in logs:
        scenario = replace(SCENARIOS["testbed-open-loop"], hold=hold * TS)
        flight = simulate_flight(scenario, seed=seed, gyro_noise=noise, lead=0.0)
        write_flight_ulog(flight, folder / f"testbed-{seed}.ulg", sys_uuid=f"{0xBED0000 + seed:024x}")


def _tune(tmp_path: Path, folder: Path, *args: str, exit_code: int = 0) -> dict:
    out = ddtune("tune", folder, "--json", *args, home=tmp_path / "home")
    assert out.returncode == exit_code, out.stderr + out.stdout
    return json.loads(out.stdout)


def _stable_on_the_true_plant(gains: dict) -> bool:
    theta = [gains["MC_PITCHRATE_P"], gains["MC_PITCHRATE_I"], gains["MC_PITCHRATE_D"]]
    Ti, To = validate.cascade_closed_loop(
        PLANT, px4.integrator(TS), FLOWN, theta, controllers.proportional(), [gains["MC_PITCH_P"]]
    )
    return validate.is_stable(Ti) and validate.is_stable(To)


@pytest.fixture(scope="module")
def thesis_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("testbed")
    _write_logs(root / "logs", LOGS)
    (root / "thesis.toml").write_text(THESIS_SPEC, encoding="utf-8")
    return _tune(root, root / "logs", "--spec", str(root / "thesis.toml"))


def test_the_thesis_models_are_certified_on_every_log_and_only_px4s_range_stops_them(thesis_runs):
    """The thesis's models ask MC_PITCH_P ≈ 13.9 of this plant, above PX4's @max 12: "out of range",
    with both certificates passed and that the only reason. (Before: 12 of 12 "rejected" — a
    closed-loop pole at |z| = 1 of a model whose slow zero sat at 1.0001.)"""
    runs = thesis_runs["runs"]
    assert thesis_runs["failed"] == [] and len(runs) == len(LOGS)
    for run in runs:
        assert run["certificate"]["passed"], run["reason"]
        assert run["status"] == "out of range", run["reason"]
        assert run["reason"].startswith("MC_PITCH_P = 1") and "[0, 12]" in run["reason"]
        assert "MC_PITCHRATE" not in run["reason"].split(":")[0]
        assert _stable_on_the_true_plant(run["gains"])
        assert 13.5 < run["gains"]["MC_PITCH_P"] < 14.5 and 0.063 < run["gains"]["MC_PITCHRATE_P"] < 0.066


def test_the_defaults_recommend_every_log_inside_px4s_ranges(tmp_path):
    """The automatic certified-bandwidth search on the ten logs (it tunes ~10 times per log)."""
    _write_logs(tmp_path / "logs", LOGS)
    result = _tune(tmp_path, tmp_path / "logs")
    assert result["failed"] == [] and len(result["runs"]) == len(LOGS)
    for run in result["runs"]:
        assert run["status"] == "recommended", run["reason"]
        assert _stable_on_the_true_plant(run["gains"])
        assert run["gains"]["MC_PITCH_P"] <= 12.0 and run["gains"]["MC_PITCHRATE_P"] >= 0.01


def test_a_reference_too_fast_for_the_plant_is_never_recommended(tmp_path):
    """ω_n = 300 rad/s asks what plant (6.5) cannot give: the run is not recommended, and says why."""
    _write_logs(tmp_path / "logs", LOGS[:2])
    spec = tmp_path / "fast.toml"
    spec.write_text(THESIS_SPEC.replace("wn = 56.0", "wn = 300.0"), encoding="utf-8")
    result = _tune(tmp_path, tmp_path / "logs", "--spec", str(spec))  # rejected runs are answers, exit 0
    assert len(result["runs"]) == 2 and result["failed"] == []
    for entry in result["runs"]:
        assert entry["status"] == "rejected" and "destabilises the plant model" in entry["reason"]


def test_gains_slower_than_those_flown_are_kept_current_with_the_figures(tmp_path):
    """A spec's slow reference model (ω_n 16 rad/s) on a test-bed log: certified, but the tuned loop crosses
    over at under a third of the flown loop's 42 rad/s — below even the half that a flown loop short of
    margin allows — so "keep current", with both loops' figures and what the data reach; export refuses it."""
    _write_logs(tmp_path / "logs", LOGS[:1])
    spec = tmp_path / "slow.toml"
    spec.write_text(
        '[[experiment]]\nloop = "pitch-attitude"\nkind = "open-loop"\n[experiment.tuning]\n'
        "inner.reference = { wn = 16.0, zeta = 0.7 }\n",
        encoding="utf-8",
    )
    (run,) = _tune(tmp_path, tmp_path / "logs", "--spec", str(spec))["runs"]
    assert run["status"] == "keep current" and run["certificate"]["passed"]
    assert "the tuned loop crosses over at 0.3" in run["reason"] and "(needs 0.5 ×)" in run["reason"]
    assert "flown 42 rad/s, 34°, 2.8 dB" in run["reason"] and "excite up to" in run["reason"]
    assert run["scorecard"]["cause"] == "slower" and run["scorecard"]["flown"]["crossover"] > 40.0
    refused = ddtune("export", run["run_id"], "--out", tmp_path / "x.params", home=tmp_path / "home")
    assert refused.returncode != 0 and "keep current" in refused.stderr


def test_when_the_search_finds_nothing_the_reason_names_the_slowest_verdict_and_what_to_change(tmp_path):
    """The automatic search told to look only at 120–150 rad/s, past what plant (6.5) and these data
    certify (≈ 57 rad/s): the failure says what the gate said at the slowest ω_n tried, and what to change."""
    _write_logs(tmp_path / "logs", LOGS[:1])
    spec = tmp_path / "fast.toml"
    spec.write_text(
        '[[experiment]]\nloop = "pitch-attitude"\n[experiment.tuning]\n'
        'inner.reference = { wn = "auto", zeta = 0.5, bounds = [120.0, 150.0] }\n',
        encoding="utf-8",
    )
    result = _tune(tmp_path, tmp_path / "logs", "--spec", str(spec), exit_code=1)
    (failure,) = result["failed"]
    assert result["runs"] == [] and failure["loop"] == "pitch-attitude"
    reason = failure["reason"]
    assert "no ω_n in 120–150 rad/s" in reason and "at the slowest tried, ω_n = 120 rad/s" in reason
    assert "What would change it:" in reason and "in a spec" in reason
