"""ddtune's gains flown back in PX4's own flight code (SIH), held to what ddtune predicted.

Not a CI test: it needs PX4's SITL built from public sources (``../shared/sitl/build.sh``; its PX4
half, about 15 min on this machine) and flies in real time (≈ 2.5 min per flight).

1. ``ddtune tune`` the autotune flight PX4's autotuner flew in SIH (``../shared/data/sitl``):
   a run per axis, each with the gains PX4's autotuner chose beside ddtune's.
2. Three gain sets: the gains that log flew (PX4's defaults), PX4's autotuner's, and ddtune's
   recommended ones (``ddtune export`` of each run, a QGroundControl ``.params`` file).
3. For each set, PX4 SIH starts afresh with the set loaded (``PX4_PARAM_*``), flies
   ``fly_px4_steps.py`` (OFFBOARD: 24 attitude steps of ±8° on roll and pitch) and lands.
4. ``ddtune check`` of each flight: the measured step responses (rate and attitude loops) against
   ddtune's prediction — for ddtune's gains the run's predicted closed loop, for the others the
   gains in force predicted on the same run's plant model.

Prints, per axis and loop, rise (10–90 %), overshoot, 5 % settling and the RMS error of the
measured unit step against the prediction, for each gain set; ``--json FILE`` keeps it all.

    python benchmarks/sitl_closed_loop.py --sitl /work/sitl-build
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
AUTOTUNE_LOG = SHARED / "data" / "sitl" / "px4_sih_quadx_autotune_rise0p20.ulg"
FLY_STEPS = SHARED / "sitl" / "fly_px4_steps.py"
AIRCRAFT = "px4-sih-quadx"
# the recipe of ../shared/sitl/README.md, less the autotuner
PX4_ENV = {
    "PX4_SIM_MODEL": "sihsim_quadx",
    "PX4_SIMULATOR": "sihsim",
    "PX4_PARAM_SDLOG_PROFILE": "25",
    "PX4_PARAM_SDLOG_MODE": "2",
    "PX4_PARAM_COM_RC_IN_MODE": "4",
    "PX4_PARAM_MIS_TAKEOFF_ALT": "10",
    "PX4_PARAM_NAV_DLL_ACT": "0",
}


def ddtune(*args: str, home: Path) -> dict:
    ddtune_bin = Path(sys.executable).with_name("ddtune")
    done = subprocess.run([str(ddtune_bin), *args, "--home", str(home), "--json"], capture_output=True, text=True)
    if done.returncode not in (0, 1):
        raise SystemExit(f"ddtune {' '.join(args)} exited {done.returncode}: {done.stderr.strip()}")
    return json.loads(done.stdout)


def params_file(path: Path) -> dict[str, float]:
    """A QGroundControl .params file's values: vehicle, component, NAME, value, type, TAB-separated."""
    out = {}
    for line in path.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        _, _, name, value, _ = line.split("\t")
        out[name] = float(value)
    return out


def gain_sets(runs: list[dict], home: Path) -> dict[str, dict[str, float]]:
    autotune, ours = {}, {}
    for run in runs:
        autotune.update((run.get("flight_stack") or {}).get("gains", {}))
        if run["status"] == "recommended":
            out = home / f"run-{run['run_id']}.params"
            ddtune("export", str(run["run_id"]), "--out", str(out), home=home)
            ours.update(params_file(out))
    return {"flown (PX4 defaults)": {}, "PX4 autotune": autotune, "ddtune": ours}


def fly(px4_build: Path, gains: dict[str, float], nsteps: int, seed: int, work: Path) -> Path:
    """One SIH flight of ``fly_px4_steps.py`` with ``gains`` loaded; the new log's path."""
    rootfs = px4_build / "rootfs"
    for stale in rootfs.glob("parameters*.bson"):  # a gain saved by an earlier flight must not carry over
        stale.unlink()
    before = set(rootfs.glob("log/**/*.ulg"))
    env = {**os.environ, **PX4_ENV, **{f"PX4_PARAM_{k}": repr(float(v)) for k, v in gains.items()}}
    with open(work / "px4.out", "ab") as out:
        px4 = subprocess.Popen([str(px4_build / "bin" / "px4"), "-d"], cwd=rootfs, env=env, stdout=out, stderr=out)
        try:
            time.sleep(5)
            flight = subprocess.run(
                [sys.executable, str(FLY_STEPS), "--nsteps", str(nsteps), "--seed", str(seed),
                 "--steplog", str(work / "steps.json")],
                capture_output=True, text=True, timeout=900,
            )  # fmt: skip
            if flight.returncode != 0:
                raise SystemExit(f"the flight failed ({flight.returncode}): {flight.stdout[-2000:]}")
            time.sleep(3)  # the logger closes the file after disarm (SDLOG_MODE 2 logs on)
        finally:
            subprocess.run([str(px4_build / "bin" / "px4-shutdown")], cwd=rootfs, capture_output=True)
            try:
                px4.wait(timeout=30)
            except subprocess.TimeoutExpired:
                px4.kill()
    made = sorted(set(rootfs.glob("log/**/*.ulg")) - before, key=lambda p: p.stat().st_mtime)
    if not made:
        raise SystemExit("the flight wrote no log")
    keep = work / f"flight-{len(list(work.glob('flight-*.ulg')))}.ulg"
    shutil.copy(made[-1], keep)
    return keep


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sitl", type=Path, required=True, help="the SITL_DIR of ../shared/sitl/build.sh")
    ap.add_argument("--nsteps", type=int, default=24)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, help="write every figure here")
    args = ap.parse_args()
    px4_build = args.sitl / "px4" / "build" / "px4_sitl_sihlite"
    if not (px4_build / "bin" / "px4").is_file():
        print(f"no PX4 SITL at {px4_build}: build it with ../shared/sitl/build.sh", file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="ddtune-sitl-"))
    home = work / "home"
    tuned = ddtune("tune", str(AUTOTUNE_LOG), "--aircraft", AIRCRAFT, home=home)
    runs = tuned["runs"]
    sets = gain_sets(runs, home)
    print(f"runs: {[(r['run_id'], r['loop'], r['status']) for r in runs]}")
    results = {}
    for name, gains in sets.items():
        print(f"flying {name}: {gains}", flush=True)
        log = fly(px4_build, gains, args.nsteps, args.seed, work)
        checked = ddtune("check", str(log), "--aircraft", AIRCRAFT, home=home)
        results[name] = {"log": str(log), "gains": gains, "checks": checked["checks"]}
    rows = []
    for name, result in results.items():
        for c in result["checks"]:
            rows.append({"set": name, **{k: v for k, v in c.items() if k != "step"}})
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "results": results}, indent=1, default=str))
    return 0


def table(rows: list[dict]) -> str:
    def ms(x):
        return "–" if x is None else f"{1e3 * x:.0f}"

    def pc(x):
        return "–" if x is None else f"{x:.0f}"

    head = (
        "| loop | gains | verdict | rise ms (pred.) | overshoot % (pred.) | settling ms (pred.) | error vs prediction |"
    )
    lines = [head, "|" + "---|" * 7]
    for r in sorted(rows, key=lambda r: (r["loop"], r["set"])):
        error = "–" if r.get("matching_error") is None else f"{r['matching_error']:.0%}"
        lines.append(
            f"| {r['loop']} | {r['set']} | {r['verdict']} | {ms(r.get('estimated_rise_time'))} "
            f"({ms(r.get('expected_rise_time'))}) | {pc(r.get('estimated_overshoot'))} "
            f"({pc(r.get('expected_overshoot'))}) | {ms(r.get('estimated_settling_time'))} "
            f"({ms(r.get('expected_settling_time'))}) | {error} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
