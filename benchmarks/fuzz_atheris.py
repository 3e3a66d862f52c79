"""Coverage-guided fuzzing: the readers' targets of tests/test_fuzz_readers.py driven by atheris (libFuzzer).

Each hypothesis target (ULog through both decoders, ULog, DataFlash and MCAP ingest, Motive and Vicon
CSV, the spec TOML) is handed to libFuzzer through Hypothesis' ``fuzz_one_input``: libFuzzer's bytes choose the
seed and the mutations, and the coverage of ``ingest`` and ``flows.spec`` (instrumented) steers them. A target that
raises anything but a ddtune error, or exceeds Hypothesis' deadline, is a crash: libFuzzer stops and
writes the input (``crash-*``) to the corpus folder. Each target runs in its own process.

python benchmarks/fuzz_atheris.py                          # every target, 60 s each
python benchmarks/fuzz_atheris.py --seconds 600 ulog_ingest
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGETS = ("ulog_both_decoders_and_the_hand_over", "ulog_ingest", "dataflash_ingest", "mcap_ingest",
           "mocap_csv_ingest", "spec_files")  # fmt: skip
ROOT = Path(__file__).resolve().parents[1]


def fuzz_here(target: str, seconds: float, corpus: Path) -> None:
    """Run one target in this process until ``seconds`` pass or it crashes (libFuzzer exits the process)."""
    import atheris

    sys.path.insert(0, str(ROOT / "tests"))
    with atheris.instrument_imports(include=["ingest", "flows.spec"]):
        import test_fuzz_readers
    fuzz = getattr(test_fuzz_readers, f"test_{target}").hypothesis.fuzz_one_input
    corpus.mkdir(parents=True, exist_ok=True)
    options = [f"-max_total_time={max(1, int(seconds))}", "-rss_limit_mb=3072", f"-artifact_prefix={corpus}/"]
    atheris.Setup([sys.argv[0], *options, str(corpus)], fuzz)
    atheris.Fuzz()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", help=f"some of {', '.join(TARGETS)} (default: all)")
    parser.add_argument("--seconds", type=float, default=60.0, help="per target")
    parser.add_argument("--corpus", type=Path, default=None, help="folder of corpora (default: a temporary one)")
    parser.add_argument("--here", action="store_true", help=argparse.SUPPRESS)  # one target, this process
    args = parser.parse_args()
    unknown = sorted(set(args.targets) - set(TARGETS))
    if unknown:
        parser.error(f"no target {', '.join(unknown)}: the targets are {', '.join(TARGETS)}")
    corpus = args.corpus or Path(tempfile.mkdtemp(prefix="ddtune-atheris-"))
    if args.here:
        fuzz_here(args.targets[0], args.seconds, corpus / args.targets[0])
        return
    failed = 0
    for target in args.targets or TARGETS:
        started = time.perf_counter()
        out = subprocess.run(
            [sys.executable, __file__, target, "--here", "--seconds", str(args.seconds), "--corpus", str(corpus)],
            capture_output=True, text=True, cwd=ROOT,
        )  # fmt: skip
        done = re.findall(r"#(\d+)\s+DONE\s+cov: (\d+)", out.stderr)
        runs, cov = done[-1] if done else ("?", "?")
        crashes = sorted(p.name for p in (corpus / target).glob("crash-*"))
        status = "ok" if out.returncode == 0 and not crashes else f"CRASH (exit {out.returncode}) {crashes}"
        failed += status != "ok"
        print(f"{target:<40} {runs:>7} inputs, coverage {cov:>5}, {time.perf_counter() - started:5.0f} s: {status}")
        if status != "ok":
            print("\n".join(out.stderr.splitlines()[-30:]))
    print(f"corpora and any crashing inputs: {corpus}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
