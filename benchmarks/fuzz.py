"""The readers' fuzz targets (tests/test_fuzz_readers.py) run longer, on new random inputs every time.

python benchmarks/fuzz.py                    # 2000 inputs per target (about 5 minutes)
python benchmarks/fuzz.py --examples 20000   # longer

CI runs the same targets on 25 fixed inputs each. Every crashing or hanging input found here becomes
a regression test beside its reader's tests (tests/test_ingest_ulog.py, test_ingest_rosbag.py, ...).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=2000, help="inputs per target")
    args = parser.parse_args()
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "DDTUNE_FUZZ_EXAMPLES": str(args.examples), "DDTUNE_FUZZ_RANDOM": "1"}
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_fuzz_readers.py"],
        cwd=root, env=env,
    )  # fmt: skip
    print(f"{args.examples} inputs per target in {time.perf_counter() - started:.0f} s: exit {done.returncode}")
    sys.exit(done.returncode)


if __name__ == "__main__":
    main()
