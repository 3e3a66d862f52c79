"""`ddtune backfill` through the installed command: each file once, duplicates and bad files listed, resumable."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import sqlalchemy as sa
from conftest import DDTUNE, consistent, ddtune, home_store

from simulate.logs import write_scenario

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    """Two aircraft's input-excited flights, one copied under another name, a cut-off log, a file that is no log."""
    root = tmp_path_factory.mktemp("fleet")
    write_scenario("inflight-torque", root / "alpha" / "2026-06-01", seed=21, duration=30.0, sys_uuid="a1" * 12)
    write_scenario("inflight-torque", root / "bravo" / "2026-06-02", seed=22, duration=30.0, sys_uuid="b2" * 12)
    first = root / "alpha" / "2026-06-01" / "inflight-torque.ulg"
    (root / "alpha" / "again").mkdir()
    shutil.copy(first, root / "alpha" / "again" / "same-bytes.ulg")
    (root / "bravo" / "cut.ulg").write_bytes(first.read_bytes()[:6000])  # a battery died: the header and no data
    (root / "bravo" / "junk.ulg").write_bytes(b"not a log at all")
    return root


def _backfill(fleet: Path, home: Path, *options: str) -> tuple[int, dict]:
    out = ddtune("backfill", fleet, "--json", *options, home=home)
    assert "Traceback" not in out.stderr, out.stderr
    return out.returncode, json.loads(out.stdout)


_CONTENTS = {  # the rows that say what a backfill did, without row ids and times: exact contents to compare
    "log": "SELECT sha256, log_id, aircraft_id, format, start_utc, quality FROM log ORDER BY 1",
    "dataset": "SELECT l.sha256, d.loop, d.kind, d.window_start, d.window_end, d.sample_time"
    " FROM dataset d JOIN log l ON d.log_id = l.id ORDER BY 1, 2",
    "run": "SELECT l.sha256, r.method, r.status, r.reason, r.spec_hash FROM tuning_run r"
    " JOIN dataset d ON r.dataset_id = d.id JOIN log l ON d.log_id = l.id ORDER BY 1",
    "gain": "SELECT l.sha256, g.loop, g.parameter, g.value, g.log_value FROM gain g"
    " JOIN tuning_run r ON g.run_id = r.id JOIN dataset d ON r.dataset_id = d.id JOIN log l ON d.log_id = l.id"
    " ORDER BY 1, 2, 3",
    "quarantine": "SELECT path, sha256, error, resolved_at IS NULL FROM quarantine ORDER BY 1",
}


def store_contents(home: Path) -> dict[str, list[tuple]]:
    engine = home_store(home)
    with engine.connect() as conn:
        rows = {name: [tuple(r) for r in conn.execute(sa.text(q))] for name, q in _CONTENTS.items()}
    engine.dispose()
    return rows


@pytest.fixture(scope="module")
def threaded(fleet, tmp_path_factory) -> tuple[Path, int, dict]:
    """The fleet backfilled once on the default engine (threads): (home, exit code, JSON)."""
    home = tmp_path_factory.mktemp("threaded") / "home"
    return (home, *_backfill(fleet, home))


def test_a_fleet_folder_is_ingested_once_tuned_and_a_second_run_does_nothing_new(fleet, threaded):
    home, rc, first = threaded
    assert rc == 1  # some files failed: the exit code says so, the flow went on
    assert sorted(Path(d["path"]).relative_to(fleet).as_posix() for d in first["ingested"]) == [
        "alpha/2026-06-01/inflight-torque.ulg",
        "bravo/2026-06-02/inflight-torque.ulg",
        "bravo/cut.ulg",
    ]
    assert first["duplicates"] == [
        {
            "path": str(fleet / "alpha" / "again" / "same-bytes.ulg"),
            "same_as": str(fleet / "alpha" / "2026-06-01" / "inflight-torque.ulg"),
            "log_id": first["ingested"][0]["log_id"],
        }
    ]
    reasons = {Path(f.get("path") or f["log_id"]).name: f["reason"] for f in first["failed"]}
    assert "not a ULog file" in reasons["junk.ulg"]
    cut = next(d["log_id"] for d in first["ingested"] if d["path"].endswith("cut.ulg"))
    assert reasons[cut].startswith("no experiment found")  # ingested (quality-flagged), nothing to tune
    assert [r["status"] for r in first["runs"]] == ["recommended", "recommended"]
    assert {r["aircraft"] for r in first["runs"]} == {"uuid-" + "a1" * 12, "uuid-" + "b2" * 12}
    engine = home_store(home)
    with engine.connect() as conn:  # the bad file is quarantined with its reason
        quarantined = conn.execute(sa.text("SELECT path, error FROM quarantine")).all()
    engine.dispose()
    assert [Path(p).name for p, _ in quarantined] == ["junk.ulg"] and "not a ULog" in quarantined[0][1]
    assert consistent(home) == {"logs": 3, "dataset": 2, "tuning_run": 2}
    before = store_contents(home)
    assert len(before["gain"]) == 10 and [row[2] for row in before["run"]] == ["recommended"] * 2

    rc, second = _backfill(fleet, home, "--workers", "1")
    assert rc == 1 and second["ingested"] == [] and len(second["skipped"]) == 3
    assert second["duplicates"] == first["duplicates"]
    assert [r["run_id"] for r in second["runs"]] == [r["run_id"] for r in first["runs"]]  # the stored runs
    assert [r["gains"] for r in second["runs"]] == [r["gains"] for r in first["runs"]]
    assert store_contents(home) == before  # nothing new written, nothing changed
    text = ddtune("backfill", fleet, home=home)  # what the README shows
    assert text.stdout.splitlines()[:2] == [
        f"backfill {fleet}: 0 ingested, 3 already in the lake, 1 duplicates, 2 failed; 2 runs",
        "  duplicate: alpha/again/same-bytes.ulg has the bytes of alpha/2026-06-01/inflight-torque.ulg",
    ]
    assert "junk.ulg: not tuned: not a ULog file" in text.stderr and "Traceback" not in text.stderr
    assert "INFO" not in text.stderr and "prefect" not in text.stderr.lower()  # Prefect and Dask kept quiet


def test_a_backfill_killed_anywhere_finishes_on_the_next_run_with_nothing_twice(fleet, tmp_path):
    home = tmp_path / "home"
    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    for after in (3.0, 6.0):  # Prefect starting or ingesting; tuning (a whole backfill takes ≈ 10 s)
        proc = subprocess.Popen(
            [str(DDTUNE), "backfill", str(fleet), "--json", "--processes", "2"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True,
        )  # fmt: skip
        time.sleep(after)
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the machine lost power: no handler runs
        except ProcessLookupError:  # it finished first: nothing to interrupt
            pass
        proc.wait(timeout=30)
        for part in (home / "lake").rglob("part-*.parquet"):  # a hidden temporary may be left, never half a part
            pq.read_metadata(part)
        if (home / "store.db").exists():
            consistent(home)
    rc, result = _backfill(fleet, home)
    assert rc == 1  # the junk file
    assert len(result["ingested"]) + len(result["skipped"]) == 3 and len(result["duplicates"]) == 1
    assert [r["status"] for r in result["runs"]] == ["recommended", "recommended"]
    assert consistent(home) == {"logs": 3, "dataset": 2, "tuning_run": 2}


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--workers", "0"), "--workers 0: must be at least 1"),
        (("--dask-local", "0"), "--dask-local 0: must be at least 1 worker"),
        (("--workers", "2", "--processes", "2"), "not allowed with argument"),
        (("--dask-address", "tcp://127.0.0.1:1"), "--dask-address tcp://127.0.0.1:1: no Dask scheduler answers"),
        (("--dask-address", "somewhere"), "--dask-address somewhere: give the scheduler as tcp://HOST:PORT"),
    ],
)
def test_engine_options_that_cannot_run_say_why(fleet, tmp_path, options, message):
    out = ddtune("backfill", fleet, *options, home=tmp_path / "home")
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_a_missing_folder_is_one_line(tmp_path):
    out = ddtune("backfill", tmp_path / "nowhere", home=tmp_path / "home")
    assert out.returncode == 2 and "nowhere: not a folder" in out.stderr and "Traceback" not in out.stderr


def test_the_tasks_run_on_a_local_dask_cluster_with_the_same_store_contents(fleet, threaded, tmp_path):
    pytest.importorskip("prefect_dask", reason="the Dask path needs ddtune[dask] (the test extras install it)")
    rc, result = _backfill(fleet, tmp_path / "home", "--dask-local", "2")
    assert rc == 1 and len(result["ingested"]) == 3 and len(result["duplicates"]) == 1
    dask, threads = store_contents(tmp_path / "home"), store_contents(threaded[0])
    gains = dask.pop("gain"), threads.pop("gain")
    assert dask == threads  # every log, dataset, run and quarantine row
    # the gains to 1e-6: BLAS in another process may sum in another order (seen: 1.4e-9 relative apart)
    assert [g[:3] for g in gains[0]] == [g[:3] for g in gains[1]]
    assert [g[3:] for g in gains[0]] == [pytest.approx(g[3:], rel=1e-6) for g in gains[1]]


@pytest.fixture(scope="module")
def bucket(fleet):
    """The fleet folder uploaded to ``s3://fleet/logs`` on a local S3 server (moto), the AWS variables set to it."""
    pytest.importorskip("s3fs", reason="object storage needs ddtune[s3] (the test extras install it)")
    moto_server = pytest.importorskip("moto.server", reason="the S3 server of the tests is moto's (test extras)")
    import s3fs

    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    with pytest.MonkeyPatch.context() as mp:
        for name, value in (("AWS_ENDPOINT_URL", f"http://{host}:{port}"), ("AWS_ACCESS_KEY_ID", "test"),
                            ("AWS_SECRET_ACCESS_KEY", "test"), ("AWS_DEFAULT_REGION", "us-east-1")):  # fmt: skip
            mp.setenv(name, value)
        fs = s3fs.S3FileSystem(client_kwargs={"endpoint_url": f"http://{host}:{port}"})
        fs.mkdir("fleet")
        for path in sorted(p for p in fleet.rglob("*") if p.is_file()):
            fs.put_file(str(path), f"fleet/logs/{path.relative_to(fleet).as_posix()}")
        yield fs
    server.stop()


def test_a_fleet_in_object_storage_gives_the_store_a_local_folder_gives(fleet, threaded, bucket, tmp_path):
    home = tmp_path / "home"
    rc, result = _backfill("s3://fleet/logs", home)
    assert rc == 1 and "Traceback" not in json.dumps(result)
    assert sorted(d["path"] for d in result["ingested"]) == [
        "s3://fleet/logs/alpha/2026-06-01/inflight-torque.ulg",
        "s3://fleet/logs/bravo/2026-06-02/inflight-torque.ulg",
        "s3://fleet/logs/bravo/cut.ulg",
    ]
    assert [(d["path"], d["same_as"]) for d in result["duplicates"]] == [
        ("s3://fleet/logs/alpha/again/same-bytes.ulg", "s3://fleet/logs/alpha/2026-06-01/inflight-torque.ulg")
    ]
    assert "s3://fleet/logs/bravo/junk.ulg" in {f.get("path") for f in result["failed"]}
    remote, local = store_contents(home), store_contents(threaded[0])
    mirror = home / "mirror" / "s3" / "fleet" / "logs"  # the store names the mirrored copy the readers read

    def relative(rows: list[tuple], root: Path) -> list[tuple]:  # (path, sha256, error, open) under root
        return [(Path(p).relative_to(root), sha, error.replace(str(root), ""), *rest) for p, sha, error, *rest in rows]

    assert relative(remote.pop("quarantine"), mirror) == relative(local.pop("quarantine"), fleet)
    assert remote == local  # every log, dataset, run and gain
    fetched = {p: p.stat().st_mtime_ns for p in mirror.rglob("*.ulg")}
    rc, again = _backfill("s3://fleet/logs", home)
    assert rc == 1 and again["ingested"] == [] and len(again["skipped"]) == 3
    assert {p: p.stat().st_mtime_ns for p in mirror.rglob("*.ulg")} == fetched  # nothing downloaded again
    text = ddtune("backfill", "s3://fleet/logs", home=home)
    assert text.stdout.splitlines()[1] == (
        "  duplicate: alpha/again/same-bytes.ulg has the bytes of alpha/2026-06-01/inflight-torque.ulg"
    )
    out = ddtune("retune", "--from", "s3://fleet/logs/", "--json", home=home)  # the nightly job reads it too
    retuned = json.loads(out.stdout)
    assert out.returncode == 1 and retuned["ingested"] == [] and retuned["runs"] == []  # the backfill tuned all
    assert len(retuned["watermarks"]) == 2 and len(retuned["left"]) == 3


def test_a_lake_in_object_storage_holds_what_a_local_lake_holds(fleet, threaded, bucket, tmp_path):
    """``--lake s3://fleet/lake``: the objects a local lake has as files, the same store, queried from there."""
    home, lake = tmp_path / "home", "s3://fleet/lake"
    rc, result = _backfill(fleet, home, "--lake", lake)
    assert rc == 1 and len(result["ingested"]) == 3 and len(result["runs"]) == len(threaded[2]["runs"])
    assert store_contents(home) == store_contents(threaded[0])  # every log, dataset, run, gain and quarantine row
    local_lake = threaded[0] / "lake"
    local = sorted(p.relative_to(local_lake).as_posix() for p in local_lake.rglob("*") if p.is_file())

    def objects() -> list[str]:  # what the bucket holds now (written by other processes: no cached listing)
        bucket.invalidate_cache()
        return sorted(p.removeprefix("fleet/lake/") for p in bucket.find("fleet/lake"))

    remote = objects()
    assert remote == local and any(p.startswith("raw/") for p in remote)  # no temporary object, nothing missing
    for log_id in (d["log_id"] for d in result["ingested"]):
        assert f"logs/{log_id}/meta.json" in remote  # every log the store has is whole in the lake
    assert [f.name for f in Path(tempfile.gettempdir()).glob(".part-*.tmp")] == []  # uploads leave no local copy
    query = "SELECT aircraft_id, count(*) AS n, round(sum(q), 9) AS q FROM angular_velocity GROUP BY 1 ORDER BY 1"
    remote_rows = json.loads(ddtune("sql", query, "--json", "--lake", lake, home=home).stdout)
    assert remote_rows == json.loads(ddtune("sql", query, "--json", home=threaded[0]).stdout) and len(remote_rows) == 2
    refused = ddtune("sql", "SELECT * FROM read_parquet('s3://fleet/logs/**/*.parquet')", "--lake", lake, home=home)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr  # the bucket beyond the lake: refused
    assert refused.stderr.strip() == (
        "ddtune sql: s3://fleet/logs/**/*.parquet is outside the lake: only s3://fleet/lake can be read"
    )
    before = store_contents(home)
    rc, again = _backfill(fleet, home, "--lake", lake)
    assert rc == 1 and again["ingested"] == [] and len(again["skipped"]) == 3  # read from the lake in the bucket
    assert [r["run_id"] for r in again["runs"]] == [r["run_id"] for r in result["runs"]]  # the stored runs
    assert store_contents(home) == before and objects() == remote  # nothing written again
    out = ddtune("ingest", fleet / "bravo" / "cut.ulg", "--lake", "s3://no-such-bucket/lake", home=home)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        "ddtune ingest: --lake s3://no-such-bucket/lake: no such bucket 'no-such-bucket', "
        "or not one the credentials in use can see"
    )


def test_a_bucket_that_is_not_there_is_one_line(bucket, tmp_path):
    out = ddtune("backfill", "s3://no-such-bucket/logs", home=tmp_path / "home")
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert out.stderr.strip().endswith("s3://no-such-bucket/logs: no such folder (backfill takes the fleet's log "
                                       "folder or URL; ddtune tune takes files)")  # fmt: skip


def test_object_storage_without_credentials_is_one_line(tmp_path, monkeypatch):
    pytest.importorskip("s3fs", reason="object storage needs ddtune[s3] (the test extras install it)")
    for name in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN", "AWS_PROFILE", "AWS_ENDPOINT_URL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("AWS_EC2_METADATA_DISABLED", "true")  # no instance to ask either
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", str(tmp_path / "none"))
    monkeypatch.setenv("AWS_CONFIG_FILE", str(tmp_path / "none"))
    out = ddtune("backfill", "s3://fleet/logs", home=tmp_path / "home")
    assert out.returncode == 2 and "Traceback" not in out.stderr and "unexpected" not in out.stderr, out.stderr
    assert "s3://fleet/logs: cannot list it (NoCredentialsError" in out.stderr
