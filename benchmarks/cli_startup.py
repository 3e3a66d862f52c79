"""Start-up benchmark: what the ddtune command costs before it does anything, against `python -c pass`.

Measures, in one run, the median wall time of ``python -c pass`` (the baseline), ``ddtune
--version``, ``ddtune --help`` and ``ddtune gains`` on an empty store, and the CLI's overhead on
an ingest: ``ddtune ingest LOG`` in a fresh process (its store created beforehand, untimed: the
first use of a store runs its migrations once) against ``ingest.ingest_ulog`` in-process on the
same log (the largest of ../shared/data/ulog, or a simulated one), each into a fresh lake. Then
a simulated 60 s input-excited flight: ``ddtune tune`` the first time (the baseline of the next
line), again unchanged (the stored runs returned), and ``ddtune gains`` on that store.

Reproduce:  python benchmarks/cli_startup.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DDTUNE = Path(sys.executable).with_name("ddtune")
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ulog"


def _wall(cmd: list[str], repeat: int, env_home: Path) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=False, capture_output=True, env={"DDTUNE_HOME": str(env_home), "PATH": ""})
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    home = Path(tempfile.mkdtemp())
    base = _wall([sys.executable, "-c", "pass"], args.repeat, home)
    rows = [("python -c pass", base)]
    for label, cmd in (
        ("ddtune --version", [str(DDTUNE), "--version"]),
        ("ddtune --help", [str(DDTUNE), "--help"]),
        ("ddtune gains (empty store)", [str(DDTUNE), "gains"]),
    ):
        rows.append((label, _wall(cmd, args.repeat, home)))
    logs = sorted(SHARED.glob("*.ulg"), key=lambda p: p.stat().st_size) if SHARED.is_dir() else []
    if logs:
        log = logs[-1]
    else:
        from simulate.logs import write_scenario

        log = write_scenario("inflight-torque", home / "sim", seed=0).ulog
    from ingest import ingest_ulog

    cli, inproc = [], []
    for i in range(args.repeat):
        env = {"DDTUNE_HOME": str(home / f"h{i}"), "PATH": ""}
        subprocess.run([str(DDTUNE), "store", "upgrade"], check=True, capture_output=True, env=env)  # first use
        t0 = time.perf_counter()
        subprocess.run(
            [str(DDTUNE), "ingest", str(log), "--aircraft", "bench", "--lake", str(home / f"cli{i}")],
            check=False,
            capture_output=True,
            env={"DDTUNE_HOME": str(home / f"h{i}"), "PATH": ""},
        )
        cli.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ingest_ulog(log, home / f"lib{i}", aircraft_id="bench")
        inproc.append(time.perf_counter() - t0)
    print(__doc__.split("\n\n")[0])
    print(f"\nmedian of {args.repeat} runs; log {log.name} ({log.stat().st_size / 1e6:.1f} MB)\n")
    print(f"{'command':<36} {'seconds':>8} {'− baseline':>11}")
    for label, t in rows:
        print(f"{label:<36} {t:8.3f} {t - base:11.3f}")
    c, p = statistics.median(cli), statistics.median(inproc)
    print(f"{'ddtune ingest LOG (new process)':<36} {c:8.3f}")
    print(f"{'ingest_ulog(LOG) in-process':<36} {p:8.3f}")
    print(f"\nCLI overhead on the ingest: {c - p:.3f} s (the process start, imports and the store's registration)")
    from simulate.logs import write_scenario

    flight = write_scenario("inflight-torque", home / "tuned", seed=0).ulog
    env = {"DDTUNE_HOME": str(home / "tuned-home"), "PATH": ""}
    t0 = time.perf_counter()
    subprocess.run([str(DDTUNE), "tune", str(flight)], check=True, capture_output=True, env=env)
    first = time.perf_counter() - t0
    again = _wall([str(DDTUNE), "tune", str(flight)], args.repeat, home / "tuned-home")
    gains = _wall([str(DDTUNE), "gains", "--status", "all"], args.repeat, home / "tuned-home")
    print(f"\n{'ddtune tune LOG (first time)':<36} {first:8.3f}")
    print(f"{'ddtune tune LOG (unchanged)':<36} {again:8.3f}   {again / first:.3f} × the first")
    print(f"{'ddtune gains (the run stored)':<36} {gains:8.3f}")


if __name__ == "__main__":
    main()
