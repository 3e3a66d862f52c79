"""Quality benchmark: cascade VRFT from data recorded in closed loop (thesis section 6.2) on plant (6.5).

Simulates the thesis's in-flight experiment: the pitch loops flown by the manual gains of table
6.6 (C_d: kp=0.06, ki=0.1, kd=0.001, attitude P=8) with the setpoint held at zero (θ̄ = 0), a
PRBS pitching moment added to the rate controller's output, white measurement noise on the
pitch rate and angle — fed back by C_d, so the recorded torque correlates with it — and a white
input disturbance (gusts). Tunes PX4's MISO rate law and the attitude P with M_i = (6.2),
M_o = (6.3), W_o = 9th-order Butterworth at 200 rad/s: with plain least squares, with the thesis's
open-loop ARX(5,5) instrument (Algorithm 1, biased here), and with the closed-loop instrument
(thesis (4.5), Algorithm 5: PBSID order 3, p = f = 40, delay 5, driven by the excitation only).
The same with PX4-autotuner-style excitation on the rate setpoint. Next to them: the tuning from
open-loop test-bed data of the same plant (benchmarks/thesis_attitude.py's experiment) and the
thesis's table 6.8 values. For each: gains, stability and model-matching cost on the true plant,
and the ratio to the best cost the class can reach.

Reproduce:  python benchmarks/thesis_closed_loop.py            (seed 0; --seed N for another draw)
"""

from __future__ import annotations

import time

import numpy as np
from _thesis import THESIS_TABLE_6_6, TS, Loops, Row, main, prbs, print_best_inner, print_table, simulate

from tuning import cascade, simulation, vrft
from tuning.exceptions import NonMinimumPhaseError

DURATION = 60.0
MOMENT_PRBS = 0.05  # ± normalised pitching moment, held 5 samples
RATE_SP_PRBS = 0.5  # ± rad/s on the rate setpoint (autotuner style), held 5 samples
NOISE_LEVELS = {  # std of rate noise [rad/s], angle noise [rad], input gust [normalised torque]
    "noise σ=0.03": (0.03, 0.003, 0.005),
    "noise σ=0.1": (0.1, 0.01, 0.005),
}
C_D = ((0.06, 0.1, 0.001), 8.0)  # thesis table 6.6, manual tuning: flies the experiment
THESIS_TABLE_6_8 = {
    "thesis 6.8, open-loop data": ((0.09143, 0.2067, 0.0016), 12.11),
    "thesis 6.8, closed-loop data": ((0.1359, 0.1008, 0.0019), 12.47),
}


def _flight(loops: Loops, excitation: np.ndarray, where: str, noise: tuple[float, float, float], seed: int):
    rng = np.random.default_rng(seed)
    n = excitation.size
    rate, angle, gust = noise
    return simulation.closed_loop_experiment(
        loops.P,
        (loops.inner, C_D[0]),
        excitation,
        where=where,
        outer_plant=loops.G,
        outer=(loops.outer, [C_D[1]]),
        input_disturbance=gust * rng.standard_normal(n),
        noise_inner=rate * rng.standard_normal(n),
        noise_outer=angle * rng.standard_normal(n),
    )


def _tune(loops: Loops, name: str, u, yi, yo, instrument, reference: Row | None = None) -> Row:
    t0 = time.perf_counter()
    try:
        res = cascade.tune(
            u, yi, yo, loops.Mi, loops.Mo, inner=loops.inner, outer=loops.outer, Wo=loops.Wo, instrument=instrument
        )
    except NonMinimumPhaseError:  # the noise bias pushed the inner gains out of the usable set
        inner = vrft.tune(
            u, yi, loops.Mi, loops.inner, instrument=instrument if not isinstance(instrument, vrft.ClosedLoop) else None
        ).gains
        shown = ", ".join(f"{k}={v:.4g}" for k, v in inner.items())
        return Row(name, (), 0.0, failure=f"inner C_i not minimum phase ({shown}): cascade.tune refuses r̄_i")
    seconds = time.perf_counter() - t0
    theta = (*res.inner.theta, res.outer.theta[0])
    dev = None
    if reference is not None:
        ref = (*reference.theta_inner, reference.kp_outer)
        dev = float(np.max(np.abs(np.array(theta) / np.array(ref) - 1.0)))
    return Row(name, tuple(res.inner.theta), float(res.outer.theta[0]), seconds, dev)


def run(seed: int) -> None:
    loops = Loops()
    rng = np.random.default_rng(seed)
    n = round(DURATION / TS)
    controllers_d = ((loops.inner, C_D[0]), (loops.outer, [C_D[1]]))
    rows: list[Row] = []
    for where, label, amplitude in (("input", "moment", MOMENT_PRBS), ("reference", "rate sp", RATE_SP_PRBS)):
        excitation = prbs(n, 5, amplitude, rng)
        clean = _flight(loops, excitation, where, (0.0, 0.0, 0.0), seed)
        ref = _tune(loops, f"CL ū on {label}, noise-free", clean.u, clean.y_inner, clean.y_outer, None)
        rows.append(ref)
        for level, noise in NOISE_LEVELS.items():
            exp = _flight(loops, excitation, where, noise, seed + 1)
            cases = [("LS", None)]
            if where == "input":
                cases.append(("ARX(5,5) Alg.1", vrft.ARX(5, 5)))
            cases.append(("closed-loop IV", vrft.ClosedLoop(excitation, controllers_d, where=where, delay=5)))
            for name, instrument in cases:
                rows.append(
                    _tune(loops, f"CL ū on {label}, {level}, {name}", exp.u, exp.y_inner, exp.y_outer, instrument, ref)
                )
    # open-loop test-bed data of the same plant, for comparison (thesis section 6.1)
    u = prbs(n, 5, MOMENT_PRBS, rng)
    q0 = simulate(loops.P, u)
    rate, angle, _ = NOISE_LEVELS["noise σ=0.03"]
    q, th = q0 + rate * rng.standard_normal(n), simulate(loops.G, q0) + angle * rng.standard_normal(n)
    rows.append(_tune(loops, "open-loop data, noise σ=0.03, OE(5,5)", u, q, th, vrft.OE(5, 5)))
    rows += [Row(name, *gains) for name, gains in THESIS_TABLE_6_8.items()]
    rows.append(Row("C_d: thesis manual (6.6)", *THESIS_TABLE_6_6["thesis manual (6.6)"]))

    best_theta_i, best_ji = loops.best_inner(THESIS_TABLE_6_6["thesis VRFT (6.6)"][0])
    print(__doc__.split("\n\n")[0])
    print(
        f"\nflight: {DURATION:.0f} s at {1 / TS:.0f} Hz, seed {seed}; excitation ±{MOMENT_PRBS} moment or "
        f"±{RATE_SP_PRBS} rad/s rate setpoint (PRBS held 5); gust std 0.005"
    )
    print_best_inner(best_theta_i, best_ji)
    print_table(loops, rows, best_ji, stability=True, width=44, deviation=True)
    print("\nCL: closed-loop flight data. stable: both loops on the true plant. Δgain: the largest relative change")
    print("of a gain against the noise-free tuning of the same flight (what the noise did). J_i/best, J_o/best as")
    print("in benchmarks/thesis_attitude.py; time: the whole cascade tuning, PBSID included.")


if __name__ == "__main__":
    main(run, __doc__)
