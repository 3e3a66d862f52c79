"""`ddtune serve` against a local Prefect server it starts itself: the schedule registered, a triggered backfill run."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest
from conftest import DDTUNE, consistent

from simulate.logs import write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

PREFECT = DDTUNE.with_name("prefect")


def _wait_for_line(proc: subprocess.Popen, pattern: str, timeout: float) -> re.Match:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            pytest.fail(f"ddtune serve exited with {proc.returncode}: {proc.stderr.read()[-2000:]}")
        if found := re.search(pattern, line):
            return found
    pytest.fail(f"ddtune serve printed no line matching {pattern!r} within {timeout} s")


def test_serve_starts_a_server_registers_both_deployments_and_a_triggered_backfill_completes(tmp_path):
    incoming = tmp_path / "incoming"
    write_scenario("inflight-torque", incoming / "day1", seed=51, duration=30.0, sys_uuid="e5" * 12)
    env = {**os.environ, "DDTUNE_HOME": str(tmp_path / "home"), "PREFECT_HOME": str(tmp_path / "prefect")}
    for key in ("DDTUNE_STORE_URL", "PREFECT_API_URL"):
        env.pop(key, None)
    serve = subprocess.Popen(
        [str(DDTUNE), "serve", "--from", str(incoming), "--cron", "30 2 * * *"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
    )  # fmt: skip
    try:
        url = _wait_for_line(serve, r"at (http://127\.0\.0\.1:\d+/api)", timeout=180).group(1)
        client = {**env, "PREFECT_API_URL": url}
        run = subprocess.run(
            [str(PREFECT), "deployment", "run", "ddtune-backfill/backfill", "--watch"],
            capture_output=True, text=True, env=client, timeout=300,
        )  # fmt: skip
        assert run.returncode == 0 and "Completed" in run.stdout, run.stdout[-2000:] + run.stderr[-2000:]
        inspect = subprocess.run(
            [str(PREFECT), "deployment", "inspect", "ddtune-retune/retune", "--output", "json"],
            capture_output=True, text=True, env=client, timeout=60,
        )  # fmt: skip
        deployment = json.loads(inspect.stdout)
        assert [s["schedule"]["cron"] for s in deployment["schedules"]] == ["30 2 * * *"]
        assert deployment["parameters"]["source"] == str(incoming)
        assert consistent(tmp_path / "home") == {"logs": 1, "dataset": 1, "tuning_run": 1}
    finally:
        os.killpg(serve.pid, signal.SIGTERM)
        serve.wait(timeout=60)
    with pytest.raises(OSError):  # the server it started went with it
        urllib.request.urlopen(f"{url}/health", timeout=2)
    assert "Traceback" not in serve.stderr.read()


def test_serve_without_a_source_says_what_to_give(tmp_path):
    out = subprocess.run(
        [str(DDTUNE), "serve"], capture_output=True, text=True, timeout=60,
        env={**os.environ, "DDTUNE_HOME": str(tmp_path / "home")},
    )  # fmt: skip
    assert out.returncode == 2 and "--from DIR, or [retune] source in" in out.stderr


def test_the_prefect_yaml_deploys_both_flows_to_a_work_pool(tmp_path):
    from flows.server import start_local_server, stop_children

    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PREFECT_HOME": str(tmp_path / "prefect"), "DDTUNE_CHECKOUT": str(repo),
           "DDTUNE_FLEET_DIR": str(tmp_path / "incoming"), "DDTUNE_HOME": str(tmp_path / "home"),
           "DDTUNE_STORE_URL": f"sqlite:///{tmp_path / 'home' / 'store.db'}"}  # fmt: skip
    env["PREFECT_API_URL"] = start_local_server(env=env)  # its database under this test's PREFECT_HOME
    try:

        def prefect(*args: str) -> subprocess.CompletedProcess:
            return subprocess.run([str(PREFECT), "--no-prompt", *args], capture_output=True, text=True, env=env,
                                  cwd=repo, timeout=180)  # fmt: skip

        assert prefect("work-pool", "create", "ddtune", "--type", "process").returncode == 0
        deployed = prefect("deploy", "--all", "--prefect-file", str(repo / "prefect.yaml"))
        assert deployed.returncode == 0, deployed.stdout[-3000:] + deployed.stderr[-3000:]
        inspect = prefect("deployment", "inspect", "ddtune-retune/retune", "--output", "json")
        retune = json.loads(inspect.stdout)
        assert retune["work_pool_name"] == "ddtune" and retune["parameters"]["source"] == str(tmp_path / "incoming")
        assert [s["schedule"]["cron"] for s in retune["schedules"]] == ["0 3 * * *"]
        assert "ddtune-backfill/backfill" in prefect("deployment", "ls").stdout
    finally:
        stop_children()
