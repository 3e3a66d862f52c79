"""Quality benchmark: cascade VRFT of the thesis's pitch attitude loops on plant (6.5).

Simulates the thesis's open-loop test-bed experiment (section 6.1.1) on the identified pitch-rate
plant (6.5) followed by an integrator to the pitch angle: a PRBS pitching moment at 250 Hz for
60 s, rate and angle measured with white noise at two levels. Tunes PX4's MISO rate law (inner,
FF + PI on the error, D on the measurement) and a proportional attitude loop (outer) with
M_i = (6.2), M_o = (6.3), W_o = 9th-order Butterworth at 200 rad/s and an ARX(5,5) instrument
(thesis Algorithm 2 with section 4.2), then prints per loop the tuned gains, the model-matching
cost on the true plant, the same cost for the thesis's published VRFT and H∞ gains (table 6.6),
and the ratio to the best cost the controller class can reach on the true plant (found by
direct optimisation). The costs are J_MR = mean over a uniform grid on [0, π/Ts] of
|T − M|²|W|² (tuning.validate.model_matching_cost).

Reproduce:  python benchmarks/thesis_attitude.py            (seed 0; --seed N for another draw)
"""

from __future__ import annotations

import time

import numpy as np
from _thesis import THESIS_TABLE_6_6, TS, Loops, Row, main, prbs, print_best_inner, print_table, simulate

from tuning import cascade, vrft

DURATION = 60.0
PRBS_AMPLITUDE = 0.05  # normalised pitching moment
PRBS_HOLD = 5  # samples: a 50 Hz-wide excitation, coloured like a test-bed PRBS
NOISE_LEVELS = {  # (pitch-rate noise [rad/s], pitch-angle noise [rad]) standard deviations
    "noise-free": (0.0, 0.0),
    "low noise": (0.005, 0.0005),
    "high noise": (0.03, 0.003),
}
INSTRUMENTS = (  # the thesis's ARX(5,5) and ddtune's output-error instrument (Steiglitz–McBride)
    ("ARX(5,5)", vrft.ARX(5, 5)),
    ("OE(5,5)", vrft.OE(5, 5)),
)
PUBLISHED = ("thesis VRFT (6.6)", "thesis H∞ (6.6)")


def run(seed: int) -> None:
    loops = Loops()
    rng = np.random.default_rng(seed)
    n = round(DURATION / TS)
    u = prbs(n, PRBS_HOLD, PRBS_AMPLITUDE, rng)
    q0 = simulate(loops.P, u)
    theta0 = simulate(loops.G, q0)
    rows: list[Row] = []
    snrs = []
    for level, (sq, st) in NOISE_LEVELS.items():
        q = q0 + sq * rng.standard_normal(n)
        th = theta0 + st * rng.standard_normal(n)
        if sq:
            snrs.append(f"{level}: {np.std(q0) / sq:.0f}")
        for label, instrument in INSTRUMENTS if sq else (("", None),):
            t0 = time.perf_counter()
            res = cascade.tune(
                u, q, th, loops.Mi, loops.Mo, inner=loops.inner, outer=loops.outer, Wo=loops.Wo, instrument=instrument
            )
            name = f"ddtune, {level}" + (f", {label}" if label else "")
            rows.append(Row(name, tuple(res.inner.theta), float(res.outer.theta[0]), time.perf_counter() - t0))
    rows += [Row(name, *THESIS_TABLE_6_6[name]) for name in PUBLISHED]

    best_theta_i, best_ji = loops.best_inner(THESIS_TABLE_6_6["thesis VRFT (6.6)"][0])
    print(__doc__.split("\n\n")[0])
    print(
        f"\nexperiment: {DURATION:.0f} s at {1 / TS:.0f} Hz, PRBS ±{PRBS_AMPLITUDE} held {PRBS_HOLD} samples, "
        f"seed {seed}; instruments with nk estimated (none when noise-free)"
    )
    print_best_inner(best_theta_i, best_ji)
    print_table(loops, rows, best_ji)
    print(f"\npitch-rate SNR (std of the noise-free rate / noise std): {', '.join(snrs)}")
    print("J_i/best: over the least inner cost in the class; J_o/best: over the least outer cost with that row's")
    print("inner gains. time: the whole cascade tuning (both loops, instrument identification included).")


if __name__ == "__main__":
    main(run, __doc__)
