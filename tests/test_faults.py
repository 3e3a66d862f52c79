"""Faults a fleet meets: kill −9 anywhere, the store's server gone mid-backfill, the lake's disk full."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DDTUNE, consistent, ddtune, sqlite_locked

from simulate.logs import write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

_DONE = {"logs": 2, "dataset": 2, "tuning_run": 2}  # the fleet below, finished: two flights tuned once each


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    """Two aircraft's input-excited flights and a file that is no log."""
    root = tmp_path_factory.mktemp("fleet")
    write_scenario("inflight-torque", root / "alpha", seed=31, duration=30.0, sys_uuid="a1" * 12)
    write_scenario("inflight-torque", root / "bravo", seed=32, duration=30.0, sys_uuid="b2" * 12)
    (root / "junk.ulg").write_bytes(b"not a log at all")
    return root


def _start(args: list[str], home: Path, store_url: str) -> subprocess.Popen:
    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    return subprocess.Popen(
        [str(DDTUNE), *args, "--store", store_url], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=env, start_new_session=True,
    )  # fmt: skip


def _finish(fleet: Path, home: Path, store_url: str) -> dict:
    out = ddtune("backfill", fleet, "--json", "--store", store_url, home=home)
    assert out.returncode == 1 and "Traceback" not in out.stderr, out.stderr  # 1: the junk file
    result = json.loads(out.stdout)
    assert [Path(f["path"]).name for f in result["failed"]] == ["junk.ulg"]
    return result


def test_kill_9_at_random_points_of_backfill_tune_and_retune_leaves_a_consistent_lake_and_store(
    fleet, store_url, tmp_path
):
    """12 kills per store back end at seeded random times, each command in turn; afterwards a backfill finishes.

    (Twelve, four per command, keep the suite inside its 20 minutes; the soak and the fuzzers kill harder.)"""
    home = tmp_path / "home"
    commands = (
        ["backfill", str(fleet), "--json"],
        ["tune", str(fleet / "alpha" / "inflight-torque.ulg")],
        ["retune", "--from", str(fleet), "--json"],
    )
    rng = np.random.default_rng(2026)
    finished = 0
    for point in range(12):
        proc = _start(commands[point % 3], home, store_url)
        try:
            proc.wait(timeout=rng.uniform(0.3, 7.0))  # start-up, hashing, ingest, tuning, store writes
            finished += 1  # it ended first: nothing to interrupt
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the machine lost power: no handler runs
            proc.wait(timeout=30)
        proc.communicate()
        state = consistent(home, store_url)  # every lake part reads, every stored log is whole, nothing twice
        assert state["logs"] <= 2 and state["tuning_run"] <= 2
    assert finished < 12  # most points interrupted something
    result = _finish(fleet, home, store_url)
    assert consistent(home, store_url) == _DONE
    assert len(result["runs"]) == 2 and {r["status"] for r in result["runs"]} == {"recommended"}
    again = _finish(fleet, home, store_url)  # and a further run has nothing left to do
    assert again["ingested"] == [] and consistent(home, store_url) == _DONE


# --------------------------------------------------------------------------- the store's server stopped
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def private_postgres():
    """A PostgreSQL cluster of the test's own (initdb, another port), so that stopping it harms no other test.

    Yields ``(url, stop, start)``. Run as the ``postgres`` user when the tests run as root (initdb refuses root).
    """
    initdb, pg_ctl = shutil.which("initdb"), shutil.which("pg_ctl")
    if not (initdb and pg_ctl):
        if os.environ.get("DDTUNE_REQUIRE_POSTGRES") == "1":
            pytest.fail("initdb and pg_ctl are required to make a private cluster (DDTUNE_REQUIRE_POSTGRES=1)")
        pytest.skip("no initdb/pg_ctl on this machine")
    as_user: list[str] = []
    root = Path(tempfile.mkdtemp(prefix="ddtune-pg-", dir="/tmp"))
    if os.geteuid() == 0:
        as_user = ["runuser", "-u", "postgres", "--"]
        shutil.chown(root, "postgres")
    root.chmod(0o755)
    data, port = root / "data", _free_port()
    run = {"check": True, "capture_output": True, "timeout": 120}
    subprocess.run([*as_user, initdb, "-D", str(data), "-A", "trust", "-U", "postgres", "--no-sync"], **run)
    options = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off"

    def start() -> None:
        log = str(root / "log")
        subprocess.run([*as_user, pg_ctl, "-D", str(data), "-o", options, "-l", log, "-w", "start"], **run)

    def stop() -> None:
        subprocess.run([*as_user, pg_ctl, "-D", str(data), "-m", "immediate", "-w", "stop"], **run)

    start()
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:{port}/postgres", stop, start
    finally:
        subprocess.run([*as_user, pg_ctl, "-D", str(data), "-m", "immediate", "stop"], capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def _wait_for_logs(url: str, proc: subprocess.Popen, deadline: float) -> None:
    """Until the store holds a log (the backfill is under way), the backfill ends, or the deadline."""
    import sqlalchemy as sa

    engine = sa.create_engine(url)
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with engine.connect() as conn:
                    if sa.inspect(conn).has_table("log") and conn.execute(sa.text("SELECT count(*) FROM log")).scalar():
                        return
            except sa.exc.OperationalError:
                pass
            time.sleep(0.2)
    finally:
        engine.dispose()


@pytest.mark.parametrize("outage", [2.0, 25.0], ids=["restarted-at-once", "down-past-the-retries"])
def test_the_store_server_stopped_mid_backfill(fleet, private_postgres, tmp_path, outage):
    """Stopped hard mid-backfill, back after ``outage`` s: a short outage is retried through; a long one fails the
    tasks it met with the reason, in one line each; nothing is half-written, and a later run finishes."""
    url, stop, start = private_postgres
    home = tmp_path / "home"
    proc = _start(["backfill", str(fleet), "--json"], home, url)
    _wait_for_logs(url, proc, time.monotonic() + 120)
    assert proc.poll() is None, "the backfill ended before the store could be stopped"
    stop()
    time.sleep(outage)
    start()
    out, err = proc.communicate(timeout=600)
    assert proc.returncode in (0, 1) and "Traceback" not in err, (out, err)
    result = json.loads(out)
    failed = {Path(f["path"]).name: f["reason"] for f in result["failed"] if "path" in f}
    if outage < 5:  # within the retries (1, 2, 4 s): everything but the junk file went through
        assert set(failed) == {"junk.ulg"} and consistent(home, url) == _DONE
    else:
        reasons = [f["reason"] for f in result["failed"] if not f.get("path", "").endswith("junk.ulg")]
        assert reasons and all("connect" in r.lower() or "server" in r.lower() for r in reasons), reasons
        consistent(home, url)
    _finish(fleet, home, url)
    assert consistent(home, url) == _DONE


def test_a_sqlite_store_locked_mid_backfill_past_the_busy_timeout(fleet, tmp_path, monkeypatch):
    """Another process holds the store's write lock for 40 s once the backfill has stored a log; with the busy
    timeout at 0.2 s the tasks give up after their retries and are listed with "database is locked", nothing is
    half-written, and a backfill after the lock is gone finishes the work."""
    monkeypatch.setenv("DDTUNE_SQLITE_BUSY_TIMEOUT", "0.2")
    home = tmp_path / "home"
    url = f"sqlite:///{home / 'store.db'}"
    home.mkdir()
    proc = _start(["backfill", str(fleet), "--json"], home, url)
    _wait_for_logs(url, proc, time.monotonic() + 120)
    assert proc.poll() is None, "the backfill ended before the store could be locked"
    with sqlite_locked(home / "store.db", 40):
        out, err = proc.communicate(timeout=600)
    assert proc.returncode in (0, 1) and "Traceback" not in err, (out, err)
    result = json.loads(out)
    reasons = [f["reason"] for f in result["failed"] if not f.get("path", "").endswith("junk.ulg")]
    assert reasons and all("locked" in r for r in reasons), reasons
    consistent(home, url)
    _finish(fleet, home, url)
    assert consistent(home, url) == _DONE


# --------------------------------------------------------------------------- the lake's disk full
def _ingest(log: Path, home: Path, lake: Path):
    return ddtune("ingest", log, "--lake", lake, "--json", home=home)


def _no_trace_of(lake: Path, home: Path) -> None:
    assert [p for p in lake.rglob("*") if p.is_file()] == []  # no part, no meta.json, no temporary
    rows = ddtune("sql", "SELECT (SELECT count(*) FROM log) AS logs, (SELECT count(*) FROM quarantine) AS q",
                  "--json", home=home)  # fmt: skip
    assert json.loads(rows.stdout) == [{"logs": 0, "q": 0}]  # not registered, and the file is not blamed


def _tmpfs(where: Path, size: str) -> bool:
    where.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode == 0  # fmt: skip


def test_a_full_disk_while_the_lake_is_written_keeps_nothing_of_the_log(fleet, tmp_path):
    """A tmpfs too small for the log's lake files (mounting needs root: skipped without)."""
    lake, home, log = tmp_path / "small", tmp_path / "home", fleet / "alpha" / "inflight-torque.ulg"
    if not _tmpfs(lake, "400k"):
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        out = _ingest(log, home, lake)
        assert out.returncode == 1 and "Traceback" not in out.stderr, out.stderr
        (reason,) = [f["reason"] for f in json.loads(out.stdout)["failed"]]
        assert reason.startswith(f"cannot write {lake}/") and ": No space left on device; nothing of the log" in reason
        assert reason.endswith("not registered: free space (or fix the lake) and run again")
        _no_trace_of(lake, home)
    finally:
        subprocess.run(["umount", str(lake)], check=True)
    out = _ingest(log, home, lake)  # room again (the folder on the test's disk): the same command finishes
    assert out.returncode == 0 and json.loads(out.stdout)["ingested"][0]["log_id"]
    assert consistent(home, lake=lake)["logs"] == 1


@pytest.mark.parametrize("failing", ["a part", "meta.json"])
def test_no_space_at_any_write_keeps_nothing_of_the_log(fleet, tmp_path, monkeypatch, failing):
    """ENOSPC injected at the commit of a Parquet part, or of the meta.json written after all of them."""
    from flows.cli import main
    from ingest import lake as lake_io

    commit, calls = lake_io._commit, []

    def full(tmp: str, path) -> None:
        calls.append(path.name)
        if (failing == "meta.json") == (path.name == "meta.json") and len(calls) >= 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        commit(tmp, path)

    monkeypatch.setattr(lake_io, "_commit", full)
    lake, home = tmp_path / "lake", tmp_path / "home"
    assert main(["ingest", str(fleet / "bravo" / "inflight-torque.ulg"), "--lake", str(lake), "--home", str(home)]) == 1
    assert calls.count("part-0.parquet") >= 2  # parts were finished before the failure: they went too
    _no_trace_of(lake, home)
