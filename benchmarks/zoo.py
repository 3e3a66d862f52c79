"""ddtune across the plant zoo: share recommended, true-plant costs against the class optimum, speed and margins.

python benchmarks/zoo.py                 # every aircraft and experiment, 10 seeds each (about 40 minutes)
python benchmarks/zoo.py --seeds 3       # a quicker look
python benchmarks/zoo.py --aircraft racer-5in,quad-450 --experiments inflight-torque

Each log is flown by :mod:`simulate.zoo` (gyro noise 0.005–0.03 rad/s by seed, the excitation at
full and at half amplitude by seed): PX4's experiments written as ULog, ArduCopter's SYSTEMID
chirps (at the mixer, on the rate target) as DataFlash; ingested and tuned as ``ddtune tune`` does
(automatic reference models), then judged on the true plant (:mod:`simulate.judge`): J_i ÷ the
class optimum of PX4's rate law as flown for the reference model ddtune chose, J_o ÷ the best for
its rate gains, the tuned rate loop's crossover over the flown one's and its phase margin, and
the identified model's worst error from the lowest resolved frequency to twice the tuned crossover.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from flows import experiments, steps
from ingest import ingest_ulog
from ingest.meta import read_log_meta
from ingest.pipeline import ingest_dataflash
from simulate import judge, zoo
from tuning.cascade_policy import model_from_document

NOISES = (0.005, 0.01, 0.02, 0.03)
SCALES = (1.0, 0.5)


def tune_log(aircraft: zoo.Aircraft, experiment: str, seed: int, root: Path):
    """(run, scale, noise): one zoo log flown, ingested and tuned with the defaults."""
    noise, scale = NOISES[seed % len(NOISES)], SCALES[(seed // len(NOISES)) % len(SCALES)]
    folder = root / f"{aircraft.name}-{experiment}-{seed}"
    lake = root / "lake"
    if experiment in zoo.ARDUPILOT_EXPERIMENTS:
        path = zoo.fly_ardupilot(aircraft, experiment, folder, seed=seed, gyro_noise=noise, scale=scale)
        res = ingest_dataflash(path, lake)
    else:
        path = zoo.fly_px4(aircraft, experiment, folder, seed=seed, gyro_noise=noise, scale=scale)
        res = ingest_ulog(path, lake)
    meta = read_log_meta(lake, res.log_id)
    survey = experiments.experiments_for(lake, res.log_id, None)
    pitch = [e for e in survey.experiments if e.loop == "pitch-attitude"]
    if not pitch:
        return None, scale, noise
    e = pitch[0]
    data = experiments.datasets_for(lake, res.log_id, e, survey.detected.get(e.loop))
    return steps.tune_dataset(data, e, meta), scale, noise


def evaluate(aircraft: zoo.Aircraft, run) -> dict:
    """The run judged on the true plant (only for runs with gains)."""
    out: dict = {"status": run.status if run is not None else "no experiment", "reason": run.reason if run else ""}
    if run is None or not run.gains or "reference_models" not in run.artefacts:
        return out
    plant = aircraft.plant()
    flown = aircraft.px4_parameters() if run.autopilot == "px4" else aircraft.ardupilot_parameters()
    j = judge.judge(plant, run.artefacts, run.gains, flown, run.autopilot)
    prefix = "MC_PITCHRATE_" if run.autopilot == "px4" else "ATC_RAT_PIT_"
    collapsed = min(run.gains[f"{prefix}P"], run.gains[f"{prefix}I"]) <= 1e-6
    speed = j.tuned.crossover / j.flown.crossover if j.flown.crossover else np.nan
    out.update(stable=j.stable, inner=j.inner_ratio, outer=j.outer_ratio, speed=speed, pm=j.tuned.phase_margin)
    out["collapsed"] = collapsed
    model = run.artefacts.get("plant_model")
    cert = run.artefacts.get("certificates", {}).get("inner", {})
    if model and cert.get("band") and cert["band"][0]:
        out["model"] = judge.model_error(model_from_document(model), plant, cert["band"][0], 2 * j.tuned.crossover)
    return out


def _stat(values, fmt="{:.2f}") -> str:
    x = np.array([v for v in values if v is not None and np.isfinite(v)])
    return "–" if not x.size else f"{fmt.format(np.median(x))} ({fmt.format(x.max())})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--aircraft", default=",".join(zoo.AIRCRAFT))
    parser.add_argument("--experiments", default=",".join(zoo.PX4_EXPERIMENTS + zoo.ARDUPILOT_EXPERIMENTS))
    args = parser.parse_args()
    head = (
        f"{'aircraft':<14} {'experiment':<23} {'n':>3} {'recommended':>11} {'J_i/J_i* med (max)':>19} "
        f"{'J_o/best med (max)':>19} {'xover/flown':>12} {'PM min':>6} {'unstable':>8} {'model |%|,° (max)':>18}"
    )
    print(head)
    print("-" * len(head))
    started = time.perf_counter()
    for name in args.aircraft.split(","):
        aircraft = zoo.AIRCRAFT[name]
        for experiment in args.experiments.split(","):
            if experiment == "testbed-open-loop" and not aircraft.testbed:
                continue
            rows = []
            with tempfile.TemporaryDirectory() as tmp:
                for seed in range(args.seeds):
                    run, _, _ = tune_log(aircraft, experiment, seed, Path(tmp))
                    rows.append(evaluate(aircraft, run))
            statuses = Counter(r["status"] for r in rows)
            rec = [r for r in rows if r["status"] == "recommended"]
            judged = [r for r in rows if "inner" in r]
            models = [r["model"] for r in judged if "model" in r]
            model = f"{100 * max(m[0] for m in models):.0f} %, {max(m[1] for m in models):.0f}°" if models else "–"
            print(f"{name:<14} {experiment:<23} {len(rows):>3} {len(rec) / len(rows):>10.0%} "
                  f"{_stat(r['inner'] for r in judged):>19} {_stat(r['outer'] for r in judged):>19} "
                  f"{_stat((r['speed'] for r in judged), '{:.2f}'):>12} "
                  f"{min((r['pm'] for r in judged), default=float('nan')):>6.0f} "
                  f"{sum(not r['stable'] for r in rec):>8} {model:>18}", flush=True)  # fmt: skip
            others = {s: n for s, n in statuses.items() if s != "recommended"}
            if others:
                reasons = Counter(r["reason"].split(":")[0][:90] for r in rows if r["status"] != "recommended")
                print(f"{'':<14} {dict(others)}: {'; '.join(f'{n}× {why}' for why, n in reasons.most_common(2))}")
    print(f"({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
