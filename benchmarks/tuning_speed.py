"""Speed benchmark: the attitude cascade (rate + attitude loops) on 60 s of 250 Hz data, with and without certificates.

Data: plant (6.5) plus the integrator to the angle, the thesis's open-loop test-bed experiment
(±0.05 PRBS moment held 5 samples, rate noise σ = 0.03 rad/s, angle σ = 0.003 rad), and the
in-flight closed-loop experiment of benchmarks/thesis_closed_loop.py (same noise, ū on the
moment). Each configuration is tuned ``--repeat`` times (default 5); the median wall time is
printed with its ratio to the bare least-squares cascade measured in the same run, and each
stage's share of the certified runs, from cProfile's cumulative times: the instrument's model
(OE fits, PBSID), the certificate's own model, and the spectral estimates (Welch CSDs).

Reproduce:  python benchmarks/tuning_speed.py [--repeat N] [--seed N]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

import numpy as np
from _thesis import TS, Loops, prbs, simulate
from thesis_closed_loop import C_D, NOISE_LEVELS, _flight

from tuning import cascade, vrft
from tuning.instruments import forget_fits

DURATION = 60.0


def _stages(run) -> dict[str, float]:
    """Cumulative seconds of one run in each stage, from cProfile."""
    forget_fits()
    profile = cProfile.Profile()
    profile.enable()
    run()
    profile.disable()
    stats = pstats.Stats(profile).stats
    total = sum(tt for (_, _, tt, _, _) in stats.values())

    def cumulative(filename: str, function: str) -> float:
        return sum(ct for (f, _, name), (_, _, _, ct, _) in stats.items() if f.endswith(filename) and name == function)

    return {
        "instrument model": cumulative("_virtual_reference.py", "instrument_output")
        + cumulative("instruments.py", "cascade_outputs"),
        "certificate model": cumulative("certify.py", "plant_model"),
        "spectra": cumulative("_lti.py", "spectral_gain") + cumulative("_lti.py", "excited_band"),
        "total": total,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    loops = Loops()
    rng = np.random.default_rng(args.seed)
    n = round(DURATION / TS)
    u = prbs(n, 5, 0.05, rng)
    q0 = simulate(loops.P, u)
    q = q0 + 0.03 * rng.standard_normal(n)
    th = simulate(loops.G, q0) + 0.003 * rng.standard_normal(n)
    excitation = prbs(n, 5, 0.05, rng)
    flight = _flight(loops, excitation, "input", NOISE_LEVELS["noise σ=0.03"], args.seed + 1)
    closed = vrft.ClosedLoop(excitation, ((loops.inner, C_D[0]), (loops.outer, [C_D[1]])), where="input", delay=5)

    def tune(data, instrument, certify):
        return lambda: cascade.tune(
            *data,
            loops.Mi,
            loops.Mo,
            inner=loops.inner,
            outer=loops.outer,
            Wo=loops.Wo,
            instrument=instrument,
            certify=certify,
        )

    open_loop = (u, q, th)
    closed_loop = (flight.u, flight.y_inner, flight.y_outer)
    cases = [
        ("open loop, least squares, no certificate", tune(open_loop, None, False)),
        ("open loop, least squares, certified", tune(open_loop, None, True)),
        ("open loop, OE(5,5) instrument, certified", tune(open_loop, vrft.OE(5, 5), True)),
        ("closed loop, closed-loop IV, certified", tune(closed_loop, closed, True)),
    ]
    print(__doc__.split("\n\n")[0])
    print(f"\n{DURATION:.0f} s at {1 / TS:.0f} Hz ({n} samples), seed {args.seed}, median of {args.repeat} runs\n")
    head = (
        f"{'cascade (rate + attitude)':<44} {'time':>8} {'× bare':>7} {'instrument':>11} {'cert model':>11} "
        f"{'spectra':>8}  certificates"
    )
    print(head)
    print("-" * len(head))
    bare = None
    for name, run in cases:
        times = []
        for _ in range(args.repeat):
            forget_fits()  # each run fits its own instrument model (a bandwidth search reuses one)
            t0 = time.perf_counter()
            result = run()
            times.append(time.perf_counter() - t0)
        median = statistics.median(times)
        bare = bare or median
        shares = _stages(run)
        share = {k: 100 * v / shares["total"] for k, v in shares.items() if k != "total"}
        verdict = f"{result.inner.certificate.status} / {result.outer.certificate.status}"
        print(
            f"{name:<44} {median:7.3f}s {median / bare:7.1f} {share['instrument model']:10.0f}% "
            f"{share['certificate model']:10.0f}% {share['spectra']:7.0f}%  {verdict}"
        )
    print(
        "\nShares are of one profiled run (profiling slows it). The OE instrument's model is the inner certificate's"
        "\nmodel too (no second fit); the outer certificate needs no model of its own (the inner closed loop on that"
        "\nmodel). Wall times vary ±30 % on a loaded 2-core machine."
    )


if __name__ == "__main__":
    main()
