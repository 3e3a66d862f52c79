"""Ingest throughput: a large high-rate ULog into the lake against pyulog's parse alone, and a fleet on all cores.

Reproduce: ``python benchmarks/ingest_throughput.py`` (about 3 minutes on 2 cores; ``--quick`` for a
1-minute log and a fleet of 10). It simulates a 10-minute in-flight log at 400 Hz (the thesis
plant's dynamics resampled to 2.5 ms, every topic at full rate, ≥ 100 MB), then measures, each in
a fresh process so that peak memory (VmHWM) is that step's alone:

* pyulog's parse of the file (``ULog(path)``), the floor any ULog ingest pays;
* ``ingest.ingest_ulog`` of the same file into an empty lake (parse, topic map, raw topics,
  Parquet writes, meta.json).

The figures are the ratios ingest / parse-alone of time and of peak memory, measured in the same
run. Then a fleet of 50 one-minute logs is ingested serially and with one process per core.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import control

from simulate.flight import simulate_flight
from simulate.logs import write_flight_ulog

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import json, sys, time
kind, path, lake = sys.argv[1:4]
t = time.perf_counter()
if kind == "parse":
    import contextlib, io
    from pyulog import ULog
    with contextlib.redirect_stdout(io.StringIO()):
        ULog(path)
else:
    from ingest import ingest_ulog
    ingest_ulog(path, lake)
seconds = time.perf_counter() - t
# VmHWM belongs to this program's address space (ru_maxrss would carry the parent's over exec)
hwm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM"))
print(json.dumps({"seconds": seconds, "peak_mb": hwm / 1024}))
"""


def plant_400hz() -> control.TransferFunction:
    """A continuous stand-in for plant (6.5) (DC gain 4.5, the 8.7 rad/s mode, 20 ms delay), at 2.5 ms."""
    s = control.tf("s")
    continuous = 4.5 * 8.7**2 / (s**2 + 2 * 0.2 * 8.7 * s + 8.7**2) * 30 / (s + 30)
    G = control.c2d(continuous, 0.0025, "zoh")
    return G * control.tf([1], [1, 0, 0, 0, 0, 0, 0, 0], 0.0025)  # 8 samples of delay


def measure(kind: str, path: Path, lake: Path) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, kind, str(path), str(lake)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _ingest_one(args: tuple[str, str]) -> None:
    from ingest import ingest_ulog

    ingest_ulog(args[0], args[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 1-minute log and a fleet of 10")
    args = parser.parse_args()
    minutes, fleet = (1.0, 10) if args.quick else (10.0, 50)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t = time.perf_counter()
        flight = simulate_flight("inflight-torque", plant=plant_400hz(), duration=60 * minutes - 4.0, seed=0)
        big = write_flight_ulog(flight, root / "big.ulg")
        made = time.perf_counter() - t
        size_mb = big.stat().st_size / 1e6
        print(f"simulated and wrote a {minutes:g}-minute 400 Hz log: {size_mb:.1f} MB in {made:.1f} s")
        parse = measure("parse", big, root / "unused")
        ingest = measure("ingest", big, root / "lake")
        print(f"{'step':<24}{'seconds':>10}{'MB/s':>10}{'peak MB':>10}")
        for name, m in (("pyulog parse alone", parse), ("ingest_ulog", ingest)):
            print(f"{name:<24}{m['seconds']:>10.2f}{size_mb / m['seconds']:>10.1f}{m['peak_mb']:>10.0f}")
        print(
            f"ratio ingest / parse-alone: time {ingest['seconds'] / parse['seconds']:.2f}, "
            f"peak memory {ingest['peak_mb'] / parse['peak_mb']:.2f}"
        )

        logs = []
        for k in range(fleet):
            f = simulate_flight("inflight-torque", duration=56.0, seed=k)
            logs.append(write_flight_ulog(f, root / "fleet" / f"log{k:02d}.ulg"))
        total_mb = sum(p.stat().st_size for p in logs) / 1e6
        t = time.perf_counter()
        for p in logs:
            _ingest_one((str(p), str(root / "serial")))
        serial = time.perf_counter() - t
        cores = os.cpu_count() or 1
        t = time.perf_counter()
        with ProcessPoolExecutor(cores) as pool:
            list(pool.map(_ingest_one, [(str(p), str(root / "parallel")) for p in logs]))
        parallel = time.perf_counter() - t
        print(
            f"fleet of {fleet} one-minute logs ({total_mb:.0f} MB): "
            f"serial {serial:.1f} s ({total_mb / serial:.1f} MB/s), "
            f"{cores} processes {parallel:.1f} s ({total_mb / parallel:.1f} MB/s), speed-up {serial / parallel:.2f}×"
        )


if __name__ == "__main__":
    main()
