"""The readers' targets under coverage-guided fuzzing (atheris): 5 s each in CI; benchmarks/fuzz_atheris.py longer.

Six targets at 5 s, with each process's start-up, and the hypothesis run of tests/test_fuzz_readers.py
keep CI's fuzzing within 60 s in all.
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # end to end: the full suite only (README's test command)

ROOT = Path(__file__).resolve().parents[1]


def test_every_reader_survives_a_bounded_coverage_guided_run(tmp_path):
    pytest.importorskip("atheris", reason="coverage-guided fuzzing needs atheris (the test extras install it)")
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "fuzz_atheris.py"), "--seconds", "5", "--corpus", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr[-3000:]
    rows = re.findall(r"^(\w+)\s+(\d+) inputs, coverage\s+(\d+),.*: ok$", out.stdout, re.M)
    assert [r[0] for r in rows] == [
        "ulog_both_decoders_and_the_hand_over", "ulog_ingest", "dataflash_ingest", "mcap_ingest", "mocap_csv_ingest",
        "spec_files",
    ]  # fmt: skip
    assert all(int(runs) > 20 and int(cov) > 20 for _, runs, cov in rows), rows  # it ran, and coverage steered it
    assert not list(tmp_path.rglob("crash-*"))
