"""Shared signal helpers for the tuning tests (simulation only, no I/O)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal


def prbs(n: int, hold: int, amplitude: float, seed: int) -> np.ndarray:
    """A ±amplitude random binary sequence held ``hold`` samples: coloured, like a test-bed PRBS."""
    rng = np.random.default_rng(seed)
    levels = rng.choice([-amplitude, amplitude], size=n // hold + 1)
    return np.repeat(levels, hold)[:n]


def simulate(sys: control.TransferFunction, u: np.ndarray) -> np.ndarray:
    """Zero-initial-state response of a SISO discrete TF to ``u``."""
    num = np.asarray(sys.num[0][0], float)
    den = np.asarray(sys.den[0][0], float)
    b = np.concatenate([np.zeros(len(den) - len(num)), num])
    return signal.lfilter(b / den[0], den / den[0], u)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


# --------------------------------------------------------------------------- the results store
# Every store test runs on SQLite and on the PostgreSQL server of this machine. Where the server
# cannot be reached the PostgreSQL cases skip, except when DDTUNE_REQUIRE_POSTGRES=1 (as .ci/run
# sets): then they fail.
POSTGRES_URL = __import__("os").environ.get(
    "DDTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def store_url(request, tmp_path):
    """A fresh, empty store URL: a SQLite file, or a PostgreSQL schema of its own (dropped afterwards)."""
    import os
    import uuid

    import sqlalchemy as sa

    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'store.db'}"
        return
    schema = f"t_{uuid.uuid4().hex[:12]}"
    admin = sa.create_engine(POSTGRES_URL)
    try:
        with admin.begin() as conn:
            conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    except sa.exc.OperationalError as exc:
        admin.dispose()
        if os.environ.get("DDTUNE_REQUIRE_POSTGRES") == "1":
            pytest.fail(f"PostgreSQL at {POSTGRES_URL} is required (DDTUNE_REQUIRE_POSTGRES=1) but unreachable: {exc}")
        pytest.skip(f"PostgreSQL at {POSTGRES_URL} is not reachable")
    sep = "&" if "?" in POSTGRES_URL else "?"
    yield f"{POSTGRES_URL}{sep}options=-csearch_path%3D{schema}"
    with admin.begin() as conn:
        conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
    admin.dispose()


def run_record(sha, gains=(), spec=None, status="recommended", metrics=None):
    """A pitch-attitude VRFT run on the open-loop window 5–65 s at 250 Hz: the store tests' usual run."""
    from store.writes import RunRecord

    return RunRecord(
        sha,
        "pitch-attitude",
        "open-loop",
        (5.0, 65.0),
        0.004,
        "vrft",
        {} if spec is None else spec,
        "0.1.0",
        status,
        gains=tuple(gains),
        metrics=metrics or {},
    )


# --------------------------------------------------------------------------- the shared real logs
# Tests of real files read them from ../shared/data. Where that folder is missing they skip, except
# when DDTUNE_REQUIRE_DATA=1 (as .ci/run sets): then they fail, as the PostgreSQL cases do.
SHARED_DATA = __import__("pathlib").Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data(kind: str):
    """``../shared/data/<kind>``, or a skip (a failure under DDTUNE_REQUIRE_DATA=1) when it is missing."""
    folder = SHARED_DATA / kind
    if not folder.is_dir():
        message = f"the shared test data are not at {folder}"
        if __import__("os").environ.get("DDTUNE_REQUIRE_DATA") == "1":
            pytest.fail(message + " (DDTUNE_REQUIRE_DATA=1)")
        pytest.skip(message, allow_module_level=True)
    return folder


# --------------------------------------------------------------------------- Prefect
@pytest.fixture(scope="session")
def prefect_harness():
    """One Prefect test harness for the session (it costs ≈ 11 s to start): flows run against it."""
    from prefect.testing.utilities import prefect_test_harness

    from flows import _prefect  # noqa: F401  (ddtune's Prefect defaults, before Prefect is imported)

    with prefect_test_harness(server_startup_timeout=120):
        yield


# the keys every run of `ddtune tune --json` / `ddtune demo --json` carries (README, JSON output)
RUN_KEYS = frozenset(
    {
        "run_id",
        "aircraft",
        "aircraft_name",
        "autopilot",
        "log_id",
        "loop",
        "kind",
        "method",
        "status",
        "reason",
        "gains",
        "previous",
        "certificate",
        "warnings",
        "wn",
    }
)


# --------------------------------------------------------------------------- the installed command
DDTUNE = __import__("pathlib").Path(__import__("sys").executable).with_name("ddtune")  # the console script


def ddtune(*args: str, home, timeout: float | None = 900):
    """Run the installed ``ddtune`` as a user does, with ``home`` as its home and the default store."""
    import os
    import subprocess

    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    return subprocess.run([str(DDTUNE), *map(str, args)], capture_output=True, text=True, env=env, timeout=timeout)


INTERRUPTED = "interrupted; nothing half-written, run it again to finish"


def interrupt_ddtune(args: list[str], home, after: float) -> tuple[int, str, str, float]:
    """Run ``ddtune`` in its own process group, send SIGINT after ``after`` s; (rc, stdout, stderr, seconds to exit)."""
    import os
    import signal
    import subprocess
    import time

    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    proc = subprocess.Popen(
        [str(DDTUNE), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True,
    )  # fmt: skip
    time.sleep(after)
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole foreground group
    out, err = proc.communicate(timeout=60)
    took = time.monotonic() - sent
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):  # nothing of the command left (Prefect's server included)
        os.killpg(proc.pid, 0)
    return proc.returncode, out, err, took


def home_store(home):
    import sqlalchemy as sa

    return sa.create_engine(f"sqlite:///{home / 'store.db'}")


@__import__("contextlib").contextmanager
def sqlite_locked(path, seconds: float = 30.0):
    """Another process holds the SQLite file's write lock (``BEGIN EXCLUSIVE``) in the block, at most ``seconds``."""
    import subprocess
    import sys

    holder = subprocess.Popen(
        [sys.executable, "-c", f"import sqlite3, time; c = sqlite3.connect({str(path)!r}, isolation_level=None); "
         f"c.execute('BEGIN EXCLUSIVE'); print('held', flush=True); time.sleep({seconds})"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        yield
    finally:
        holder.kill()
        holder.wait()


def consistent(home, store_url: str | None = None, lake=None) -> dict[str, int]:
    """The lake and the store agree: every stored log is whole in the lake, no dataset or run twice.

    The store is ``home``'s SQLite file unless ``store_url`` is given, the lake ``<home>/lake`` unless ``lake``.
    Every Parquet part in the lake reads (a hidden temporary may be left by a kill, never half a part).
    """
    import pyarrow.parquet as pq
    import sqlalchemy as sa

    lake = home / "lake" if lake is None else lake
    for part in lake.rglob("part-*.parquet") if lake.is_dir() else ():
        pq.read_metadata(part)
    engine = sa.create_engine(store_url) if store_url else home_store(home)
    try:
        if not sa.inspect(engine).has_table("log"):  # stopped while the store was being made: nothing stored
            return {"logs": 0, "dataset": 0, "tuning_run": 0}
        with engine.connect() as conn:
            logs = [r[0] for r in conn.execute(sa.text("SELECT log_id FROM log"))]

            def count(query: str) -> int:
                return conn.execute(sa.text(query)).scalar_one()

            distinct = "SELECT count(*) FROM (SELECT DISTINCT {} FROM {}) d"
            datasets = count(distinct.format("log_id, loop, kind, window_start, window_end", "dataset"))
            counts = {t: count(f"SELECT count(*) FROM {t}") for t in ("dataset", "tuning_run")}
            distinct_runs = count(distinct.format("dataset_id, spec_hash, code_version", "tuning_run"))
    finally:
        engine.dispose()
    for log_id in logs:
        assert (lake / "logs" / log_id / "meta.json").is_file(), f"store log {log_id} missing in the lake"
    assert counts["dataset"] == datasets and counts["tuning_run"] == distinct_runs
    return {"logs": len(logs), **counts}


# --------------------------------------------------------------------------- ArduCopter sweeps
SWEEP_FLOWN = {
    "ATC_RAT_PIT_P": 0.05, "ATC_RAT_PIT_I": 0.1, "ATC_RAT_PIT_D": 0.001, "ATC_ANG_PIT_P": 4.5, "SCHED_LOOP_RATE": 250,
}  # fmt: skip


def sweep_experiment(seed: int, where: str, amplitude: float | None = None, Ts: float = 0.004):
    """(plant, chirp, experiment): plant (6.5) flown by AC_PID (SWEEP_FLOWN) in closed loop, SYSTEMID's chirp
    at the mixer (``where="input"``, 0.05) or the rate target (``"reference"``, 0.5 rad/s), 0.2–40 Hz over
    70 s, gyro noise 0.003 rad/s fed back and a 0.005 torque disturbance."""
    from tuning import ardupilot, controllers, px4, simulation

    G = px4.thesis_pitch_plant(Ts)
    flown = (ardupilot.rate_family("pitch", SWEEP_FLOWN, Ts), [0.05, 0.1, 0.001])
    t = np.arange(17500) * Ts
    amplitude = amplitude if amplitude is not None else 0.05 if where == "input" else 0.5
    chirp, _ = ardupilot.systemid_waveform(t, amplitude, 0.2, 40.0, 5.0, 70.0, 2.0)
    rng = np.random.default_rng(seed)
    exp = simulation.closed_loop_experiment(
        G, flown, chirp, where=where, outer_plant=px4.integrator(Ts) * G, outer=(controllers.proportional(), [4.5]),
        outer_input="u", noise_inner=0.003 * rng.standard_normal(t.size),
        input_disturbance=0.005 * rng.standard_normal(t.size),
    )  # fmt: skip
    return G, chirp, exp


# --------------------------------------------------------------------------- scheduling
# pytest-xdist (--dist loadfile) hands out whole files in collection order: the longest first, so that
# no worker starts one of them when the others are nearly done (the suite's wall time is its longest
# worker's). Seconds each took in a full run on this 2-core machine, longest first.
_LONGEST_FILES = (
    "test_faults.py", "test_backfill.py", "test_real_stacks.py", "test_retune.py", "test_demo_cli.py",
    "test_testbed_logs.py", "test_new_user.py", "test_check.py", "test_serve.py", "test_ardupilot_logs.py",
    "test_flows.py", "test_fleet_flows.py", "test_cli.py", "test_fuzz_atheris.py", "test_ardupilot_cascade.py",
)  # fmt: skip


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(_LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order kept
