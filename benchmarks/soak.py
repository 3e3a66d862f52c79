"""Soak: a fleet backfill, nightly-style retunes and analysts' queries at once on one store, bounded in time.

For each store back end (``--stores``): N simulated flights (``--logs``, default 500; 12–30 s each,
20 aircraft, 5 % corrupt: random bytes or a flipped magic) are backfilled by one ``ddtune backfill``
while, until it ends or ``--minutes`` pass (default 15), ``ddtune retune --from INCOMING`` runs in a
loop (a new flight lands in INCOMING before each) and an analyst loop runs ``ddtune gains`` and a
``ddtune sql`` join over the store and the lake. Everything goes through the installed command, as
users run it. Reported: runs stored per second (a flight ingested, tuned, certified and
stored), retunes done, query latency percentiles, errors (a command's exit other than 0, or 1
with only the corrupt inputs failed), the quarantine (each corrupt input once), and the
backfill's RSS with its children sampled every 5 s from 30 s on, by minute and per phase (the
backfill ingests every file, then tunes: each phase's level is to be flat, the last third's median
against the first third's). The baseline alongside: the same backfill of the first ``--alone``
logs with nothing else running, and the analyst queries on an idle store; the ratios say what the
concurrent load costs.

Reproduce:  python benchmarks/soak.py [--minutes 15] [--logs 500] [--stores sqlite postgresql]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

DDTUNE = Path(sys.executable).with_name("ddtune")
POSTGRES = os.environ.get("DDTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
QUERIES = (
    ["gains", "--json"],
    ["sql", "SELECT l.aircraft_id, count(*) AS n, max(v.q) AS q FROM angular_velocity v "
            "JOIN log l ON l.log_id = v.log_id GROUP BY 1 ORDER BY 1", "--json"],
)  # fmt: skip
AIRCRAFT = 20


def _fleet(folder: Path, n: int, first_seed: int = 5000, first_day: int = 0) -> list[Path]:
    """N flights of AIRCRAFT aircraft (a day apart each, from ``first_day``), every twentieth file corrupt; the
    corrupt paths."""
    from simulate.logs import write_scenario

    corrupt, rng = [], np.random.default_rng(first_seed)
    for k in range(n):
        where = folder / f"ac{k % AIRCRAFT:02d}" / f"flight{k:04d}"
        if k % 20 == 19:
            where.mkdir(parents=True, exist_ok=True)
            path = where / "inflight-torque.ulg"
            if k % 40 == 19:
                path.write_bytes(rng.bytes(20_000))  # SD-card garbage
            else:  # bit rot in the magic: a log no reader takes
                write_scenario("inflight-torque", where, seed=first_seed + k, duration=12.0)
                data = bytearray(path.read_bytes())
                data[0] ^= 0x20
                path.write_bytes(bytes(data))
            corrupt.append(path)
            continue
        start = datetime(2026, 1, 1, tzinfo=UTC) + timedelta(days=first_day + k // AIRCRAFT)
        write_scenario("inflight-torque", where, seed=first_seed + k, duration=12.0 + 18.0 * (k % 4) / 3,
                       sys_uuid=f"{k % AIRCRAFT:024x}", start_utc=start)  # fmt: skip
    return corrupt


def _env(home: Path) -> dict[str, str]:
    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    return env


def _run(args: list[str], home: Path, store: str) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    out = subprocess.run([str(DDTUNE), *args, "--store", store], env=_env(home), capture_output=True, text=True)
    return out.returncode, out.stdout, time.perf_counter() - t0


def _rss_mb(pid: int) -> tuple[float, float]:
    """(RSS of a process and its children, Prefect's local API among them; of the process alone), from /proc."""
    total, own, todo = 0, 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as f:
                kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))
            total, own = total + kb, own + (kb if p == pid else 0)
            with open(f"/proc/{p}/task/{p}/children") as f:
                todo += [int(c) for c in f.read().split()]
        except (OSError, StopIteration):
            continue
    return total / 1024, own / 1024


def _store_url(kind: str, home: Path) -> tuple[str, object]:
    """(a fresh store URL of the back end, its clean-up)."""
    if kind == "sqlite":
        home.mkdir(parents=True, exist_ok=True)  # a store URL given: its folder is not made for it
        return f"sqlite:///{home / 'store.db'}", lambda: None
    import sqlalchemy as sa

    schema, admin = f"soak_{uuid.uuid4().hex[:10]}", sa.create_engine(POSTGRES)
    with admin.begin() as conn:
        conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))

    def drop() -> None:
        with admin.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()

    sep = "&" if "?" in POSTGRES else "?"
    return f"{POSTGRES}{sep}options=-csearch_path%3D{schema}", drop


def _count(store: str, table: str) -> int:
    return _scalar(store, f"SELECT count(*) FROM {table}")


# the backfill's flights start in 2026, the retunes' from day 1 000 on: a run of a flight before this is the backfill's
SPARE_START = datetime(2026, 1, 1, tzinfo=UTC) + timedelta(days=1_000)
BACKFILL_RUNS = ("SELECT count(*) FROM tuning_run r JOIN dataset d ON d.id = r.dataset_id "
                 "JOIN log l ON l.id = d.log_id WHERE l.start_utc < :cut")  # fmt: skip


def _scalar(store: str, sql: str, **params) -> int:
    """One count from the store, ``params`` bound; 0 while its tables do not exist yet."""
    import sqlalchemy as sa

    query = sa.text(sql).bindparams(**params)  # each value's type (a datetime: DateTime) is the dialect's to render
    engine = sa.create_engine(store)
    try:
        with engine.connect() as conn:
            return conn.execute(query).scalar_one()
    except sa.exc.SQLAlchemyError:
        return 0
    finally:
        engine.dispose()


def _flatness(samples: list[tuple[float, float]]) -> str:
    """The last third's median RSS against the first third's, of one phase's (seconds, MB) samples."""
    if len(samples) < 6:
        return f"{len(samples)} samples: too few to tell"
    third = len(samples) // 3
    first, last = np.median([m for _, m in samples[:third]]), np.median([m for _, m in samples[-third:]])
    span, peak = samples[-1][0] - samples[0][0], max(m for _, m in samples)
    return f"{first:.0f} → {last:.0f} MB over {span:.0f} s (ratio {last / first:.2f}), max {peak:.0f}"


def _percentiles(values: list[float]) -> str:
    if not values:
        return "–"
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return f"{p50:.2f} / {p90:.2f} / {p99:.2f} s"


def _alone(fleet: Path, n: int, kind: str, root: Path) -> tuple[float, list[float]]:
    """(runs stored per second by a backfill of the first n logs alone, analyst latencies on that idle store)."""
    sample = root / f"alone-{kind}"
    for path in sorted(fleet.rglob("*.ulg"))[:n]:
        target = sample / path.relative_to(fleet)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, target)
    home = root / f"home-alone-{kind}"
    store, drop = _store_url(kind, home)
    try:
        _, _, seconds = _run(["backfill", str(sample), "--json"], home, store)
        runs = _count(store, "tuning_run")
        latencies = [_run(q, home, store)[2] for _ in range(3) for q in QUERIES]
    finally:
        drop()
    return runs / seconds, latencies


def soak(kind: str, fleet: Path, corrupt: list[Path], spare: list[Path], minutes: float, root: Path) -> dict:
    home, incoming = root / f"home-{kind}", root / f"incoming-{kind}"
    incoming.mkdir()
    store, drop = _store_url(kind, home)
    deadline = time.monotonic() + 60 * minutes
    errors: list[str] = []
    latencies: list[float] = []
    retunes: list[float] = []
    rss: list[tuple[float, float, float, bool]] = []  # (seconds in, MB with its children, MB alone, tuning yet)
    backfill = subprocess.Popen([str(DDTUNE), "backfill", str(fleet), "--json", "--store", store], env=_env(home),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    t0 = time.perf_counter()

    def sample() -> None:
        time.sleep(30)  # after start-up (Prefect's local API, the first tasks): the level a worker holds
        tuning = False  # it ingests every file first, then tunes: two levels, each to be flat
        while backfill.poll() is None:
            tuning = tuning or _scalar(store, BACKFILL_RUNS, cut=SPARE_START) > 0
            rss.append((time.perf_counter() - t0, *_rss_mb(backfill.pid), tuning))
            time.sleep(5)

    def retune_loop() -> None:
        for k, path in enumerate(spare):
            if backfill.poll() is not None or time.monotonic() > deadline:
                return
            shutil.copy(path, incoming / f"new{k:03d}.ulg")
            code, out, seconds = _run(["retune", "--from", str(incoming), "--json"], home, store)
            retunes.append(seconds)
            try:
                result = json.loads(out)
            except ValueError:
                result = {"error": f"not JSON: {out[-300:]!r}"}
            if code != 0:  # exit 1 with only the listed inputs failed is still a retune that failed them
                errors.append(f"retune exit {code}: {result.get('error') or result.get('failed')}"[:600])

    def analyst_loop() -> None:
        while _count(store, "log") == 0 and backfill.poll() is None:  # the lake's views exist from the first log
            time.sleep(1)
        while backfill.poll() is None and time.monotonic() < deadline:
            for query in QUERIES:
                code, out, seconds = _run(query, home, store)
                latencies.append(seconds)
                if code != 0:
                    errors.append(f"{query[0]} exit {code}: {out[-300:]}")

    threads = [threading.Thread(target=f, daemon=True) for f in (sample, retune_loop, analyst_loop)]
    for t in threads:
        t.start()
    while backfill.poll() is None and time.monotonic() < deadline:
        time.sleep(1)
    finished = backfill.poll() is not None
    if not finished:
        backfill.send_signal(2)  # Ctrl-C: the backfill stops at once, nothing half-written (re-run to finish)
    out, _ = backfill.communicate(timeout=120)
    wall = time.perf_counter() - t0
    for t in threads:
        t.join(timeout=300)
    if finished:
        result = json.loads(out) if out.strip() else {"error": "no output"}
        failed = sorted(Path(f["path"]) for f in result.get("failed", []) if "path" in f)
        if backfill.returncode != 1 or failed != sorted(corrupt):
            errors.append(f"backfill exit {backfill.returncode}: {result.get('error') or f'{len(failed)} failed'}")
    logs, runs, quarantined = _count(store, "log"), _count(store, "tuning_run"), _count(store, "quarantine")
    drop()
    return {
        "store": kind, "finished": finished, "wall": wall, "logs": logs, "runs": runs, "runs_per_s": runs / wall,
        "quarantine": quarantined, "retunes": retunes, "latencies": latencies, "errors": errors,
        "rss": rss,
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=15.0)
    parser.add_argument("--logs", type=int, default=500)
    parser.add_argument("--alone", type=int, default=20, help="logs of the baseline backfill run alone")
    parser.add_argument("--stores", nargs="+", default=["sqlite", "postgresql"], choices=["sqlite", "postgresql"])
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="ddtune-soak-"))
    print(__doc__.split("\n\n")[0])
    t0 = time.perf_counter()
    fleet = root / "fleet"
    corrupt = _fleet(fleet, args.logs)
    spare_folder = root / "spare"
    # the flights that land in INCOMING, one per retune: later than the backfill's, so each is tuned
    _fleet(spare_folder, AIRCRAFT, first_seed=90_000, first_day=1_000)
    spare = [p for p in sorted(spare_folder.rglob("*.ulg")) if p.read_bytes()[:4] == b"ULog"]
    print(f"{args.logs} flights ({len(corrupt)} corrupt) simulated in {time.perf_counter() - t0:.0f} s; "
          f"soak of at most {args.minutes:g} min per store\n")  # fmt: skip
    for kind in args.stores:
        alone_rate, alone_latency = _alone(fleet, args.alone, kind, root)
        r = soak(kind, fleet, corrupt, spare, args.minutes, root)
        quarantine_ok = r["quarantine"] == len(corrupt) if r["finished"] else r["quarantine"] <= len(corrupt)
        ratio = r["runs_per_s"] / alone_rate if alone_rate else float("nan")
        print(f"[{kind}] {'finished' if r['finished'] else 'stopped at the deadline'} after {r['wall']:.0f} s: "
              f"{r['logs']} logs ingested, {r['runs']} tuned and stored (the backfill's and the retunes'): "
              f"{r['runs_per_s']:.2f} runs/s (the backfill of {args.alone} logs alone: {alone_rate:.2f} runs/s; "
              f"ratio {ratio:.2f})")
        print(f"  retunes: {len(r['retunes'])} done, {_percentiles(r['retunes'])} (p50 / p90 / p99)")
        ratio = np.median(r["latencies"]) / np.median(alone_latency) if r["latencies"] else float("nan")
        print(f"  analyst queries: {len(r['latencies'])}, {_percentiles(r['latencies'])}; idle store "
              f"{_percentiles(alone_latency)}; median ratio {ratio:.2f}")
        print(f"  quarantine: {r['quarantine']} rows for {len(corrupt)} corrupt files "
              f"({'each once' if quarantine_ok else 'MISMATCH'})")
        for phase, tuning in (("ingesting", False), ("tuning", True)):
            print(f"  backfill RSS while {phase} (from 30 s on), with its children: "
                  f"{_flatness([(t, mb) for t, mb, _, k in r['rss'] if k == tuning])}; its own process: "
                  f"{_flatness([(t, mb) for t, _, mb, k in r['rss'] if k == tuning])}")  # fmt: skip
        by_minute: dict[int, list[tuple[float, float]]] = {}
        for t, mb, own, _ in r["rss"]:
            by_minute.setdefault(int(t // 60), []).append((mb, own))
        print("  RSS by minute, MB with its children (its own process): " + " ".join(
            f"{np.median([m for m, _ in v]):.0f} ({np.median([o for _, o in v]):.0f})"
            for _, v in sorted(by_minute.items())))  # fmt: skip
        print(f"  errors: {len(r['errors'])}" + "".join(f"\n    {e}" for e in r["errors"][:10]) + "\n")  # fmt: skip
    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
