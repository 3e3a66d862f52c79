"""The Prefect flows on simulated logs: the same runs as the direct path, failures recorded, re-runs idempotent.

Every log is a simulated flight written as a ULog (and a mocap bag), as a user's would arrive.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import sqlalchemy as sa
from conftest import RUN_KEYS

from flows import work
from flows.config import Settings
from simulate.flight import SCENARIOS, simulate_flight
from simulate.logs import write_flight_ulog, write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

SCENARIO_KINDS = {
    "testbed-open-loop": ("pitch-attitude", "open-loop"),
    "inflight-torque": ("pitch-attitude", "closed-loop-input"),
    "inflight-rate-setpoint": ("pitch-attitude", "closed-loop-reference"),
    "position-open-loop": ("x-position", "open-loop"),
}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Four simulated flights (one per experiment kind, position with its mocap bag) and a hover without one."""
    root = tmp_path_factory.mktemp("fleet")
    for i, scenario in enumerate(SCENARIO_KINDS):
        write_scenario(scenario, root / "logs", seed=20 + i, sys_uuid=f"{0xF1EE7 + i:024x}")
    quiet = replace(SCENARIOS["inflight-torque"], amplitude=0.0)
    write_flight_ulog(simulate_flight(quiet, duration=10.0, seed=3), root / "logs" / "hover.ulg", sys_uuid="f" * 24)
    (root / "logs" / "broken.ulg").write_bytes(b"ULog\x01\x12\x35 and then nothing")
    return root


@pytest.fixture(scope="module")
def direct(fleet, tmp_path_factory):
    settings = Settings.resolve(home=str(tmp_path_factory.mktemp("direct")))
    return work.tune_paths([fleet / "logs"], settings)


@pytest.fixture(scope="module")
def flowed(fleet, tmp_path_factory, prefect_harness):
    from flows.tune_flow import tune_flow

    settings = Settings.resolve(home=str(tmp_path_factory.mktemp("flow")))
    args = ([str(fleet / "logs")], str(settings.home), str(settings.lake), settings.store_url)
    first = tune_flow(*args)
    runs_after_first = _count(settings, "tuning_run")
    second = tune_flow(*args)
    return settings, first, second, runs_after_first


def _count(settings, table):
    with settings.engine().connect() as conn:
        return conn.execute(sa.text(f"SELECT count(*) FROM {table}")).scalar_one()


def test_every_kind_is_recommended_with_the_direct_paths_gains(direct, flowed):
    _, first, _, _ = flowed
    for result in (direct, first):
        kinds = sorted((r["loop"], r["kind"]) for r in result["runs"])
        assert kinds == sorted(SCENARIO_KINDS.values()), result
        assert all(r["status"] == "recommended" and r["certificate"]["passed"] for r in result["runs"]), result
    by_kind = {(r["loop"], r["kind"]): r["gains"] for r in direct["runs"]}
    for r in first["runs"]:
        assert r["gains"] == pytest.approx(by_kind[(r["loop"], r["kind"])], rel=1e-12)  # the flow adds no numerics


def test_the_runs_carry_the_documented_keys(flowed):
    _, first, _, _ = flowed
    keys = RUN_KEYS
    for r in first["runs"]:
        assert keys <= set(r) and {"status", "passed", "margin", "delta"} <= set(r["certificate"])
        assert set(r["previous"]) == set(r["gains"]) and all(v is not None for v in r["previous"].values())


def test_failures_are_recorded_and_the_rest_go_on(direct, flowed):
    _, first, _, _ = flowed
    for result in (direct, first):
        reasons = {f.get("path", f.get("log_id", "")).split("/")[-1]: f["reason"] for f in result["failed"]}
        assert "not a ULog file" in reasons["broken.ulg"] or "pyulog" in reasons["broken.ulg"]
        assert any("no experiment found" in why for why in reasons.values()), reasons  # the hover


def test_tuning_the_same_logs_again_writes_no_new_run(flowed):
    settings, first, second, runs_after_first = flowed
    assert _count(settings, "tuning_run") == runs_after_first
    assert sorted(r["run_id"] for r in second["runs"]) == sorted(r["run_id"] for r in first["runs"])
    with settings.engine().connect() as conn:
        artefacts = conn.execute(sa.text("SELECT count(*) FROM run_artefact")).scalar_one()
    assert artefacts == runs_after_first


def test_a_transient_failure_is_retried_with_a_growing_delay_and_a_deterministic_one_is_not(prefect_harness):
    import time

    from flows._prefect import flow, task
    from flows.tasks import RETRY_TRANSIENT

    assert RETRY_TRANSIENT["retries"] == 3 and RETRY_TRANSIENT["retry_delay_seconds"](3) == [1, 2, 4]  # seconds
    calls: dict[str, list[float]] = {"locked": [], "corrupt": []}

    # the real options, delays shortened so the test takes under a second
    fast = {**RETRY_TRANSIENT, "retry_delay_seconds": [0.1, 0.2, 0.4], "retry_jitter_factor": None}

    @task(**fast)
    def store_locked_twice() -> str:
        calls["locked"].append(time.monotonic())
        if len(calls["locked"]) < 3:
            raise sa.exc.OperationalError("INSERT …", {}, Exception("database is locked"))
        return "stored"

    @task(**fast)
    def corrupt_file() -> None:
        calls["corrupt"].append(time.monotonic())
        raise ValueError("broken.ulg: not a ULog file")

    @flow
    def both() -> tuple[str, str]:
        first = store_locked_twice.submit().result()
        second = corrupt_file.submit()
        second.wait()
        return first, second.state.type.value

    assert both() == ("stored", "FAILED")
    gaps = [b - a for a, b in zip(calls["locked"], calls["locked"][1:], strict=False)]
    assert len(calls["locked"]) == 3 and gaps[1] > gaps[0] >= 0.1  # retried, and waited longer the second time
    assert len(calls["corrupt"]) == 1  # a corrupt file is the same file the next time: no retry
