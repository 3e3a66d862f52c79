"""The stability gate: no false accepts over many noisy seeds, its verdict rules, and its errors."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import cascade, certify, controllers, px4, reference, validate, vrft

TS = 0.004
PLANT = px4.thesis_pitch_plant()
FAMILY = controllers.px4_rate(TS)
STABLE = [(0.0849, 0.2138, 0.0014), (0.09143, 0.2067, 0.0016), (0.06, 0.1, 0.001), (0.12, 0.2, 0.0025)]
UNSTABLE = [(0.15, 0.3, 0.003), (0.2, 0.3, 0.004), (0.13, 0.25, 0.0028), (0.3, 0.5, 0.002)]
# Destabilising only through the slow mode the integrator closes onto the plant's zero at z ≈ 0.9976
# (ki < 0): a real closed-loop pole at |z| = 1.00007–1.00076, 0.02–0.2 rad/s, below every excited bin.
SLOW_UNSTABLE = [(0.06, -0.02, 0.001), (0.08, -0.005, 0.0014), (0.09, -0.05, 0.0015)]
FLOWN = controllers.px4_rate(TS, d_filter=30.0)  # PX4's D term on the IMU_DGYRO_CUTOFF-filtered derivative
FLOWN_STABLE = [(0.06, 0.08, 0.0015), (0.0699, 0.17, 0.00147), (0.05, 0.2, 0.001)]
FLOWN_UNSTABLE = [(0.15, 0.2, 0.003), (0.2, 0.3, 0.004)]
SEEDS = range(10)


def _record(seed: int, hold: int = 5, noise: float = 0.03, skip: int = 0):
    """Open-loop PRBS data of plant (6.5); ``skip`` samples dropped from the start (it begins mid-response)."""
    rng = np.random.default_rng(seed)
    u = prbs(15000 + skip, hold, 0.05, seed)
    y = simulate(PLANT, u) + noise * rng.standard_normal(u.size)
    return u[skip:], y[skip:]


@pytest.fixture(scope="module")
def verdicts():
    """Every controller against every seed of open-loop data with 0.03 rad/s rate noise (SNR ≈ 50),
    and the flown (D-filtered) family on records that start mid-response, PRBS holds 1–5, noise 0.005–0.02."""
    out = {"stable": [], "unstable": []}
    for seed in SEEDS:
        u, y = _record(seed)
        model = certify.plant_model(u, y, TS)
        for key, group in (("stable", STABLE), ("unstable", UNSTABLE + SLOW_UNSTABLE)):
            for theta in group:
                out[key].append(certify.check(u, y, FAMILY, theta, TS, model=model))
        u, y = _record(100 + seed, hold=1 + seed % 5, noise=(0.005, 0.01, 0.02)[seed % 3], skip=125)
        model = certify.plant_model(u, y, TS)
        for key, group in (("stable", FLOWN_STABLE), ("unstable", FLOWN_UNSTABLE)):
            for theta in group:
                out[key].append(certify.check(u, y, FLOWN, theta, TS, model=model))
    return out


def test_the_controllers_are_what_they_are_said_to_be():
    for theta in STABLE:
        assert validate.is_stable(validate.closed_loop(PLANT, FAMILY, theta))
    for theta in UNSTABLE + SLOW_UNSTABLE:
        assert not validate.is_stable(validate.closed_loop(PLANT, FAMILY, theta))
    for theta in SLOW_UNSTABLE:  # unstable through one slow real mode only
        poles = validate.closed_loop(PLANT, FAMILY, theta).poles()
        assert np.sum(np.abs(poles) >= 1.0) == 1 and np.max(np.abs(np.log(poles[np.abs(poles) >= 1]))) / TS < 0.25
    for theta in FLOWN_STABLE:
        assert validate.is_stable(validate.closed_loop(PLANT, FLOWN, theta))
    for theta in FLOWN_UNSTABLE:
        assert not validate.is_stable(validate.closed_loop(PLANT, FLOWN, theta))


@pytest.mark.slow
def test_no_false_accepts(verdicts):
    """90 checks of destabilising controllers (30 of them only through a slow mode): none passes."""
    assert len(verdicts["unstable"]) == 90
    assert [c.status for c in verdicts["unstable"]].count("pass") == 0


def test_false_rejects_are_few(verdicts):
    """70 checks of stabilising controllers; observed: 70 pass (power ≥ 0.95 required)."""
    statuses = [c.status for c in verdicts["stable"]]
    assert len(statuses) == 70 and statuses.count("pass") >= 0.95 * 70
    passed = [c for c in verdicts["stable"] if c.passed]
    assert all(c.delta < c.threshold and c.margin > 0 for c in passed)
    # what decides is the upper bound: each passed check's bound at every resolved frequency is below 0.95
    for c in passed:
        upper = np.array([b for _, b in c.bounds])
        assert np.max(upper) >= c.threshold - c.margin - 1e-12 and c.confidence == 0.95
    # PRBS held 1–5 samples of 60 s: the low-frequency estimate resolves 0.42–1.3 rad/s, the band hundreds of rad/s
    lows = np.array([c.band[0] for c in passed])
    assert np.median(lows) < 0.5 and lows.max() < 1.3 and all(c.band[1] > 200.0 for c in passed)


@pytest.mark.slow
def test_a_slow_mode_the_data_do_not_resolve_is_not_decided_by_the_model():
    """The issue's seed-100 model: plant (6.5) with its slow zero 0.9976 misplaced at 1.0001 (an OE fit
    of a record that starts mid-response). The integrator closes onto it: the model loop has a pole at
    |z| ≈ 1.0001, 0.03 rad/s — below the 0.42 rad/s the record resolves. That is not a "fail"."""
    u, y = _record(0, hold=3, noise=0.01)
    num, den = (np.asarray(c[0][0], float) for c in (PLANT.num, PLANT.den))
    zeros = np.roots(num)
    moved = np.real(np.poly(np.where(np.abs(zeros - 0.99753) < 1e-4, 1.0001, zeros)))
    misplaced = control.tf(num[0] * moved, den, TS)  # the same high-frequency gain
    theta = FLOWN_STABLE[1]
    c = certify.check(u, y, FLOWN, theta, TS, model=misplaced)
    assert c.status == "uncertified"
    assert "model's guess" in c.reason and "rad/s" in c.reason and "record at least" in c.reason
    # the model the data support (the zero where the data put it) decides it: pass
    assert certify.check(u, y, FLOWN, theta, TS).status == "pass"
    # a mode that is unstable inside the resolved band is still a "fail"
    c = certify.check(u, y, FLOWN, FLOWN_UNSTABLE[0], TS)
    assert c.status == "fail" and "inside the" in c.reason


@pytest.mark.parametrize("seed", range(4))
def test_a_record_that_starts_mid_response_gives_the_plants_slow_zero(seed):
    """OE with the initial state fitted: the slow zero 0.99753 and pole pair 0.99521 to 1e-4 (they were
    0.9929/1.0001 and 0.9957 when the fit assumed the plant at rest)."""
    u, y = _record(seed, hold=3, noise=0.01, skip=125)
    model = certify.plant_model(u, y, TS)
    zeros, poles = model.zeros(), model.poles()
    assert np.min(np.abs(zeros - 0.99753)) < 1e-4
    assert np.sum(np.abs(np.abs(poles) - 0.99521) < 1e-4) == 2
    assert np.max(np.abs(poles)) < 1.0


def test_rules():
    u = prbs(15000, 5, 0.05, 0)
    y = simulate(PLANT, u) + 0.03 * np.random.default_rng(0).standard_normal(u.size)
    c = certify.check(u, y, FAMILY, STABLE[0], TS, plant_integrates=True)
    assert c.status == "uncertified" and "integrates" in c.reason
    # a slow excitation never reaches the loop's bandwidth: the data cannot decide
    lowpass = reference.butterworth(4, 2 * np.pi * 2.0, TS)  # white noise low-passed at 2 Hz
    slow = simulate(lowpass, np.random.default_rng(5).standard_normal(15000))
    c = certify.check(
        slow, simulate(PLANT, slow) + 0.03 * np.random.default_rng(1).standard_normal(15000), FAMILY, STABLE[2], TS
    )
    assert c.status == "uncertified" and "crossover" in c.reason


def test_every_result_carries_a_certificate_and_a_status():
    theta = np.array([0.09143, 0.2067, 0.0016])
    M = validate.closed_loop(PLANT, FAMILY, theta)
    u = prbs(15000, 5, 0.05, 2)
    y = simulate(PLANT, u) + 0.03 * np.random.default_rng(2).standard_normal(u.size)
    res = vrft.tune(u, y, M, FAMILY, instrument=vrft.OE(5, 5))
    assert res.certificate.status == "pass" and res.status == "recommended"
    siso = vrft.tune(
        u, y, reference.second_order(56.0, 0.6, TS, delay=5, zero=100.0), controllers.pid(TS), instrument=vrft.OE(5, 5)
    )
    assert siso.status in ("comparison only", "rejected")  # D on the error: stock PX4 cannot fly it
    unasked = vrft.tune(u, y, M, FAMILY, instrument=vrft.OE(5, 5), certify=False)
    assert unasked.status == "uncertified"


@pytest.mark.slow
def test_cascade_certifies_the_outer_loop_against_the_stable_remainder():
    inner, outer = FAMILY, controllers.proportional()
    Mi, Mo = validate.cascade_closed_loop(PLANT, px4.integrator(TS), inner, [0.09143, 0.2067, 0.0016], outer, [12.11])
    rng = np.random.default_rng(3)
    u = prbs(15000, 5, 0.05, 3)
    yi0 = simulate(PLANT, u)
    yi, yo = (
        yi0 + 0.03 * rng.standard_normal(u.size),
        simulate(px4.integrator(TS), yi0) + 0.003 * rng.standard_normal(u.size),
    )
    res = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer, instrument=vrft.OE(5, 5))
    assert res.inner.certificate.passed and res.outer.certificate.passed
    none = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer, instrument=vrft.OE(5, 5), outer_integrator=None)
    assert none.outer.status == "uncertified" and "integrates" in none.outer.certificate.reason
    # an outer output that is not the integral of the inner one: the factorisation is refused
    other = cascade.tune(u, yi, np.cumsum(yo), Mi, Mo, inner=inner, outer=outer, instrument=vrft.OE(5, 5))
    assert other.outer.status == "uncertified" and "not the integral" in other.outer.certificate.reason


def test_closed_loop_data_use_the_excitation():
    """In closed loop Φ_uε/Φ_u is biased by the fed-back noise; with ū as the spectral instrument it is not."""
    from tuning import simulation

    n = 15000
    rng = np.random.default_rng(4)
    ub = prbs(n, 5, 0.05, 4)
    exp = simulation.closed_loop_experiment(
        PLANT, (FAMILY, [0.06, 0.1, 0.001]), ub, noise_inner=0.03 * rng.standard_normal(n)
    )
    c = certify.check(exp.u, exp.y_inner, FAMILY, STABLE[1], TS, excitation=ub)
    assert c.status == "pass"
    bad = certify.check(exp.u, exp.y_inner, FAMILY, UNSTABLE[0], TS, excitation=ub)
    assert bad.status == "fail"
    assert isinstance(certify.plant_model(exp.u, exp.y_inner, TS, excitation=ub), control.TransferFunction)


def test_feedback_filters_equal_the_polynomial_closed_loop_where_that_is_well_posed():
    """M_c and K/(1 + KG) from the interconnection's eigenvalues and transmission zeros (used because the
    polynomial 1 + KG loses its clustered roots near z = 1: tests/test_tuning_from_logs.py's position loop)
    agree with the polynomial route on a well-conditioned loop, delay (relative degree 2) included."""
    from tuning._lti import as_state_space, feedback_filters, lfilter

    K = (np.array([0.1, -0.05]), np.array([1.0, -1.0]))  # PI
    G = (np.array([0.2]), np.array([1.0, -0.8, 0.0]))  # 0.2/(z² − 0.8z)
    num = np.polymul(K[0], G[0])
    den = np.polyadd(np.polymul(K[1], G[1]), num)
    poles, loop, sensitivity = feedback_filters(K, as_state_space(G))
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(np.roots(den)), atol=1e-12)
    u = np.random.default_rng(0).standard_normal(500)
    np.testing.assert_allclose(loop(u), lfilter((num, den), u), atol=1e-12)
    np.testing.assert_allclose(sensitivity(u), lfilter((np.polymul(K[0], G[1]), den), u), atol=1e-12)


@pytest.mark.parametrize("feedthrough", [0.0, 0.05], ids=["strictly-proper", "feedthrough"])
def test_the_outer_loops_remainder_realisation_is_the_inner_closed_loop(feedthrough):
    """family_closed_loop (one realisation of u = C_r·r − C_y·y around G) has the closed loop's response."""
    from tuning._lti import as_poly, as_state_space, family_closed_loop, freqresp, state_space_freqresp

    fam, theta = controllers.px4_rate(TS, d_filter=30.0), [0.06, 0.08, 0.0015]
    G = control.tf([feedthrough, 0.2, 0.1], [1, -0.9, 0.1], TS)
    w = np.linspace(0.1, 700.0, 50)
    realised = state_space_freqresp(family_closed_loop(as_state_space(G), fam.paths(theta)), w, TS)
    np.testing.assert_allclose(realised, freqresp(as_poly(validate.closed_loop(G, fam, theta)), w, TS), atol=1e-9)


# ------------------------------------------------------------------------------------------------ the zoo
def _zoo_gain_sets(aircraft, rng, n: int = 60):
    """(destabilising, well-margined) PX4 rate gains for ``aircraft``, judged on its true plant."""
    from simulate import zoo

    G, base = aircraft.plant(TS), np.array(aircraft.untuned_rate_gains(TS))
    bad, good = [], []
    for _ in range(n):
        theta = base * np.array([rng.uniform(0.3, 8.0), rng.uniform(0.0, 4.0), 0.0])
        theta[2] = rng.uniform(0.0, 0.05) * theta[0]
        score = validate.loop_figures(G, zoo._px4_family(TS), theta)
        if not score.stable:
            bad.append(theta)
        else:
            from tuning import scorecard

            s = scorecard.score(G, zoo._px4_family(TS), theta)
            if s.phase_margin >= 30.0 and s.gain_margin >= 6.0:
                good.append(theta)
    return bad[:12], good[:12]


@pytest.fixture(scope="module")
def zoo_verdicts():
    """Each zoo aircraft flown in closed loop with a torque PRBS (two seeds, gyro noise 0.01 and 0.03 rad/s),
    and gain sets drawn around its untuned gains, certified on those data."""
    from simulate import zoo
    from simulate.flight import simulate_flight

    out = {"unstable": [], "stable": []}
    for k, aircraft in enumerate(zoo.AIRCRAFT.values()):
        bad, good = _zoo_gain_sets(aircraft, np.random.default_rng(k))
        for seed, noise in ((k, 0.01), (100 + k, 0.03)):
            flight = simulate_flight(
                zoo.zoo_scenario(aircraft, "inflight-torque"),
                plant=aircraft.plant(TS),
                parameters=aircraft.px4_parameters(),
                seed=seed,
                gyro_noise=noise,
                lead=0.0,
            )
            s = flight.signals
            u, y, x = s["tau_y"], s["q"], s["excitation"]
            model = certify.plant_model(u, y, TS, excitation=x)
            for key, group in (("unstable", bad), ("stable", good)):
                out[key] += [
                    (aircraft.name, certify.check(u, y, FLOWN, th, TS, model=model, excitation=x)) for th in group
                ]
    return out


@pytest.mark.slow
def test_no_false_pass_over_the_zoo(zoo_verdicts):
    """At least 100 destabilising gain sets over the nine aircraft: none passes."""
    verdicts = zoo_verdicts["unstable"]
    assert len(verdicts) >= 100 and len({name for name, _ in verdicts}) >= 8
    assert [name for name, c in verdicts if c.status == "pass"] == []


@pytest.mark.slow
def test_power_over_the_zoo(zoo_verdicts):
    """Stabilising gain sets with ≥ 30° and ≥ 6 dB on the true plant: ≥ 95 % pass."""
    verdicts = zoo_verdicts["stable"]
    passed = [c.status == "pass" for _, c in verdicts]
    assert len(verdicts) >= 100 and np.mean(passed) >= 0.95, [(n, c.reason) for n, c in verdicts if not c.passed][:5]
