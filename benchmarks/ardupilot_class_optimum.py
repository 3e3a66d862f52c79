"""ArduCopter SYSTEMID logs tuned by ddtune, against AC_PID's class optimum as flown (many seeds, both sweeps).

python benchmarks/ardupilot_class_optimum.py           # 10 logs per sweep (mixer, rate target), about 4 minutes
python benchmarks/ardupilot_class_optimum.py --quick   # 3 per sweep

For plant (6.5) at SCHED_LOOP_RATE 250 Hz and fixed reference models (M_i: ω_n 40 rad/s, ζ 0.5,
the plant's 20 ms delay; M_o: 20 rad/s, ζ 0.7; W_o a 9th-order Butterworth at 200 rad/s), the least
J_MR the family an ArduCopter flies can reach on the true plant — AC_PID with the log's filters
(FLTT 20 Hz on the target, FLTD 20 Hz on the error's derivative, FLTE off), kp > 0, ki ≥ 0, kd ≥ 0,
stabilising. Then SYSTEMID flights are simulated and written as DataFlash logs (gyro noise 0.003
rad/s, torque disturbance 0.005; SID_F_START_HZ 0.2, F_STOP 40, T_REC 70), ingested, surveyed and
extracted as ``ddtune tune`` does, and tuned by ``flows.steps.tune_dataset`` twice: with those
models in a spec (the ratios to the class optimum) and automatically (status, the certified ω_n,
and the tuned cascade on the true plant: stable, phase margin).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import optimize

from flows import experiments, steps
from flows.spec import load_spec
from ingest.meta import read_log_meta
from ingest.pipeline import ingest_dataflash
from simulate.arducopter import ARDUCOPTER_PARAMETERS, write_systemid_log
from tuning import ardupilot, controllers, px4, reference, validate

TS = 0.004
PLANT = px4.thesis_pitch_plant(TS)
INTEGRATOR = px4.integrator(TS)
MI = reference.second_order(40.0, 0.5, TS, delay=5)
MO = reference.second_order(20.0, 0.7, TS, delay=5)
WO = reference.butterworth(9, 200.0, TS)
OUTER = controllers.proportional()
FLOWN = ardupilot.rate_family("pitch", ARDUCOPTER_PARAMETERS, TS)
SPEC = """
[[experiment]]
loop = "pitch-attitude"
[experiment.tuning]
inner.reference = { wn = 40.0, zeta = 0.5, delay = 0.02 }
outer.reference = { wn = 20.0, zeta = 0.7, delay = 0.02 }
"""
NAMES = ("ATC_RAT_PIT_P", "ATC_RAT_PIT_I", "ATC_RAT_PIT_D")


def costs(theta, kp_o: float) -> tuple[float, float]:
    Ti, To = validate.cascade_closed_loop(PLANT, INTEGRATOR, FLOWN, theta, OUTER, [kp_o])
    if not validate.is_stable(Ti):
        return np.inf, np.inf
    jo = validate.model_matching_cost(To, MO, WO) if validate.is_stable(To) else np.inf
    return validate.model_matching_cost(Ti, MI), jo


def best_outer(theta) -> tuple[float, float]:
    res = optimize.minimize_scalar(lambda k: costs(theta, k)[1], bounds=(1.0, 40.0), method="bounded")
    return float(res.x), float(res.fun)


def class_optimum() -> tuple[np.ndarray, float, float, float]:
    """(θ*, J_i*, kp_o*, J_o*): Nelder–Mead from several starts over kp > 0, ki ≥ 0, kd ≥ 0."""
    best = None
    for start in ([0.04, 0.2, 0.0008], [0.05, 0.1, 0.001], [0.03, 0.3, 0.0015], [0.06, 0.05, 0.0005]):
        scale = np.array(start)

        def f(x, scale=scale):
            th = x * scale
            return np.inf if th[0] <= 0 or th[1] < 0 or th[2] < 0 else costs(th, 1.0)[0]

        res = optimize.minimize(f, np.ones(3), method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-15})
        if best is None or res.fun < best[1]:
            best = (res.x * scale, float(res.fun))
    theta, ji = best
    kp_o, jo = best_outer(theta)
    return theta, ji, kp_o, jo


def flights(scenario: str, seeds, root: Path, spec):
    """(dataset, meta, experiment, seconds to simulate and ingest) per seed, the way ``ddtune tune`` takes a .bin."""
    for seed in seeds:
        started = time.perf_counter()
        path, _ = write_systemid_log(scenario, root / f"{scenario}-{seed}", seed=seed)
        res = ingest_dataflash(path, root / "lake")
        meta = read_log_meta(root / "lake", res.log_id)
        survey = experiments.experiments_for(root / "lake", res.log_id, spec)
        e = survey.experiments[0]
        data = experiments.datasets_for(root / "lake", res.log_id, e, survey.detected.get(e.loop))
        yield data, meta, e, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 logs per sweep")
    args = parser.parse_args()
    n = 3 if args.quick else 10

    theta, j_star, kp_star, jo_star = class_optimum()
    print("AC_PID's class optimum on plant (6.5) as flown (FLTT 20 Hz, FLTD 20 Hz), M_i 40 rad/s, M_o 20 rad/s:")
    print(f"  P {theta[0]:.5f}  I {theta[1]:.5f}  D {theta[2]:.6f}  J_i* {j_star:.4e}  ANG_P* {kp_star:.3f}  "
          f"J_o* {jo_star:.4e}\n")  # fmt: skip
    head = (f"{'logs':<34} {'J_i/J_i*':>20} {'J_o/J_o*':>20}  {'status (spec)':<14} {'auto: status':<16} "
            f"{'ω_n,i':>12} {'PM true':>12}  s/log")  # fmt: skip
    print(head)
    print("-" * len(head))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "spec.toml").write_text(SPEC, encoding="utf-8")
        spec = load_spec(root / "spec.toml")
        for label, scenario, seeds in (
            (f"mixer chirp (SID_AXIS 11), {n} logs", "systemid-mixer", range(300, 300 + n)),
            (f"rate-target chirp (SID_AXIS 8), {n} logs", "systemid-rate", range(400, 400 + n)),
        ):
            ji, jo, statuses, auto, wns, margins, seconds = [], [], [], [], [], [], []
            for data, meta, e, prep in flights(scenario, seeds, root, spec):
                started = time.perf_counter()
                run = steps.tune_dataset(data, e, meta)
                th = [run.gains[k] for k in NAMES] if run.gains else [np.nan] * 3
                c = costs(th, run.gains.get("ATC_ANG_PIT_P", 1.0)) if run.gains else (np.inf, np.inf)
                ji.append(c[0] / j_star)
                jo.append(c[1] / jo_star)
                statuses.append(run.status)
                automatic = steps.tune_dataset(data, experiments.ExperimentSpec(e.loop, e.kind), meta)
                auto.append(automatic.status)
                wns.append(automatic.metrics.get("wn_inner", np.nan))
                if automatic.gains:
                    fig = validate.loop_figures(PLANT, FLOWN, [automatic.gains[k] for k in NAMES])
                    margins.append(fig.phase_margin if fig.stable else -np.inf)
                seconds.append(prep + time.perf_counter() - started)
            cols = [f"{np.median(x):.3f} [{np.min(x):.3f}–{np.max(x):.3f}]" for x in (ji, jo)]
            wn = f"{np.nanmin(wns):.1f}–{np.nanmax(wns):.1f}"
            pm = f"{np.min(margins):.0f}–{np.max(margins):.0f}°" if margins else "–"
            print(f"{label:<34} {cols[0]:>20} {cols[1]:>20}  {'/'.join(sorted(set(statuses))):<14} "
                  f"{'/'.join(sorted(set(auto))):<16} {wn:>12} {pm:>12}  {np.median(seconds):.1f}")  # fmt: skip
            counts = {s: auto.count(s) for s in sorted(set(auto))}
            print(f"  automatic: {counts}")


if __name__ == "__main__":
    main()
