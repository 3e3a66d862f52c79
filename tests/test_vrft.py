"""VRFT: exact recovery in the class, published anchors, instruments under noise, bad input."""

import control
import numpy as np
import pytest
from conftest import prbs, simulate

from tuning import controllers, px4, reference, validate, vrft
from tuning.exceptions import NonMinimumPhaseError, NotIdentifiableError, TuningInputError

TS = 0.004
PLANT = px4.thesis_pitch_plant()
F = reference.butterworth(4, 300.0, TS)  # a user shaping filter for the prefilter=F case


def _ideal_case(family, theta, n=5000, seed=1):
    M = validate.closed_loop(PLANT, family, theta)
    assert validate.is_stable(M)
    u = prbs(n, 5, 0.05, seed)
    return u, simulate(PLANT, u), M


FAMILIES = {
    "linear": (
        controllers.linear([1.0, control.tf([TS], [1, -1], TS), control.tf([1], [1, -0.5], TS)]),
        [0.05, 0.2, 0.01],
    ),
    "pid": (controllers.pid(TS), [0.05146, 0.1935, 0.0012]),
    "pi": (controllers.pid(TS, "pi"), [0.05, 0.2]),
    "px4": (controllers.px4_rate(TS), [0.09143, 0.2067, 0.0016]),
    "px4-ff": (controllers.px4_rate(TS, feedforward=True), [0.02, 0.09143, 0.2067, 0.0016]),
    "px4-ff-dfilter": (controllers.px4_rate(TS, feedforward=True, d_filter=30.0), [0.02, 0.09143, 0.2067, 0.0016]),
}


@pytest.mark.parametrize("name", sorted(FAMILIES))
@pytest.mark.parametrize("prefilter", ["optimal", "none", "F"])
def test_ideal_controller_in_the_class_is_recovered_exactly(name, prefilter):
    family, theta = FAMILIES[name]
    u, y, M = _ideal_case(family, theta)
    res = vrft.tune(u, y, M, family, prefilter=F if prefilter == "F" else prefilter)
    np.testing.assert_allclose(res.theta, theta, rtol=1e-7, atol=1e-12)
    assert res.cost < 1e-15
    assert set(res.gains) == set(family.names)


def test_d_filter_matters_for_kd():
    """A kd tuned without PX4's D-term filter is a different controller: it does not match."""
    with_filter = controllers.px4_rate(TS, d_filter=30.0)
    theta = [0.09143, 0.2067, 0.0016]
    u, y, M = _ideal_case(with_filter, theta)
    unfiltered = vrft.tune(u, y, M, controllers.px4_rate(TS))
    assert abs(unfiltered.gains["kd"] - theta[2]) > 0.05 * theta[2]
    assert unfiltered.cost > 1e-9


def test_result_controller_shapes():
    u, y, M = _ideal_case(*FAMILIES["px4-ff"])
    miso = vrft.tune(u, y, M, FAMILIES["px4-ff"][0]).controller
    assert (miso.noutputs, miso.ninputs) == (1, 2) and miso.dt == TS
    u, y, M = _ideal_case(*FAMILIES["pid"])
    siso = vrft.tune(u, y, M, FAMILIES["pid"][0]).controller
    assert (siso.noutputs, siso.ninputs) == (1, 1)


def test_bazanella_example_3_1():
    G = control.tf([0.5], [1, -0.9], 1.0)
    Td = control.tf([0.4], [1, -0.6], 1.0)
    fam = controllers.linear([control.tf([1, 0], [1, -1], 1.0), control.tf([1], [1, -1], 1.0)])
    u = np.random.default_rng(0).standard_normal(1000)
    np.testing.assert_allclose(vrft.tune(u, simulate(G, u), Td, fam).theta, [0.8, -0.72], rtol=1e-9)


def test_px4tuning_pid_anchor():
    G = control.tf([0.04, 0], [1, -1.7, 0.72], 1.0)  # 0.04 z⁻¹ / (1 − 1.7 z⁻¹ + 0.72 z⁻²)
    Td = control.tf([0.1], [1, -0.9], 1.0)  # 0.1 z⁻¹ / (1 − 0.9 z⁻¹)
    fam = controllers.linear([1.0, control.tf([1, 0], [1, -1], 1.0), control.tf([1, -1], [1, 0], 1.0)])
    u = np.random.default_rng(3).standard_normal(2000)
    np.testing.assert_allclose(vrft.tune(u, simulate(G, u), Td, fam).theta, [0.65, 0.05, 1.8], rtol=1e-9)


def test_campi_example_1_asymptotic_estimate():
    """With white input the asymptotic estimate is ⟨u_L, φ⟩/⟨φ, φ⟩ over impulse responses.

    A unit impulse has a white (flat) sample spectrum, so tuning on it gives that limit exactly:
    0.44496, which is Campi, Lecchini and Savaresi's printed 0.4456 to within 7e-4.
    """
    P = control.tf([1], [1, -0.6], 1.0)
    M = control.tf([0.6], [1, -0.4], 1.0)
    fam = controllers.linear([control.tf([1, 0], [1, -1], 1.0)])
    u = np.zeros(3000)
    u[0] = 1.0
    theta = vrft.tune(u, simulate(P, u), M, fam, trim=0).theta[0]
    assert theta == pytest.approx(0.44496350, abs=1e-6)  # the AR fit removes u's mean
    assert theta == pytest.approx(0.4456, abs=1e-3)


NOISE_SEEDS = [0, 1, 2, 3]


@pytest.fixture(scope="module")
def noisy_estimates():
    """PX4 MISO in the class, output noise 5 % of y's std: LS, repeated-experiment and ARX IV."""
    family, theta = FAMILIES["px4"]
    M = validate.closed_loop(PLANT, family, theta)
    out = {"ls": [], "repeated": [], "arx": []}
    for seed in NOISE_SEEDS:
        rng = np.random.default_rng(seed)
        u = prbs(15000, 5, 0.05, seed)
        y0 = simulate(PLANT, u)
        sd = 0.05 * np.std(y0)
        y, y2 = y0 + sd * rng.standard_normal(u.size), y0 + sd * rng.standard_normal(u.size)
        out["ls"].append(vrft.tune(u, y, M, family).theta)
        out["repeated"].append(vrft.tune(u, y, M, family, instrument=vrft.Repeated(y2)).theta)
        out["arx"].append(vrft.tune(u, y, M, family, instrument=vrft.ARX(5, 5)).theta)
    return np.array(theta), {k: np.array(v) for k, v in out.items()}


@pytest.mark.slow
def test_least_squares_is_visibly_biased_under_noise(noisy_estimates):
    theta, est = noisy_estimates
    rel = (est["ls"] - theta) / theta
    assert np.all(rel[:, 0] < -0.25)  # kp shrinks by more than a quarter on every seed


@pytest.mark.parametrize("instrument", ["repeated", "arx"])
def test_instruments_remove_the_bias(noisy_estimates, instrument):
    """Tolerance: kp, kd within 5 % and ki within 25 % on every seed; the seed mean within 2 %/10 %."""
    theta, est = noisy_estimates
    rel = np.abs((est[instrument] - theta) / theta)
    assert np.all(rel[:, [0, 2]] < 0.05)
    assert np.all(rel[:, 1] < 0.25)
    mean_rel = np.abs((est[instrument].mean(axis=0) - theta) / theta)
    assert np.all(mean_rel[[0, 2]] < 0.02) and mean_rel[1] < 0.10


def test_arx_instrument_with_the_thesis_orders_and_known_delay():
    family, theta = FAMILIES["px4"]
    u, y0, M = _ideal_case(family, theta, n=15000, seed=7)
    y = y0 + 0.05 * np.std(y0) * np.random.default_rng(7).standard_normal(u.size)
    res = vrft.tune(u, y, M, family, instrument=vrft.ARX(5, 5, 6))
    assert res.method == "ARX(5,5,6)"
    np.testing.assert_allclose(res.theta[[0, 2]], np.array(theta)[[0, 2]], rtol=0.05)


def test_oe_instrument_reaches_the_noise_free_estimate_when_m_is_not_in_the_class():
    """With M = (6.2) no PX4 gains match exactly, so an IV estimate depends on its instrument.

    The OE instrument's ŷ is so close to the noise-free output that the estimate equals the
    noise-free one; the thesis's ARX(5,5) instrument, biased under output noise, moves ki by > 10 %.
    """
    family = controllers.px4_rate(TS)
    M = reference.second_order(56.0, 0.33, TS, delay=5)
    u = prbs(15000, 5, 0.05, 0)
    y0 = simulate(PLANT, u)
    y = y0 + 0.005 * np.random.default_rng(0).standard_normal(u.size)
    clean = vrft.tune(u, y0, M, family).theta
    oe = vrft.tune(u, y, M, family, instrument=vrft.OE(5, 5)).theta
    arx = vrft.tune(u, y, M, family, instrument=vrft.ARX(5, 5)).theta
    np.testing.assert_allclose(oe, clean, rtol=5e-3)
    assert abs(arx[1] / clean[1] - 1) > 0.10


@pytest.mark.parametrize(("hold", "warned"), [(5, False), (25, True)])
def test_warns_when_the_excitation_leaves_a_gap_in_the_band_m_shapes(hold, warned):
    """A PRBS held 25 samples has its first spectral null at 63 rad/s, beside M's 56 rad/s."""
    family = controllers.px4_rate(TS)
    M = reference.second_order(56.0, 0.33, TS, delay=5)
    u = prbs(15000, hold, 0.05, 0)
    notes = vrft.tune(u, simulate(PLANT, u), M, family).warnings
    assert any("excitation's spectrum falls" in n for n in notes) is warned


def test_simulated_output_instrument_noise_free_is_exact():
    family, theta = FAMILIES["pid"]
    u, y, M = _ideal_case(family, theta)
    res = vrft.tune(u, y, M, family, instrument=vrft.SimulatedOutput(y))
    np.testing.assert_allclose(res.theta, theta, rtol=1e-7)


def test_delayed_model_with_zero_outside_unit_circle_works_and_none_is_refused():
    """(6.3) has a zero near −3.4: the optimal prefilter copes, prefilter='none' must refuse."""
    Mo = reference.second_order(45.0, 0.52, TS, delay=5, pole=45.0)
    u = prbs(5000, 5, 0.05, 2)
    y = simulate(PLANT, u)
    res = vrft.tune(u, y, Mo, controllers.pid(TS))
    assert np.all(np.isfinite(res.theta))
    with pytest.raises(NonMinimumPhaseError, match=r"zero at z = -3\.40"):
        vrft.tune(u, y, Mo, controllers.pid(TS), prefilter="none")


class TestBadInput:
    family, theta = FAMILIES["pid"]
    M = reference.second_order(56.0, 0.33, TS, delay=5)

    def test_lengths(self):
        with pytest.raises(TuningInputError, match=r"'u' has 100, 'y' has 99"):
            vrft.tune(np.ones(100), np.ones(99), self.M, self.family)

    def test_nan(self):
        y = np.ones(500)
        y[17] = np.nan
        with pytest.raises(TuningInputError, match=r"'y' has 1 NaN/inf samples \(first at index 17\)"):
            vrft.tune(np.ones(500), y, self.M, self.family)

    def test_too_few_samples(self):
        u = prbs(60, 1, 1.0, 0)
        with pytest.raises(TuningInputError, match="too few samples"):
            vrft.tune(u, simulate(PLANT, u), self.M, self.family)

    def test_rank_deficient_excitation_names_parameters(self):
        """One sinusoid spans two dimensions; a three-tap FIR controller needs three."""
        u = np.sin(2 * np.pi * 5.0 * TS * np.arange(4000))
        fam = controllers.linear([1.0, reference.pure_delay(1, TS), reference.pure_delay(2, TS)])
        with pytest.raises(NotIdentifiableError, match="theta0, theta1, theta2 cannot be identified") as info:
            vrft.tune(u, u, reference.pure_delay(1, TS), fam, prefilter=control.tf([1], [1], TS), trim=10)
        assert info.value.parameters == ("theta0", "theta1", "theta2")

    def test_duplicate_basis_is_not_identifiable(self):
        fam = controllers.linear([1.0, 1.0])
        u = prbs(3000, 3, 1.0, 0)
        with pytest.raises(NotIdentifiableError, match="theta0, theta1"):
            vrft.tune(u, simulate(PLANT, u), self.M, fam)

    def test_constant_input(self):
        with pytest.raises(NotIdentifiableError, match="no excitation"):
            vrft.tune(np.ones(3000), np.ones(3000), self.M, self.family)

    def test_noncausal_M(self):
        with pytest.raises(TuningInputError, match="M is not causal"):
            vrft.tune(np.ones(500), np.ones(500), control.tf([1, 0, 0], [1, -0.5], TS), self.family)

    def test_noncausal_W(self):
        with pytest.raises(TuningInputError, match="W is not causal"):
            vrft.tune(np.ones(500), np.ones(500), self.M, self.family, W=control.tf([1, 0], [1], TS))

    def test_unstable_M_and_W(self):
        with pytest.raises(TuningInputError, match="M is unstable"):
            vrft.tune(np.ones(500), np.ones(500), control.tf([1], [1, -1.2], TS), self.family)
        with pytest.raises(TuningInputError, match="W is unstable"):
            vrft.tune(np.ones(500), np.ones(500), self.M, self.family, W=control.tf([1], [1, -1.0], TS))

    def test_sample_time_mismatch(self):
        with pytest.raises(TuningInputError, match=r"built for Ts=0\.004"):
            vrft.tune(np.ones(500), np.ones(500), control.tf([0.5], [1, -0.5], 0.01), self.family)

    def test_unknown_prefilter(self):
        u = prbs(3000, 3, 1.0, 0)
        with pytest.raises(TuningInputError, match="prefilter must be"):
            vrft.tune(u, simulate(PLANT, u), self.M, self.family, prefilter="best")

    def test_instrument_on_a_constant_input_is_refused_naming_the_input(self):
        with pytest.raises(NotIdentifiableError, match="the input's own lags"):
            vrft.tune(np.ones(3000), np.linspace(0, 1, 3000), self.M, self.family, instrument=vrft.ARX(5, 5, 6))


@pytest.mark.parametrize("instrument", [vrft.ARX(5, 5, 6), vrft.OE(5, 5, 6)], ids=["ARX", "OE"])
def test_overparametrised_instrument_on_noise_free_data_tunes_with_lower_orders(instrument):
    """Plant (6.5) has 3 poles: a (5, 5) model of noise-free data is collinear, so the orders come down, said."""
    family, theta = FAMILIES["px4"]
    u, y, M = _ideal_case(family, theta)
    res = vrft.tune(u, y, M, family, instrument=instrument, certify=False)
    np.testing.assert_allclose(res.theta, theta, rtol=1e-6)
    assert any("over-parametrised" in w and "fitted with (" in w for w in res.warnings), res.warnings


def test_instrument_uncorrelated_with_the_regressors_is_refused():
    family, theta = FAMILIES["pid"]
    u, y, M = _ideal_case(family, theta)
    unrelated = simulate(PLANT, prbs(u.size, 5, 0.05, 99))
    with pytest.raises(NotIdentifiableError, match="uncorrelated with the regressors"):
        vrft.tune(u, y, M, family, instrument=vrft.SimulatedOutput(unrelated))
