"""End-to-end benchmark: one ``ddtune tune`` of a 60 s, 250 Hz in-flight log as a whole process.

Times, median of ``--repeat`` runs each in a fresh home (so every run ingests, finds the
experiment and tunes): ``ddtune tune LOG --spec`` (the thesis's models given; also in a home whose
store exists, a user's usual case: the first run of all creates the store), ``ddtune tune LOG``
(the automatic bandwidth search), and the same command again on an unchanged log (the stored runs
returned). The baseline run alongside is ``python -c "import control, pyulog"``: the libraries
every tune loads before it computes anything, so ``− floor`` is what ddtune itself costs.

Reproduce:  python benchmarks/tune_end_to_end.py [--repeat N]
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
SPEC = """
[[experiment]]
loop = "pitch-attitude"
kind = "closed-loop-input"
[experiment.tuning]
inner.reference = { wn = 56.0, zeta = 0.33 }
outer.reference = { wn = 45.0, zeta = 0.52, pole = 45.0 }
"""


def _seconds(cmd: list[str], home: Path | None = None) -> float:
    env = {"PATH": "", **({"DDTUNE_HOME": str(home)} if home else {})}
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp())
    from simulate.logs import write_scenario

    log = write_scenario("inflight-torque", root / "sim", seed=0).ulog
    spec = root / "thesis.toml"
    spec.write_text(SPEC)
    floor = [_seconds([sys.executable, "-c", "import control, pyulog"]) for _ in range(args.repeat)]
    given = [_seconds([str(DDTUNE), "tune", str(log), "--spec", str(spec)], root / f"s{i}") for i in range(args.repeat)]
    for i in range(args.repeat):  # a user's usual case: the store exists, the log is new
        _seconds([str(DDTUNE), "store", "upgrade"], root / f"e{i}")
    existing = [
        _seconds([str(DDTUNE), "tune", str(log), "--spec", str(spec)], root / f"e{i}") for i in range(args.repeat)
    ]
    auto = [_seconds([str(DDTUNE), "tune", str(log)], root / f"a{i}") for i in range(args.repeat)]
    again = [_seconds([str(DDTUNE), "tune", str(log)], root / "a0") for _ in range(args.repeat)]
    f = statistics.median(floor)
    print(__doc__.split("\n\n")[0])
    print(f"\nmedian of {args.repeat}; log {log.name} ({log.stat().st_size / 1e6:.1f} MB)\n")
    print(f"{'command':<40} {'seconds':>8} {'− floor':>8} {'× floor':>8}")
    for label, times in (
        ('python -c "import control, pyulog"', floor),
        ("ddtune tune LOG --spec (models given)", given),
        ("  the same, the store already made", existing),
        ("ddtune tune LOG (automatic search)", auto),
        ("ddtune tune LOG (unchanged, stored)", again),
    ):
        t = statistics.median(times)
        print(f"{label:<40} {t:8.2f} {t - f:8.2f} {t / f:8.2f}")


if __name__ == "__main__":
    main()
