"""Shared by the thesis benchmarks: the true plant, reference models, costs and the result table."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from tuning import controllers, px4, reference, validate

TS = 0.004
THESIS_TABLE_6_6 = {  # (kp, ki, kd) inner, kp outer; kff = 0 throughout
    "thesis VRFT (6.6)": ((0.09143, 0.2067, 0.0016), 12.11),
    "thesis H∞ (6.6)": ((0.0849, 0.2138, 0.0014), 11.75),
    "thesis manual (6.6)": ((0.06, 0.1, 0.0010), 8.0),
}


def prbs(n: int, hold: int, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """±amplitude random binary sequence held ``hold`` samples."""
    levels = rng.choice([-amplitude, amplitude], size=n // hold + 1)
    return np.repeat(levels, hold)[:n]


def simulate(sys, u: np.ndarray) -> np.ndarray:
    """Zero-state response of a SISO discrete transfer function."""
    num, den = np.asarray(sys.num[0][0], float), np.asarray(sys.den[0][0], float)
    return signal.lfilter(np.concatenate([np.zeros(len(den) - len(num)), num]), den, u)


class Loops:
    """Plant (6.5) plus integrator, M_i = (6.2), M_o = (6.3), W_o = 9th-order Butterworth at 200 rad/s."""

    def __init__(self) -> None:
        self.P = px4.thesis_pitch_plant(TS)
        self.G = px4.integrator(TS)
        self.Mi = reference.second_order(56.0, 0.33, TS, delay=5)
        self.Mo = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)
        self.Wo = reference.butterworth(9, 200.0, TS)
        self.inner = controllers.px4_rate(TS)
        self.outer = controllers.proportional()

    def costs(self, theta_i, kp_o) -> tuple[float, float]:
        """(J_i, J_o) on the true plant; inf for an unstable loop."""
        Ti, To = validate.cascade_closed_loop(self.P, self.G, self.inner, theta_i, self.outer, [kp_o])
        if not validate.is_stable(Ti):
            return float("inf"), float("inf")
        ji = validate.model_matching_cost(Ti, self.Mi)
        jo = validate.model_matching_cost(To, self.Mo, self.Wo) if validate.is_stable(To) else float("inf")
        return ji, jo

    def stable(self, theta_i, kp_o) -> bool:
        Ti, To = validate.cascade_closed_loop(self.P, self.G, self.inner, theta_i, self.outer, [kp_o])
        return validate.is_stable(Ti) and validate.is_stable(To)

    def best_inner(self, start) -> tuple[np.ndarray, float]:
        """The least inner cost in the class, by Nelder–Mead from ``start``."""
        scale = np.abs(np.asarray(start, float))
        res = optimize.minimize(
            lambda x: self.costs(x * scale, 1.0)[0],
            np.ones(3),
            method="Nelder-Mead",
            options={"xatol": 1e-7, "fatol": 1e-14, "maxiter": 4000},
        )
        return res.x * scale, float(res.fun)

    def best_outer(self, theta_i, start: float) -> float:
        """The least outer cost with these inner gains."""
        res = optimize.minimize_scalar(
            lambda k: self.costs(theta_i, k)[1],
            bounds=(0.2 * start, 3.0 * start),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return float(res.fun)


@dataclass(frozen=True)
class Row:
    name: str
    theta_inner: tuple[float, ...]
    kp_outer: float
    seconds: float | None = None
    deviation: float | None = None  # largest relative gain change against a reference tuning
    failure: str | None = None  # why no gains came out


def print_table(
    loops: Loops, rows: list[Row], best_ji: float, stability: bool = False, width: int = 34, deviation: bool = False
) -> None:
    """Gains, costs on the true plant and ratios to the class optimum, one row per tuning."""
    head = (
        f"{'tuning':<{width}} {'kp_i':>8} {'ki_i':>8} {'kd_i':>8} {'J_i':>10} {'J_i/best':>9} "
        f"{'kp_o':>7} {'J_o':>10} {'J_o/best':>9}"
        + (f" {'stable':>6}" if stability else "")
        + (f" {'Δgain':>7}" if deviation else "")
        + f" {'time':>7}"
    )
    print(head)
    print("-" * len(head))
    for row in rows:
        if row.failure is not None:
            print(f"{row.name:<{width}} refused: {row.failure}")
            continue
        ti, ko = row.theta_inner, row.kp_outer
        ji, jo = loops.costs(ti, ko)
        # the row's own gain is a candidate: a search that wanders into instability cannot beat it
        best_jo = min(loops.best_outer(ti, ko), jo) if np.isfinite(ji) else float("inf")
        t = f"{row.seconds:6.2f}s" if row.seconds is not None else ""
        flag = f" {'yes' if loops.stable(ti, ko) else 'NO':>6}" if stability else ""
        dev = ""
        if deviation:
            dev = f" {100 * row.deviation:6.1f}%" if row.deviation is not None else f" {'':>7}"
        print(
            f"{row.name:<{width}} {ti[0]:8.5f} {ti[1]:8.4f} {ti[2]:8.5f} {ji:10.3e} {ji / best_ji:9.3f} "
            f"{ko:7.3f} {jo:10.3e} {jo / best_jo:9.3f}{flag}{dev} {t:>7}"
        )


def print_best_inner(best_theta_i: np.ndarray, best_ji: float) -> None:
    print(
        f"best in class, inner loop (direct optimisation on the true plant): kp={best_theta_i[0]:.5f} "
        f"ki={best_theta_i[1]:.5f} kd={best_theta_i[2]:.6f}  J_i={best_ji:.4e}\n"
    )


def main(run: Callable[[int], None], doc: str) -> None:
    """Command line of a benchmark: ``--seed N`` (default 0)."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    run(parser.parse_args().seed)
