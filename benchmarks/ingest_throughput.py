"""Ingest throughput: ULogs into the lake through the fast path and through pyulog, against pyulog's parse alone.

Reproduce: ``python benchmarks/ingest_throughput.py`` (about 5 minutes on 2 cores; ``--quick`` for
1-minute logs and a fleet of 10). Two logs, both ≥ 100 MB in the full run:

* ``large-message``: a simulated 10-minute in-flight log at 400 Hz (the thesis plant's dynamics
  resampled to 2.5 ms, 11 topics at full rate, records of 20–80 bytes, 143 MB);
* ``small-message``: five 250 Hz topics with 30–60 byte records for 32 minutes (the common
  shape of a real log's high-rate topics, ~43 bytes a message on disk, ~100 MB).

On each, each in a fresh process: pyulog's parse alone (``ULog(path)``, the floor any pyulog-based
ingest pays), ``ingest_ulog(decoder="pyulog")`` (the old path) and ``ingest_ulog(decoder="fast")``
(the fast path) end to end: parse, topic map, raw topics, Parquet, meta.json. Peak memory two
ways: the process's VmHWM less its VmRSS once the modules are imported, and as a user sees it —
the peak RSS of the whole ``ddtune ingest`` command less that of the same command on a
one-second log. Then the fast path's time split: sha256, framing (definitions, the data
section's framing and checks), decoding (copying the records into columns), Parquet writing (the
rest). Then a fleet of 50 one-minute logs with 1 and 2 processes. The figures to read are the
ratios, measured in the same run.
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import json, sys, time
kind, path, lake = sys.argv[1:4]

def status(key):
    return next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith(key)) / 1024

if kind == "parse":
    import contextlib, io
    from pyulog import ULog
else:
    from ingest import ingest_ulog
    import pyarrow.parquet, pyulog  # what ingest imports on its way
base = status("VmRSS")
t = time.perf_counter()
if kind == "parse":
    with contextlib.redirect_stdout(io.StringIO()):
        ULog(path)
else:
    ingest_ulog(path, lake, aircraft_id="bench", decoder=kind)
seconds = time.perf_counter() - t
# VmHWM belongs to this program's address space (ru_maxrss would carry the parent's over exec)
print(json.dumps({"seconds": seconds, "peak_mb": status("VmHWM") - base}))
"""

_SPLIT = """
import hashlib, json, sys, time
from ingest.ulog import file_sha256
from ingest.ulog_decode import FastULog
from ingest import ingest_ulog
path, lake = sys.argv[1:3]
t0 = time.perf_counter(); file_sha256(path)
t1 = time.perf_counter(); log = FastULog.read(path)
t2 = time.perf_counter()
for _ in log.iter_topics():
    pass
t3 = time.perf_counter(); ingest_ulog(path, lake, aircraft_id="bench", decoder="fast")
t4 = time.perf_counter()
split = {"sha256": t1 - t0, "framing": t2 - t1, "decoding": t3 - t2}
split["parquet and the rest"] = (t4 - t3) - sum(split.values())
print(json.dumps(split))
"""


def large_message_log(path: Path, minutes: float) -> Path:
    import control

    from simulate.flight import simulate_flight
    from simulate.logs import write_flight_ulog

    s = control.tf("s")
    # a continuous stand-in for plant (6.5) (DC gain 4.5, the 8.7 rad/s mode, 20 ms delay), at 2.5 ms
    continuous = 4.5 * 8.7**2 / (s**2 + 2 * 0.2 * 8.7 * s + 8.7**2) * 30 / (s + 30)
    plant = control.c2d(continuous, 0.0025, "zoh") * control.tf([1], [1, 0, 0, 0, 0, 0, 0, 0], 0.0025)
    flight = simulate_flight("inflight-torque", plant=plant, duration=60 * minutes - 4.0, seed=0)
    return write_flight_ulog(flight, path)


def small_message_log(path: Path, minutes: float) -> Path:
    """Five 250 Hz topics of 30–60 byte records (timestamps, a few floats, counters)."""
    from simulate.ulog_writer import Topic, write_ulog

    n = int(minutes * 60 * 250)
    ts = 1_000_000 + 4000 * np.arange(n, dtype=np.uint64)
    rng = np.random.default_rng(0)

    def f(*shape):
        return rng.normal(size=(n, *shape)).astype(np.float32)

    u64, fl = "uint64_t", "float"
    topics = [
        Topic(
            "sensor_gyro",
            [
                (u64, "timestamp"),
                (u64, "timestamp_sample"),
                (fl, "x"),
                (fl, "y"),
                (fl, "z"),
                (fl, "temperature"),
                ("uint32_t", "error_count"),
                ("uint8_t", "samples"),
            ],
            {
                "timestamp": ts,
                "timestamp_sample": ts - 50,
                "x": f(),
                "y": f(),
                "z": f(),
                "temperature": f(),
                "error_count": np.zeros(n),
                "samples": np.full(n, 4),
            },
        ),
        Topic(
            "sensor_accel",
            [
                (u64, "timestamp"),
                (u64, "timestamp_sample"),
                (fl, "x"),
                (fl, "y"),
                (fl, "z"),
                ("uint8_t", "clip_counter[3]"),
            ],
            {
                "timestamp": ts + 10,
                "timestamp_sample": ts - 40,
                "x": f(),
                "y": f(),
                "z": f(),
                "clip_counter": np.zeros((n, 3)),
            },
        ),
        Topic(
            "vehicle_angular_velocity",
            [(u64, "timestamp"), (u64, "timestamp_sample"), (fl, "xyz[3]")],
            {"timestamp": ts + 20, "timestamp_sample": ts - 50, "xyz": f(3)},
        ),
        Topic(
            "vehicle_attitude",
            [(u64, "timestamp"), (u64, "timestamp_sample"), (fl, "q[4]"), ("uint8_t", "quat_reset_counter")],
            {"timestamp": ts + 30, "timestamp_sample": ts - 50, "q": f(4), "quat_reset_counter": np.zeros(n)},
        ),
        Topic(
            "actuator_motors",
            [(u64, "timestamp"), (u64, "timestamp_sample"), ("uint16_t", "reversible_flags"), (fl, "control[8]")],
            {"timestamp": ts + 40, "timestamp_sample": ts - 50, "reversible_flags": np.zeros(n), "control": f(8)},
        ),
    ]
    return write_ulog(path, topics, info={"sys_name": "PX4", "sys_uuid": "00ddbe4c00000001"}, start_us=int(ts[0]))


_COMMAND = """
import atexit, os, sys

def report():  # the command's own peak: VmHWM of its address space since exec (ru_maxrss would carry
    # the benchmark's, inherited over fork and exec)
    hwm = next(line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM"))
    with open(os.environ["DDTUNE_BENCH_PEAK"], "w") as f:
        f.write(hwm)

atexit.register(report)
from flows.cli import main
sys.argv[0] = "ddtune"
main()
"""


def command_peak_mb(path: Path, home: Path) -> float:
    """Peak RSS of the whole ``ddtune ingest`` command on ``path``, as ``/usr/bin/time -v`` shows it."""
    peak = home.with_suffix(".peak")
    command = [sys.executable, "-c", _COMMAND, "--home", str(home), "ingest", str(path), "--aircraft", "bench"]
    subprocess.run(
        command, cwd=ROOT, stdout=subprocess.DEVNULL, check=True, env={**os.environ, "DDTUNE_BENCH_PEAK": str(peak)}
    )
    return int(peak.read_text()) / 1024  # kB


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

    ingest_ulog(args[0], args[1], decoder="fast")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1-minute logs and a fleet of 10")
    args = parser.parse_args()
    minutes, small_minutes, fleet = (1.0, 3.2, 10) if args.quick else (10.0, 32.0, 50)
    from importlib.metadata import version

    libraries = ", ".join(f"{name} {version(name)}" for name in ("numpy", "pyarrow", "pyulog"))
    print(f"Python {sys.version.split()[0]}, {libraries}; {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        one_second = small_message_log(root / "one-second.ulg", 1 / 60)
        baseline = command_peak_mb(one_second, root / "home-one-second")
        kb = one_second.stat().st_size / 1e3
        print(f"ddtune ingest of a one-second log ({kb:.0f} kB): peak RSS {baseline:.0f} MB")
        for name, make, m in (
            ("large-message", large_message_log, minutes),
            ("small-message", small_message_log, small_minutes),
        ):
            t = time.perf_counter()
            path = make(root / f"{name}.ulg", m)
            size_mb = path.stat().st_size / 1e6
            print(f"\n{name} log: {size_mb:.1f} MB, written in {time.perf_counter() - t:.1f} s")
            rows = {kind: measure(kind, path, root / f"lake-{name}-{kind}") for kind in ("parse", "pyulog", "fast")}
            parse = rows["parse"]
            print(f"{'step':<34}{'seconds':>9}{'MB/s':>8}{'peak MB':>9}{'× file':>8}{'speed ÷ parse':>15}")
            for label, kind in (
                ("pyulog parse alone", "parse"),
                ("ingest, old path (pyulog)", "pyulog"),
                ("ingest, fast path", "fast"),
            ):
                r = rows[kind]
                print(
                    f"{label:<34}{r['seconds']:>9.2f}{size_mb / r['seconds']:>8.1f}{r['peak_mb']:>9.0f}"
                    f"{r['peak_mb'] * 1.048576 / size_mb:>8.2f}{parse['seconds'] / r['seconds']:>15.2f}"
                )
            peak = command_peak_mb(path, root / f"home-{name}")
            above = peak - baseline
            print(
                f"as a user sees it: ddtune ingest peaks at {peak:.0f} MB, {above:.0f} MB above the one-second "
                f"log's = {above * 1.048576 / size_mb:.2f} × the file"
            )
            out = subprocess.run(
                [sys.executable, "-c", _SPLIT, str(path), str(root / f"split-{name}")],
                capture_output=True,
                text=True,
                check=True,
                cwd=ROOT,
            )
            split = json.loads(out.stdout.strip().splitlines()[-1])
            total = sum(split.values())
            print(
                "fast path's time: " + ", ".join(f"{k} {v:.2f} s ({100 * v / total:.0f} %)" for k, v in split.items())
            )

        from simulate.flight import simulate_flight
        from simulate.logs import write_flight_ulog

        logs = [
            write_flight_ulog(
                simulate_flight("inflight-torque", duration=56.0, seed=k), root / "fleet" / f"log{k:02d}.ulg"
            )
            for k in range(fleet)
        ]
        total_mb = sum(p.stat().st_size for p in logs) / 1e6
        cores = os.cpu_count() or 1
        timings = []
        for workers in (1, cores):
            t = time.perf_counter()
            with ProcessPoolExecutor(workers) as pool:
                list(pool.map(_ingest_one, [(str(p), str(root / f"fleet-{workers}")) for p in logs]))
            timings.append(time.perf_counter() - t)
        print(
            f"\nfleet of {fleet} one-minute logs ({total_mb:.0f} MB), fast path: "
            f"1 process {timings[0]:.1f} s ({total_mb / timings[0]:.1f} MB/s), "
            f"{cores} processes {timings[1]:.1f} s ({total_mb / timings[1]:.1f} MB/s), "
            f"speed-up {timings[0] / timings[1]:.2f}×"
        )


if __name__ == "__main__":
    main()
