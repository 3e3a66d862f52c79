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

import argparse
import time

import numpy as np
from scipy import optimize, signal

from tuning import cascade, controllers, px4, reference, validate, vrft

TS = 0.004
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
THESIS_GAINS = {  # table 6.6: (kff, kp, ki, kd), kp_outer
    "thesis VRFT": ((0.09143, 0.2067, 0.0016), 12.11),
    "thesis H∞": ((0.0849, 0.2138, 0.0014), 11.75),
}


def _prbs(n: int, rng: np.random.Generator) -> np.ndarray:
    levels = rng.choice([-PRBS_AMPLITUDE, PRBS_AMPLITUDE], size=n // PRBS_HOLD + 1)
    return np.repeat(levels, PRBS_HOLD)[:n]


def _simulate(sys, u: np.ndarray) -> np.ndarray:
    num, den = np.asarray(sys.num[0][0], float), np.asarray(sys.den[0][0], float)
    return signal.lfilter(np.concatenate([np.zeros(len(den) - len(num)), num]), den, u)


class Loops:
    """The true plant, reference models and cost functions of both loops."""

    def __init__(self) -> None:
        self.P = px4.thesis_pitch_plant(TS)
        self.G = px4.integrator(TS)
        self.Mi = reference.second_order(56.0, 0.33, TS, delay=5)
        self.Mo = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)
        self.Wo = reference.butterworth(9, 200.0, TS)
        self.inner = controllers.px4_rate(TS)
        self.outer = controllers.proportional()

    def costs(self, theta_i, kp_o) -> tuple[float, float]:
        Ti, To = validate.cascade_closed_loop(self.P, self.G, self.inner, theta_i, self.outer, [kp_o])
        if not validate.is_stable(Ti):
            return float("inf"), float("inf")
        ji = validate.model_matching_cost(Ti, self.Mi)
        jo = validate.model_matching_cost(To, self.Mo, self.Wo) if validate.is_stable(To) else float("inf")
        return ji, jo

    def best_inner(self, start) -> tuple[np.ndarray, float]:
        scale = np.abs(np.asarray(start, float))
        res = optimize.minimize(
            lambda x: self.costs(x * scale, 1.0)[0],
            np.ones(3),
            method="Nelder-Mead",
            options={"xatol": 1e-7, "fatol": 1e-14, "maxiter": 4000},
        )
        return res.x * scale, float(res.fun)

    def best_outer(self, theta_i, start: float) -> float:
        res = optimize.minimize_scalar(
            lambda k: self.costs(theta_i, k)[1],
            bounds=(0.2 * start, 3.0 * start),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return float(res.fun)


def run(seed: int) -> None:
    loops = Loops()
    rng = np.random.default_rng(seed)
    n = round(DURATION / TS)
    u = _prbs(n, rng)
    q0 = _simulate(loops.P, u)
    theta0 = _simulate(loops.G, q0)
    rows = []  # (name, inner theta, outer kp, seconds or None)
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
            elapsed = time.perf_counter() - t0
            name = f"ddtune, {level}" + (f", {label}" if label else "")
            rows.append((name, tuple(res.inner.theta), float(res.outer.theta[0]), elapsed))
    for name, (ti, ko) in THESIS_GAINS.items():
        rows.append((name, ti, ko, None))

    best_theta_i, best_ji = loops.best_inner(THESIS_GAINS["thesis VRFT"][0])
    print(__doc__.split("\n\n")[0])
    print(
        f"\nexperiment: {DURATION:.0f} s at {1 / TS:.0f} Hz, PRBS ±{PRBS_AMPLITUDE} held {PRBS_HOLD} samples, "
        f"seed {seed}; instruments with nk estimated (none when noise-free)"
    )
    print(
        f"best in class, inner loop (direct optimisation on the true plant): kp={best_theta_i[0]:.5f} "
        f"ki={best_theta_i[1]:.5f} kd={best_theta_i[2]:.6f}  J_i={best_ji:.4e}\n"
    )
    head = (
        f"{'tuning':<31} {'kp_i':>8} {'ki_i':>8} {'kd_i':>8} {'J_i':>10} {'J_i/best':>9} "
        f"{'kp_o':>7} {'J_o':>10} {'J_o/best':>9} {'time':>7}"
    )
    print(head)
    print("-" * len(head))
    for name, ti, ko, elapsed in rows:
        ji, jo = loops.costs(ti, ko)
        best_jo = loops.best_outer(ti, ko)
        t = f"{elapsed:6.2f}s" if elapsed is not None else ""
        print(
            f"{name:<31} {ti[0]:8.5f} {ti[1]:8.4f} {ti[2]:8.5f} {ji:10.3e} {ji / best_ji:9.3f} "
            f"{ko:7.3f} {jo:10.3e} {jo / best_jo:9.3f} {t:>7}"
        )
    print(f"\npitch-rate SNR (std of the noise-free rate / noise std): {', '.join(snrs)}")
    print("J_i/best: over the least inner cost in the class; J_o/best: over the least outer cost with that row's")
    print("inner gains. time: the whole cascade tuning (both loops, instrument identification included).")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    run(parser.parse_args().seed)


if __name__ == "__main__":
    main()
