"""PX4 control laws against REFERENCES.md section 1, and the parameter mapping per version."""

import control
import numpy as np
import pytest

from tuning import controllers, px4, validate
from tuning.exceptions import TuningInputError

TS = 0.004


class TestRateStep:
    g = px4.RateGains(p=0.15, i=0.2, d=0.003, ff=0.05, k=2.0, int_lim=0.3)

    def test_hand_computed_step(self):
        # e = 0.5 − 0.2 = 0.3; τ = K·P·e + ι − K·D·ω̇ + FF·r = 2·0.15·0.3 + 0.01 − 2·0.003·4 + 0.05·0.5
        tau, s = px4.rate_step(px4.RateState(0.01), 0.5, 0.2, 4.0, self.g, TS)
        assert tau == pytest.approx(0.09 + 0.01 - 0.024 + 0.025, abs=1e-15)
        phi = 1 - (0.3 / np.radians(400.0)) ** 2
        assert s.integral == pytest.approx(0.01 + phi * 2 * 0.2 * 0.3 * TS, abs=1e-15)

    def test_integral_lags_one_sample(self):
        tau0, s = px4.rate_step(px4.RateState(), 1.0, 0.0, 0.0, self.g, TS)
        tau1, _ = px4.rate_step(s, 1.0, 0.0, 0.0, self.g, TS)
        assert tau0 == pytest.approx(2 * 0.15 + 0.05)  # no integral yet
        assert tau1 - tau0 == pytest.approx(s.integral)

    def test_iterm_factor_vanishes_beyond_400_deg_per_s(self):
        _, s = px4.rate_step(px4.RateState(0.1), np.radians(450.0), 0.0, 0.0, self.g, TS)
        assert s.integral == 0.1

    def test_clamp_and_anti_windup(self):
        _, s = px4.rate_step(px4.RateState(0.2999), 1.0, 0.0, 0.0, self.g, 1.0)
        assert s.integral == 0.3
        _, s = px4.rate_step(px4.RateState(0.1), 1.0, 0.0, 0.0, self.g, TS, saturated_positive=True)
        assert s.integral == 0.1
        _, s = px4.rate_step(px4.RateState(0.1), -1.0, 0.0, 0.0, self.g, TS, saturated_positive=True)
        assert s.integral < 0.1

    def test_vectorised_axes(self):
        tau, _ = px4.rate_step(
            px4.RateState(np.zeros(3)), np.array([1.0, 0.0, -1.0]), np.zeros(3), np.zeros(3), self.g, TS
        )
        np.testing.assert_allclose(tau, [0.35, 0.0, -0.35])

    def test_closed_loop_matches_the_px4_rate_family(self):
        """Small-signal loop with rate_step on plant (6.5) equals validate.closed_loop of px4_rate."""
        plant = px4.thesis_pitch_plant()
        ss = control.ss(plant)
        A, B, C = np.asarray(ss.A), np.asarray(ss.B).ravel(), np.asarray(ss.C).ravel()
        gains = px4.RateGains(p=0.045, i=0.1, d=0.0008, ff=0.01, k=2.0, int_lim=10.0)
        n = 600
        r = np.where(np.arange(n) >= 10, 1e-3, 0.0)
        x, state, y_prev = np.zeros(A.shape[0]), px4.RateState(), 0.0
        y = np.zeros(n)
        for k in range(n):
            y[k] = C @ x
            tau, state = px4.rate_step(state, r[k], y[k], (y[k] - y_prev) / TS, gains, TS)
            y_prev = y[k]
            x = A @ x + B * tau
        fam = controllers.px4_rate(TS, feedforward=True)
        T = validate.closed_loop(plant, fam, [0.01, 0.09, 0.2, 0.0016])
        y_lin = control.forced_response(T, U=r).outputs
        np.testing.assert_allclose(y, y_lin, atol=1e-3 * 1e-3)  # iterm factor: relative 1e-8 at e ≤ 1e-3


def test_attitude_step_small_angle_and_canonical():
    q_sp = [np.cos(0.01), 0.0, np.sin(0.01), 0.0]  # 0.02 rad nose up
    rate = px4.attitude_step([1, 0, 0, 0], q_sp, [6.5, 6.0, 2.8])
    assert rate[1] == pytest.approx(6.0 * 0.02, rel=1e-4)
    assert rate[0] == 0.0 and rate[2] == 0.0
    # −q is the same attitude: the canonical error takes the short way round
    np.testing.assert_allclose(px4.attitude_step([-1, 0, 0, 0], q_sp, [6.5, 6.0, 2.8]), rate, atol=1e-15)
    np.testing.assert_allclose(
        px4.attitude_step([1, 0, 0, 0], q_sp, [6.5, 6.0, 2.8], rate_max=[1, 0.1, 1]), [0, 0.1, 0]
    )


def test_velocity_and_position_steps():
    g = px4.VelocityGains(p=1.8, i=0.4, d=0.2)
    acc, s = px4.velocity_step(px4.VelocityState(0.1), 1.0, 0.5, 2.0, g, 0.02, acc_ff=0.3)
    assert acc == pytest.approx(0.3 + 1.8 * 0.5 + 0.1 - 0.2 * 2.0)
    assert s.integral == pytest.approx(0.1 + 0.4 * 0.5 * 0.02)
    assert px4.position_step(1.0, 0.0, 0.95, vel_ff=0.5) == pytest.approx(1.45)
    assert px4.position_step(10.0, 0.0, 0.95, vel_max=2.0) == 2.0


def test_tilt_from_acceleration_signs_and_small_angle():
    roll, pitch = px4.tilt_from_acceleration(1.0, 0.0)
    assert roll == 0.0 and pitch == pytest.approx(-1.0 / px4.GRAVITY, rel=4e-3)  # forward: nose down
    roll, pitch = px4.tilt_from_acceleration(0.0, 1.0)
    assert pitch == 0.0 and roll == pytest.approx(1.0 / px4.GRAVITY, rel=4e-3)  # right: right side down
    roll, pitch = px4.tilt_from_acceleration(px4.GRAVITY, 0.0)
    assert pitch == pytest.approx(-np.pi / 4)


class TestParameters:
    def test_rate_names_and_k_rule(self):
        p = px4.parameters("roll-rate", {"kp": 0.3, "ki": 0.4, "kd": 0.006, "kff": 0.05}, version="v1.14.0", rate_k=2.0)
        assert p == {
            "MC_ROLLRATE_P": 0.15,
            "MC_ROLLRATE_I": 0.2,
            "MC_ROLLRATE_D": 0.003,
            "MC_ROLLRATE_FF": 0.05,
            "MC_ROLLRATE_K": 2.0,
        }

    def test_rate_before_k_existed(self):
        p = px4.parameters("yaw-rate", {"kp": 0.2}, version="v1.9.2")
        assert p == {"MC_YAWRATE_P": 0.2}
        with pytest.raises(TuningInputError, match="has no MC_\\*RATE_K"):
            px4.parameters("yaw-rate", {"kp": 0.2}, version="v1.9.2", rate_k=1.5)

    def test_loop_name_spellings(self):
        want = {"MC_PITCH_P": 6.0}
        for name in ("pitch-attitude", "pitch_attitude", "Pitch attitude"):
            assert px4.parameters(name, {"kp": 6.0}, version="v1.14") == want

    def test_attitude_and_position(self):
        assert px4.parameters("pitch-attitude", {"kp": 12.11}, version="1.14") == {"MC_PITCH_P": 12.11}
        assert px4.parameters("y-position", {"kp": 0.77}, version="1.14") == {"MPC_XY_P": 0.77}
        assert px4.parameters("z-position", {"kp": 1.0}, version="1.8") == {"MPC_Z_P": 1.0}

    def test_velocity_units_since_v1_11(self):
        # thesis table 6.10 (pitch radians per m/s, sign of the NED x axis): PX4 m/s² per m/s = −g · gain
        p = px4.parameters(
            "x-velocity", {"kp": -0.1806, "ki": -0.05906, "kd": -0.02172}, version="v1.11.0", units="pitch"
        )
        assert p["MPC_XY_VEL_P_ACC"] == pytest.approx(0.1806 * px4.GRAVITY)
        assert p["MPC_XY_VEL_I_ACC"] == pytest.approx(0.05906 * px4.GRAVITY)
        assert p["MPC_XY_VEL_D_ACC"] == pytest.approx(0.02172 * px4.GRAVITY)
        p = px4.parameters("y-velocity", {"kp": 0.1}, version="v1.12", units="pitch")
        assert p == {"MPC_XY_VEL_P_ACC": pytest.approx(0.1 * px4.GRAVITY)}  # roll right → +y: no sign flip

    def test_velocity_before_v1_11_is_thrust_per_m_s(self):
        p = px4.parameters("z-velocity", {"kp": 4.0, "ki": 2.0, "kd": 0.0}, version="v1.10.1", hover_thrust=0.5)
        assert p == {
            "MPC_Z_VEL_P": pytest.approx(4.0 * 0.5 / px4.GRAVITY),
            "MPC_Z_VEL_I": pytest.approx(2.0 * 0.5 / px4.GRAVITY),
            "MPC_Z_VEL_D": 0.0,
        }
        # the v1.11 migration factor g/0.5 ≈ 20
        assert px4.GRAVITY / 0.5 == pytest.approx(20, rel=0.02)

    @pytest.mark.parametrize(
        ("loop", "gains", "kwargs"),
        [
            ("pitch-rate", {"kp": 0.09143, "ki": 0.2067, "kd": 0.0016, "kff": 0.01}, {"rate_k": 1.7}),
            ("x-velocity", {"kp": -0.1806, "ki": -0.05906, "kd": -0.02172}, {"units": "pitch"}),
            ("z-velocity", {"kp": 4.0, "ki": 2.0, "kd": 0.1}, {}),
            ("x-position", {"kp": 0.77}, {}),
        ],
    )
    @pytest.mark.parametrize("version", ["v1.8.0", "v1.10.0", "v1.11.3", "v1.17.0"])
    def test_round_trip(self, loop, gains, kwargs, version):
        if px4.parse_version(version) < (1, 10, 0) and "rate_k" in kwargs:
            kwargs = {}
        params = px4.parameters(loop, gains, version=version, **kwargs)
        back = px4.gains_from_parameters(
            loop, params, version=version, **{k: v for k, v in kwargs.items() if k != "rate_k"}
        )
        assert back == pytest.approx(gains, rel=1e-12)

    def test_errors(self):
        with pytest.raises(TuningInputError, match="no feed-forward gain"):
            px4.parameters("x-velocity", {"kp": 1.0, "kff": 0.1}, version="v1.14")
        with pytest.raises(TuningInputError, match="unknown loop 'pitch'"):
            px4.parameters("pitch", {"kp": 1.0}, version="v1.14")
        with pytest.raises(TuningInputError, match="cannot read a PX4 version"):
            px4.parameters("pitch-rate", {"kp": 1.0}, version="latest")
        with pytest.raises(TuningInputError, match="units='pitch' applies to x/y"):
            px4.parameters("z-velocity", {"kp": 1.0}, version="v1.14", units="pitch")
        with pytest.raises(TuningInputError, match="do not exist"):
            px4.parameters("pitch-attitude", {"kp": 1.0, "ki": 0.1}, version="v1.14")


def test_parse_version_forms():
    assert px4.parse_version("v1.14.0-rc1") == (1, 14, 0)
    assert px4.parse_version((1, 11)) == (1, 11, 0)
    assert px4.parse_version((1 << 24) | (13 << 16) | (2 << 8) | 255) == (1, 13, 2)


def test_thesis_plant():
    P = px4.thesis_pitch_plant()
    assert float(P.dcgain()) == pytest.approx(4.5, abs=0.01)
    assert len(np.asarray(P.den[0][0])) - 1 == 8  # third order plus the 5-sample delay
    with pytest.raises(TuningInputError, match=r"identified at Ts = 0\.004"):
        px4.thesis_pitch_plant(0.002)


def _px4_rate_loop_log(excitation, gains, rate_sp):
    """PX4's rate loop on plant (6.5), sample by sample; returns the float32 log it would write."""
    ss = control.ss(px4.thesis_pitch_plant())
    A, B, C = np.asarray(ss.A), np.asarray(ss.B).ravel(), np.asarray(ss.C).ravel()
    D = controllers.d_term_filter(30.0, TS)
    bq, aq = np.asarray(D.num[0][0], float), np.asarray(D.den[0][0], float)
    x, state = np.zeros(A.shape[0]), px4.RateState()
    n = excitation.size
    log = {k: np.zeros(n) for k in ("torque", "rate", "rate_dot")}
    w_hist, d_raw, d_filt = [0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for k in range(n):
        w = C @ x
        raw = (w - w_hist[-1]) / TS  # derivative, then PX4's D-term biquad (IMU_DGYRO_CUTOFF)
        d_raw = [raw, *d_raw[:2]]
        filt = (bq @ np.array(d_raw) - aq[1:] @ np.array(d_filt[:2])) / aq[0]
        d_filt = [filt, *d_filt[:2]]
        w_hist.append(w)
        tau, state = px4.rate_step(state, rate_sp[k], w, filt, gains, TS)
        u = tau + excitation[k]
        log["torque"][k], log["rate"][k], log["rate_dot"][k] = u, w, filt
        x = A @ x + B * u
    return {k: v.astype(np.float32) for k, v in log.items()}


@pytest.mark.parametrize("int_lim", [10.0, 0.02])  # the second one clamps the integrator
def test_reconstruct_excitation_to_float32_precision(int_lim):
    gains = px4.RateGains(p=0.03, i=0.05, d=0.0005, ff=0.02, k=2.0, int_lim=int_lim)
    rng = np.random.default_rng(0)
    n = 4000
    excitation = np.repeat(rng.choice([-0.05, 0.05], n // 5), 5)
    rate_sp = np.repeat(rng.choice([-2.0, 0.0, 2.0], n // 200), 200).astype(np.float32)  # big: φ < 1
    log = _px4_rate_loop_log(excitation, gains, rate_sp)
    got = px4.reconstruct_excitation(log["torque"], rate_sp, log["rate"], log["rate_dot"], gains, TS)
    scale = np.max(np.abs(log["torque"]))
    assert np.max(np.abs(got - excitation)) < 2 * np.finfo(np.float32).eps * scale  # the log's own rounding


def test_reconstruct_excitation_with_an_unknown_initial_integral():
    gains = px4.RateGains(p=0.03, i=0.05, d=0.0005)
    n = 2000
    excitation = np.repeat(np.random.default_rng(1).choice([-0.05, 0.05], n // 5), 5)
    excitation -= excitation.mean()
    log = _px4_rate_loop_log(excitation, gains, np.zeros(n))
    shifted = log["torque"].astype(float) + 0.01  # as if the integral held 0.01 when the window began
    got = px4.reconstruct_excitation(
        shifted, np.zeros(n), log["rate"], log["rate_dot"], gains, TS, integral0="zero-mean"
    )
    assert np.max(np.abs(got - excitation)) < 1e-6
    with pytest.raises(TuningInputError, match="integral0 is a number or 'zero-mean'"):
        px4.reconstruct_excitation(shifted, np.zeros(n), log["rate"], log["rate_dot"], gains, TS, integral0="auto")


@pytest.mark.parametrize("int_lim", [0.3, 0.004])  # the clamp never reached, then reached often
def test_reconstruct_excitation_equals_the_rate_law_stepped_sample_by_sample(int_lim):
    """The running-sum path (no clamp reached) and the sample loop give PX4's law to rounding."""
    rng = np.random.default_rng(4)
    n = 4000
    r, w = 0.3 * rng.standard_normal(n), 0.3 * rng.standard_normal(n)
    wd, tau = rng.standard_normal(n), 0.1 * rng.standard_normal(n)
    sat_p, sat_n = rng.random(n) < 0.1, rng.random(n) < 0.1
    g = px4.RateGains(p=0.15, i=0.2, d=0.003, ff=0.01, k=0.9, int_lim=int_lim)
    got = px4.reconstruct_excitation(
        tau, r, w, wd, g, 0.004, saturated_positive=sat_p, saturated_negative=sat_n, integral0=0.002
    )
    state, controller, reached = px4.RateState(0.002), np.empty(n), 0.0
    for k in range(n):
        controller[k], state = px4.rate_step(
            state, r[k], w[k], wd[k], g, 0.004, saturated_positive=bool(sat_p[k]), saturated_negative=bool(sat_n[k])
        )
        reached = max(reached, abs(state.integral))
    assert np.max(np.abs(got - (tau - controller))) < 1e-12
    assert (reached == int_lim) == (int_lim < 0.01)  # the second case does exercise the clamp
