"""Fleet benchmark: ``ddtune backfill`` of N simulated logs as a whole process, against the same work without Prefect.

For each N (``--sizes``) a folder of N input-excited flights (mixed durations, 12–30 s, distinct
aircraft) is backfilled into a fresh home with 1 and with ``--workers`` threads; the baseline run
alongside is ``ddtune tune DIR`` on the same folder in another fresh home — the same ingest, survey
and tune of every log in one process, no Prefect — so ``÷ direct`` is what orchestration costs
(Prefect's temporary API, a task run per log and per dataset). It prints seconds, logs/s, CPU
utilisation (user + system over wall, children included), peak RSS of the ddtune process, the
share of a one-worker backfill's wall time that is orchestration (1 − direct ÷ backfill: the
rest is ingest and tuning, which the direct run does too), and the exponent of cost against N
fitted on log–log (1.0: linear).

Reproduce:  python benchmarks/backfill_scaling.py [--sizes 10 100 400] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DDTUNE = Path(sys.executable).with_name("ddtune")


def _fleet(root: Path, n: int) -> Path:
    from simulate.logs import write_scenario

    folder = root / f"fleet-{n}"
    for k in range(n):
        duration = 12.0 + 18.0 * (k % 4) / 3  # 12, 18, 24, 30 s
        write_scenario("inflight-torque", folder / f"ac{k:03d}", seed=1000 + k, duration=duration,
                       sys_uuid=f"{k:024x}")  # fmt: skip
    return folder


def _measure(cmd: list[str], home: Path) -> tuple[float, float, float]:
    """(wall s, CPU utilisation of the command and its children, peak RSS MB of the ddtune process)."""
    env = {**os.environ, "DDTUNE_HOME": str(home)}
    env.pop("DDTUNE_STORE_URL", None)
    t0 = time.perf_counter()
    out = subprocess.run(["/usr/bin/time", "-f", "%M %U %S", *cmd], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak_kb, user, system = out.stderr.strip().splitlines()[-1].split()
    return wall, (float(user) + float(system)) / wall, int(peak_kb) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 400])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp())
    print(__doc__.split("\n\n")[0])
    print(f"\n{'logs':>5} {'command':<32} {'seconds':>8} {'logs/s':>7} {'CPU':>5} {'peak MB':>8} {'÷ direct':>9}"
          f" {'orchestration':>14}")  # fmt: skip
    walls: dict[str, list[float]] = {}
    for n in args.sizes:
        folder = _fleet(root, n)
        direct = _measure([str(DDTUNE), "tune", str(folder)], root / f"d{n}")
        rows = [("ddtune tune DIR (direct)", direct)]
        for workers in sorted({1, args.workers}):
            cmd = [str(DDTUNE), "backfill", str(folder), "--workers", str(workers)]
            rows.append((f"ddtune backfill DIR --workers {workers}", _measure(cmd, root / f"b{n}-{workers}")))
        for label, (wall, cpu, peak) in rows:
            walls.setdefault(label, []).append(wall)
            share = f"{1 - direct[0] / wall:14.1%}" if label.endswith("--workers 1") else ""
            row = f"{n:>5} {label:<32} {wall:8.1f} {n / wall:7.2f} {cpu:5.0%} {peak:8.0f} {wall / direct[0]:9.2f}"
            print(row + share, flush=True)
    if len(args.sizes) > 1:
        print("\ncost ∝ N^k, fitted on log–log:")
        for label, ws in walls.items():
            k = np.polyfit(np.log(args.sizes), np.log(ws), 1)[0]
            print(f"  {label:<32} k = {k:.2f}")


if __name__ == "__main__":
    main()
