"""Quality benchmark: the thesis's SISO comparison — VRFT, CbT and unfalsification — on plant (6.5), gated.

The thesis's open-loop test-bed experiment (PRBS pitching moment, 250 Hz, 60 s) on plant (6.5) plus
the integrator to the pitch angle, with measurement noise. The SISO PID of thesis section 3.4
(D on the error) and the attitude P are tuned with the reference models of thesis table 6.2:
VRFT and CbT with M_i = (56 rad/s, ξ 0.6, zero at 100 rad/s), W_i = Butterworth(9, 500 rad/s);
VRFT outer (43, 0.6, pole 70), CbT outer (36, 0.8, pole 70), both with W_o = Butterworth(9, 100);
unfalsification inner with the same M_i and Q from an OE plant estimate (thesis section 2.4.1),
its outer loop by VRFT with (52, 0.3, pole 70). For each tuning and for the thesis's published
gains (tables 6.4 and 6.7): stability and model-matching cost on the true plant, the ratio to
the class optimum, and ddtune's data-driven certificate (tuning.certify) on the same data.
Then the bandwidth search: the largest inner ω_n whose VRFT tuning the gate certifies, next to
the true stability limit found by brute force on the true plant.

Reproduce:  python benchmarks/thesis_siso.py            (seed 0; --seed N for another draw)
"""

from __future__ import annotations

import time

import numpy as np
from _thesis import TS, main, prbs, simulate
from scipy import optimize

from tuning import cascade, certify, controllers, px4, reference, unfalsify, validate, vrft
from tuning.exceptions import TuningInputError

DURATION = 60.0
NOISE_RATE, NOISE_ANGLE = 0.005, 0.0005  # rad/s, rad: the thesis's test-bed data had a high SNR
P, G = px4.thesis_pitch_plant(TS), px4.integrator(TS)
PID, PROP = controllers.pid(TS), controllers.proportional()
W_I, W_O = reference.butterworth(9, 500.0, TS), reference.butterworth(9, 100.0, TS)
M_I = reference.second_order(56.0, 0.6, TS, delay=5, zero=100.0)
M_O = {
    "VRFT": reference.second_order(43.0, 0.6, TS, delay=5, pole=70.0),
    "CbT": reference.second_order(36.0, 0.8, TS, delay=5, pole=70.0),
    "unfalsification": reference.second_order(52.0, 0.3, TS, delay=5, pole=70.0),
}
PUBLISHED = [  # (row, method whose reference models apply, inner (kp, ki, kd), outer kp or None)
    ("thesis VRFT (6.7)", "VRFT", (0.05146, 0.1935, 0.0012), 12.78),
    ("thesis CbT (6.7)", "CbT", (0.04696, 0.06792, 0.00091), 12.92),
    ("thesis unfalsification (6.7)", "unfalsification", (0.06280, 0.3303, 0.0017), 14.10),
    ("thesis unfalsif. δ=0 (6.4)", "unfalsification", (0.02936, 0.1763, 0.0010), None),
    ("thesis unfalsif. ωn=65 (6.4)", "unfalsification", (0.06940, 0.2741, 0.0010), None),
]


def _costs(theta_i, kp_o, method):
    Ti, To = validate.cascade_closed_loop(P, G, PID, theta_i, PROP, [kp_o if kp_o else 1.0])
    if not validate.is_stable(Ti):
        return float("inf"), float("inf"), False
    ji = validate.model_matching_cost(Ti, M_I, W_I)
    if kp_o is None:
        return ji, float("nan"), True
    stable = validate.is_stable(To)
    return ji, validate.model_matching_cost(To, M_O[method], W_O) if stable else float("inf"), stable


def _best_inner():
    res = optimize.minimize(
        lambda x: _costs(x * [0.05, 0.2, 0.001], None, "VRFT")[0],
        np.ones(3),
        method="Nelder-Mead",
        options={"xatol": 1e-7, "fatol": 1e-14, "maxiter": 4000},
    )
    return res.x * [0.05, 0.2, 0.001], float(res.fun)


def run(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = round(DURATION / TS)
    u = prbs(n, 5, 0.05, rng)
    q0 = simulate(P, u)
    q, th = q0 + NOISE_RATE * rng.standard_normal(n), simulate(G, q0) + NOISE_ANGLE * rng.standard_normal(n)
    model = certify.plant_model(u, q, TS)
    rows = []

    t0 = time.perf_counter()
    res = cascade.tune(u, q, th, M_I, M_O["VRFT"], inner=PID, outer=PROP, Wi=W_I, Wo=W_O, instrument=vrft.OE(5, 5))
    rows.append(("ddtune VRFT, OE(5,5)", "VRFT", res.inner, res.outer, time.perf_counter() - t0))
    t0 = time.perf_counter()
    res = cascade.tune(u, q, th, M_I, M_O["CbT"], inner=PID, outer=PROP, Wi=W_I, Wo=W_O, method="cbt")
    rows.append(("ddtune CbT", "CbT", res.inner, res.outer, time.perf_counter() - t0))
    t0 = time.perf_counter()
    inner = unfalsify.tune(u, q, M_I, unfalsify.build_q(u, q, M_I, model=model))
    rbar = cascade.inner_reference(u, q, PID, inner.theta)
    y_hat, _ = vrft.OE(5, 5, None, 1).output(u, th, TS)  # the outer instrument from the exogenous u
    outer = vrft.tune(
        rbar, th, M_O["unfalsification"], PROP, W=W_O, instrument=vrft.SimulatedOutput(y_hat), certify=False
    )
    outer = cascade.certify_pair(inner, outer, u, q, th).outer
    rows.append(
        (f"ddtune unfalsification δ={inner.delta:g}", "unfalsification", inner, outer, time.perf_counter() - t0)
    )

    best_theta, best_ji = _best_inner()
    print(__doc__.split("\n\n")[0])
    print(
        f"\nexperiment: {DURATION:.0f} s at {1 / TS:.0f} Hz, PRBS ±0.05 held 5, seed {seed}; noise std rate "
        f"{NOISE_RATE} rad/s, angle {NOISE_ANGLE} rad"
    )
    print(
        f"best SISO PID for M_i, W_i on the true plant: kp={best_theta[0]:.5f} ki={best_theta[1]:.4f} "
        f"kd={best_theta[2]:.6f}  J_i={best_ji:.4e}\n"
    )
    head = (
        f"{'tuning':<34} {'kp_i':>8} {'ki_i':>8} {'kd_i':>8} {'J_i/best':>9} {'certificate':>18} "
        f"{'kp_o':>7} {'J_o':>10} {'stable':>6} {'status':>16} {'time':>6}"
    )
    print(head)
    print("-" * len(head))
    for name, method, ri, ro, seconds in rows:
        ji, jo, stable = _costs(ri.theta, float(ro.theta[0]), method)
        cert = f"{ri.certificate.status} {ri.certificate.margin:+.2f}"
        status = f"{ri.status}/{ro.status}"
        print(
            f"{name:<34} {ri.theta[0]:8.5f} {ri.theta[1]:8.4f} {ri.theta[2]:8.5f} {ji / best_ji:9.3f} "
            f"{cert:>18} {ro.theta[0]:7.3f} {jo:10.3e} {'yes' if stable else 'NO':>6} {status:>16} {seconds:5.1f}s"
        )
    for name, method, theta_i, kp_o in PUBLISHED:
        ji, jo, stable = _costs(theta_i, kp_o, method)
        c = certify.check(u, q, PID, theta_i, TS, model=model)
        ko = f"{kp_o:7.3f}" if kp_o else f"{'':>7}"
        jo_text = f"{jo:10.3e}" if kp_o else f"{'':>10}"
        print(
            f"{name:<34} {theta_i[0]:8.5f} {theta_i[1]:8.4f} {theta_i[2]:8.5f} {ji / best_ji:9.3f} "
            f"{c.status + f' {c.margin:+.2f}':>18} {ko} {jo_text} {'yes' if stable else 'NO':>6}"
        )
    print("\nJ_i/best: inner cost (M_i, W_i) over the class optimum; J_o with each method's M_o, W_o. certificate:")
    print("the gate's verdict on the inner loop and its margin (threshold − estimated ‖Δ‖∞); status: inner/outer.")
    _bandwidth(u, q, model)


def _bandwidth(u, q, model) -> None:
    def tune(wn):
        M = reference.second_order(wn, 0.6, TS, delay=5, zero=100.0)
        return vrft.tune(u, q, M, PID, W=W_I, instrument=vrft.OE(5, 5), plant_model=model)

    t0 = time.perf_counter()
    search = reference.search_bandwidth(tune, bounds=(20.0, 300.0))
    seconds = time.perf_counter() - t0
    limit = None
    for wn in np.arange(20.0, 300.0, 1.0):  # brute force on the true plant
        M = reference.second_order(wn, 0.6, TS, delay=5, zero=100.0)
        try:
            theta = vrft.tune(u, q, M, PID, W=W_I, instrument=vrft.OE(5, 5), certify=False).theta
        except TuningInputError:
            break
        if not validate.is_stable(validate.closed_loop(P, PID, theta)):
            limit = wn
            break
    print(
        f"\nbandwidth search (VRFT, SISO PID inner, ξ 0.6, zero 100 rad/s, ω_n in [20, 300] rad/s): certified "
        f"limit ω_n = {search.wn:.1f} rad/s after {len(search.trace)} tunings ({seconds:.1f} s);"
    )
    print(
        f"true limit (brute force, 1 rad/s steps, same data): VRFT first destabilises the true plant at "
        f"ω_n = {limit:.0f} rad/s"
        if limit
        else "true limit: none found below 300 rad/s"
    )
    print("trace: " + ", ".join(f"{s.wn:.1f}{'✓' if s.passed else '✗'}" for s in search.trace))
    # Thesis figures 6.9–6.11: beyond VRFT's limit the unfalsified controller, with Q built once for
    # the achievable 56 rad/s model, stays stable, and the norm falls below 0.95 as δ is halved.
    Q = unfalsify.build_q(u, q, M_I, model=model)
    for wn in (limit or 100.0, 130.0):
        res = unfalsify.tune(u, q, reference.second_order(wn, 0.6, TS, delay=5, zero=100.0), Q)
        stable = validate.is_stable(validate.closed_loop(P, PID, res.theta))
        steps = ", ".join(f"δ={d:g}: {norm:.3f}" for d, _, norm in res.trace)
        print(
            f"unfalsification at ω_n = {wn:.0f} rad/s: gains {np.round(res.theta, 5).tolist()}, stable on the true "
            f"plant: {'yes' if stable else 'NO'}; ‖QΔ_Q‖∞ by δ: {steps}"
        )


if __name__ == "__main__":
    main(run, __doc__)
