"""The class optimum as flown, and ddtune's tunings from logs against it (test bed and in flight, many seeds).

python benchmarks/class_optimum.py            # 10 test-bed logs and 4 in-flight logs (about 2 minutes)
python benchmarks/class_optimum.py --quick    # 3 and 2

For plant (6.5) and the thesis's models (M_i = (6.2), M_o = (6.3), W_o a 9th-order Butterworth at
200 rad/s), the least J_MR the family a PX4 log flies can reach on the true plant — D on the
derivative low-passed at IMU_DGYRO_CUTOFF = 30 Hz, kp > 0, ki ≥ 0, stabilising — and the same for
the unfiltered family (the thesis's). Then simulated logs, written as ULog, ingested and extracted
as ``ddtune tune`` does, are tuned by cascade VRFT alone and by ddtune (VRFT + model-matching
refinement), and each tuning's true-plant costs are divided by the class optimum as flown.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import optimize

from flows import experiments, steps
from flows.spec import load_spec
from ingest import ingest_ulog
from ingest.meta import read_log_meta
from simulate.flight import SCENARIOS, simulate_flight
from simulate.logs import write_flight_ulog
from tuning import controllers, px4, reference, validate

TS = 0.004
PLANT = px4.thesis_pitch_plant(TS)
INTEGRATOR = px4.integrator(TS)
MI = reference.second_order(56.0, 0.33, TS, delay=5)
MO = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)
WO = reference.butterworth(9, 200.0, TS)
OUTER = controllers.proportional()
FLOWN = controllers.px4_rate(TS, d_filter=30.0)
UNFILTERED = controllers.px4_rate(TS)
SPEC = """
[[experiment]]
loop = "pitch-attitude"
kind = "{kind}"
[experiment.tuning]
inner.reference = {{ wn = 56.0, zeta = 0.33, delay = 0.02 }}
outer.reference = {{ wn = 45.0, zeta = 0.52, delay = 0.02, pole = 45.0 }}
"""


def costs(family, theta, kp_o: float) -> tuple[float, float]:
    Ti, To = validate.cascade_closed_loop(PLANT, INTEGRATOR, family, theta, OUTER, [kp_o])
    if not validate.is_stable(Ti):
        return np.inf, np.inf
    jo = validate.model_matching_cost(To, MO, WO) if validate.is_stable(To) else np.inf
    return validate.model_matching_cost(Ti, MI), jo


def best_outer(family, theta) -> tuple[float, float]:
    res = optimize.minimize_scalar(
        lambda k: costs(family, theta, k)[1], bounds=(1.0, 40.0), method="bounded", options={"xatol": 1e-7}
    )
    return float(res.x), float(res.fun)


def class_optimum(family) -> tuple[np.ndarray, float, float, float]:
    """(θ*, J_i*, kp_o*, J_o*): Nelder–Mead from several starts over kp > 0, ki ≥ 0, stabilising."""
    best = None
    for start in ([0.07, 0.17, 0.0015], [0.085, 0.25, 0.0016], [0.06, 0.05, 0.001], [0.09, 0.01, 0.0017]):
        scale = np.array(start)

        def f(x, scale=scale):
            th = x * scale
            return np.inf if th[0] <= 0 or th[1] < 0 or th[2] < 0 else costs(family, th, 1.0)[0]

        res = optimize.minimize(f, np.ones(3), method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-15})
        if best is None or res.fun < best[1]:
            best = (res.x * scale, float(res.fun))
    theta, ji = best
    kp_o, jo = best_outer(family, theta)
    return theta, ji, kp_o, jo


def datasets(scenario: str, kind: str, seeds, root: Path):
    """(dataset, meta, experiment) per seed: simulate → ULog → lake → extract, as ``ddtune tune`` does."""
    spec_path = root / f"{kind}.toml"
    spec_path.write_text(SPEC.format(kind=kind), encoding="utf-8")
    spec = load_spec(spec_path)
    for k, seed in enumerate(seeds):
        if scenario == "testbed-open-loop":
            sc = replace(SCENARIOS[scenario], hold=(1 + k % 5) * TS)
            flight = simulate_flight(sc, seed=seed, gyro_noise=(0.005, 0.01, 0.02)[k % 3], lead=0.0)
        else:
            flight = simulate_flight(scenario, seed=seed, gyro_noise=(0.005, 0.01, 0.02)[k % 3])
        path = write_flight_ulog(flight, root / f"{scenario}-{seed}.ulg")
        res = ingest_ulog(path, root / "lake")
        meta = read_log_meta(root / "lake", res.log_id)
        survey = experiments.experiments_for(root / "lake", res.log_id, spec)
        e = survey.experiments[0]
        yield experiments.datasets_for(root / "lake", res.log_id, e, survey.detected.get(e.loop)), meta, e


def _ratios(run, j_star: float, jo_star: float) -> tuple[float, float, float, str]:
    g = run.gains
    theta = [g["MC_PITCHRATE_P"], g["MC_PITCHRATE_I"], g["MC_PITCHRATE_D"]]
    ji, jo = costs(FLOWN, theta, g["MC_PITCH_P"])
    _, jo_given = best_outer(FLOWN, theta)
    return ji / j_star, jo / min(jo_given, jo), jo / jo_star, run.status


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 test-bed and 2 in-flight logs")
    args = parser.parse_args()
    n_bed, n_flight = (3, 2) if args.quick else (10, 4)

    print("class optimum on plant (6.5), thesis models (6.2)/(6.3):")
    print(f"{'family':<38} {'kp_i':>8} {'ki_i':>8} {'kd_i':>9} {'J_i*':>10} {'kp_o*':>7} {'J_o*':>10}")
    optimum = {}
    for name, fam in (("as flown: D filtered at 30 Hz", FLOWN), ("unfiltered D (the thesis's)", UNFILTERED)):
        theta, ji, kp_o, jo = class_optimum(fam)
        optimum[name] = (ji, jo)
        print(f"{name:<38} {theta[0]:8.5f} {theta[1]:8.5f} {theta[2]:9.6f} {ji:10.4e} {kp_o:7.3f} {jo:10.4e}")
    j_star, jo_star = optimum["as flown: D filtered at 30 Hz"]
    ratio_unfiltered = optimum["unfiltered D (the thesis's)"][0]
    print(f"the filter costs the class {j_star / ratio_unfiltered:.2f} × the unfiltered family's best J_i\n")

    print("tunings from logs, true-plant costs ÷ the class optimum as flown (median [min–max] over logs):")
    head = f"{'logs':<44} {'tuning':<26} {'J_i/J_i*':>20} {'J_o/best(θ_i)':>20} {'J_o/J_o*':>20}  status"
    print(head)
    print("-" * len(head))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cases = (
            (
                f"test bed, {n_bed} logs (holds 1–5, σ 0.005–0.02)",
                "testbed-open-loop",
                "open-loop",
                range(100, 100 + n_bed),
            ),
            (
                f"in flight, {n_flight} logs (PRBS on torque)",
                "inflight-torque",
                "closed-loop-input",
                range(200, 200 + n_flight),
            ),
        )
        for label, scenario, kind, seeds in cases:
            rows: dict[str, list] = {"VRFT alone": [], "ddtune (VRFT + refinement)": []}
            started = time.perf_counter()
            for data, meta, e in datasets(scenario, kind, seeds, root):
                for name, refine in (("VRFT alone", False), ("ddtune (VRFT + refinement)", True)):
                    tuned = replace(e, tuning=replace(e.tuning, refine=refine))  # the spec's refine key
                    run = steps.tune_dataset(data, tuned, meta)
                    rows[name].append(_ratios(run, j_star, jo_star))
            for name, values in rows.items():
                cols = []
                for k in range(3):
                    x = np.array([v[k] for v in values])
                    cols.append(f"{np.median(x):.3f} [{x.min():.3f}–{x.max():.3f}]")
                statuses = sorted({v[3] for v in values})
                print(f"{label:<44} {name:<26} {cols[0]:>20} {cols[1]:>20} {cols[2]:>20}  {', '.join(statuses)}")
            print(f"  ({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
