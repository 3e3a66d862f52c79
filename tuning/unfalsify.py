"""Controller unfalsification: PID tuning with a data-driven small-gain stability test (thesis Alg. 4)."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy import optimize, signal

from . import identify
from ._lti import (
    as_poly,
    check_causal_stable,
    check_signals,
    dt_of,
    excited_band,
    lfilter,
    reflect_into_unit_circle,
    spectral_gain,
    welch_segment,
)
from .certify import Certificate
from .controllers import pid
from .exceptions import FalsifiedError, TuningInputError
from .result import TuningResult

__all__ = ["UnfalsifiedResult", "build_q", "discrepancy_norm", "pid_from_rho", "rho_from_pid", "tune"]


def rho_from_pid(kp: float, ki: float, kd: float, Ts: float) -> np.ndarray:
    """ρ, the coefficients of N̄(z) = ρ₀z² + ρ₁z + ρ₂ over D*(z) = Ts·z·(z − 1) (thesis 6.1.3).

    ρ = [kp·Ts + kd, ki·Ts² − 2kd − kp·Ts, kd]. The thesis prints D* = Ts z² + Ts z, whose roots
    are 0 and −1: an erratum, the PID's fixed denominator is Ts·z·(z − 1).

    Examples
    --------
    >>> from tuning import unfalsify
    >>> unfalsify.rho_from_pid(0.1, 0.2, 0.001, 0.004).round(7).tolist()
    [0.0014, -0.0023968, 0.001]
    """
    return np.array([kp * Ts + kd, ki * Ts**2 - 2.0 * kd - kp * Ts, kd])


def pid_from_rho(rho: np.ndarray, Ts: float) -> tuple[float, float, float]:
    """(kp, ki, kd) from ρ: the inverse of :func:`rho_from_pid`.

    Examples
    --------
    >>> from tuning import unfalsify
    >>> [round(g, 12) for g in unfalsify.pid_from_rho(unfalsify.rho_from_pid(0.1, 0.2, 0.001, 0.004), 0.004)]
    [0.1, 0.2, 0.001]
    """
    T = np.array([[Ts, 0.0, 1.0], [-Ts, Ts**2, -2.0], [0.0, 0.0, 1.0]])
    kp, ki, kd = np.linalg.solve(T, np.asarray(rho, float))
    return float(kp), float(ki), float(kd)


def build_q(
    u: np.ndarray,
    y: np.ndarray,
    M: control.TransferFunction,
    *,
    model: control.TransferFunction | None = None,
    orders: tuple[int, int] = (3, 3),
) -> control.TransferFunction:
    """The input-sensitivity model Q by the rule of thesis section 2.4.1, from a plant estimate.

    Q = M·Â/B̂ for P̂ = B̂/Â: Q(1) = 1/P̂(1), Q·P̂ = M ≈ 1 in the reference model's band and
    ≪ 1 beyond, and C_Q = Q/(1 − P̂Q) is the controller that would realise M on P̂. P̂ is
    ``model`` or an OE(nb, nf) fit of (u, y) (Steiglitz–McBride, delay estimated). Zeros of B̂
    outside the unit circle are reflected inside so that Q stays stable and minimum phase; when P̂
    has more delay than M, Q gets the difference as extra delay. Not the printed Q of thesis
    section 6.1.2, whose rounded coefficients make its numerator and denominator vanish together
    at z = 1 (Q(1) ≈ 0.005 instead of 1/P̂(1)).

    Examples
    --------
    >>> import control
    >>> from tuning import unfalsify
    >>> P = control.tf([0.5], [1, -0.8, 0], 1.0)                  # 0.5 z⁻²/(1 − 0.8 z⁻¹): DC gain 2.5
    >>> Q = unfalsify.build_q(None, None, control.tf([0.3], [1, -0.7, 0], 1.0), model=P)
    >>> round(float(Q.dcgain()), 6)
    0.4
    """
    Mp = check_causal_stable(M, "M")
    Ts = M.dt
    if model is None:
        sig = check_signals(u=u, y=y)
        nb, nf = orders
        nk = identify.estimate_delay(sig["u"], sig["y"], nf, nb, output_error=True)
        model = identify.oe(sig["u"], sig["y"], nb, nf, nk, Ts)
    Bn, An = as_poly(model, "model")
    Bn = np.trim_zeros(Bn, "f")
    reflected = reflect_into_unit_circle(Bn)
    if reflected is not Bn:
        reflected = reflected * np.polyval(Bn, 1.0) / np.polyval(reflected, 1.0)  # keep P̂(1)
    Bn = reflected
    num = np.polymul(Mp[0], An)
    den = np.polymul(Mp[1], Bn)
    if len(num) > len(den):  # P̂ has more delay than M: Q takes the difference
        den = np.concatenate([den, np.zeros(len(num) - len(den))])
    return control.TransferFunction(num, den, Ts)


@dataclass(frozen=True, eq=False)
class UnfalsifiedResult(TuningResult):
    """A :class:`~tuning.result.TuningResult` with the δ search of Algorithm 4.

    Attributes
    ----------
    delta : float
        The δ of the returned controller (0 favours the input sensitivity Q, 1 the output M).
    norm : float
        Its estimated ‖QΔ_Q‖∞.
    trace : tuple of (δ, (kp, ki, kd), norm)
        Every δ tried, from δ = 0 and then 1, ½, ¼, … — the data behind thesis figure 6.9.
    """

    delta: float = 0.0
    norm: float = float("nan")
    trace: tuple = ()


def tune(
    u: np.ndarray,
    y: np.ndarray,
    M: control.TransferFunction,
    Q: control.TransferFunction,
    *,
    alpha: float = 0.05,
    max_halvings: int = 12,
) -> UnfalsifiedResult:
    """Unfalsified PID (thesis section 2.4, Algorithm 4, with the erratum of step 9 corrected).

    With the fictitious reference r_θ = C⁻¹u + y, the ideal signals u₀ = Q·r_θ and y₀ = M·r_θ,
    J_n = ‖u − u₀‖², J_v = ‖y − y₀‖², it minimises (1 − δ)J_n + δJ_v over the PID of
    :func:`rho_from_pid` with C⁻¹Q stable (N̄ minimum phase). Algorithm 4: θ̂(0) must pass the
    test ‖QΔ_Q‖∞ < 1 − α (else M must change); then δ = 1, ½, ¼, … until θ̂(δ) — of the current
    iteration (the thesis's step 9 prints θ̂(0), an erratum) — passes.

    The problem is nonlinear in ρ only through 1/N̄. It is solved by Steiglitz–McBride
    iterations on the equation-error form (multiplying the residuals by N̄/z² makes them linear
    in ρ; each iteration divides by the previous N̄, a linear least-squares step), then polished
    by Gauss–Newton/trust-region (``scipy.optimize.least_squares``) on the true residuals with
    their analytic Jacobian ∂r/∂ρⱼ = (Q or M)·Ts(1 − q)qʲ/Ñ²·u, Ñ(q) = N̄(z)/z².

    The norm is estimated as (2.18), smoothed: ‖QΔ_Q‖∞ ≈ sup |Φ_u,(u−u₀)/Φ_u| over the band where
    u has power (Welch estimates), since u − u₀ = QΔ_Q·u − Q·noise.

    Parameters
    ----------
    u, y : array_like
        Open-loop plant input and measured output.
    M, Q : control.TransferFunction
        Reference models of the complementary and input sensitivities (:func:`build_q`).
    alpha : float
        The test passes below 1 − α.
    max_halvings : int
        How many δ halvings to try after δ = 1.

    Returns
    -------
    UnfalsifiedResult
        Its certificate is this test; the family is the SISO PID of thesis section 3.4 (D on the
        error), so a certified result has status "comparison only": stock PX4 cannot fly it.

    Raises
    ------
    FalsifiedError
        When even δ = 0 fails the test: M (or Q) must change (Algorithm 4, step 4).
    """
    sig = check_signals(u=u, y=y)
    u, y = sig["u"], sig["y"]
    Ts = dt_of(M, "M")
    if Ts is None:
        raise TuningInputError("M needs an explicit sample time (dt)")
    family = pid(Ts)
    Mp, Qp = check_causal_stable(M, "M"), check_causal_stable(Q, "Q")
    data = _Signals(u, y, Mp, Qp, Ts)
    threshold = 1.0 - alpha
    rho0 = data.minimise(0.0, None)
    norm0 = discrepancy_norm(u, data.input_discrepancy(rho0), Ts)
    trace = [(0.0, pid_from_rho(rho0, Ts), norm0)]
    if not norm0 < threshold:
        raise FalsifiedError(
            f"even δ = 0 gives ‖QΔ_Q‖∞ ≈ {norm0:.3f} ≥ {threshold:.2f}: M and Q are not consistent with the data; "
            "relax M (lower its bandwidth) or rebuild Q (Algorithm 4, step 4)",
            norm0,
        )
    chosen = (0.0, rho0, norm0)
    for it in range(max_halvings + 1):
        delta = 0.5**it
        rho = data.minimise(delta, rho0)
        norm = discrepancy_norm(u, data.input_discrepancy(rho), Ts)
        trace.append((delta, pid_from_rho(rho, Ts), norm))
        if norm < threshold:
            chosen = (delta, rho, norm)
            break
    delta, rho, norm = chosen
    theta = np.array(pid_from_rho(rho, Ts))
    cost = float(
        ((1 - delta) * np.sum(data.input_discrepancy(rho) ** 2) + delta * np.sum(data.output_discrepancy(rho) ** 2))
        / u.size
    )
    cert = Certificate(
        "pass" if norm < threshold else "fail",
        norm,
        threshold - norm,
        threshold,
        (np.nan, np.nan),
        np.nan,
        f"unfalsification test: ‖QΔ_Q‖∞ ≈ {norm:.3f} at δ = {delta:g}",
        (
            "the plant is stable",
            "Q is the input sensitivity of a controller that stabilises the plant",
            "the norm estimate errs by less than α",
        ),
    )
    return UnfalsifiedResult(
        theta=theta,
        gains=family.gains(theta),
        cost=cost,
        controller=family.controller(theta, Ts),
        warnings=[],
        family=family,
        n_samples=u.size,
        method=f"unfalsification, δ={delta:g}",
        certificate=cert,
        delta=delta,
        norm=norm,
        trace=tuple(trace),
    )


def discrepancy_norm(u: np.ndarray, discrepancy: np.ndarray, Ts: float, power_floor: float = 0.1) -> float:
    """Smoothed estimate (2.18) of ‖QΔ_Q‖∞: sup |Φ_u,d/Φ_u| over the band where u has power.

    The band is where u's Welch spectrum is within ``power_floor`` (−10 dB) of its peak: u − u₀
    carries −Q·noise, and Q ≈ M/P̂ grows with frequency, so bins where u is weak return noise
    (with −20 dB, 2 % output noise on plant (6.5) already pushed δ = 0 over the threshold).
    """
    nper = welch_segment(u.size)
    _, band = excited_band(u, Ts, power_floor, nper)
    return float(np.max(spectral_gain(u, discrepancy, u, Ts, nper)[band]))


class _Signals:
    """The data and the reference models, with the residuals of (2.15) and (2.16) as functions of ρ."""

    def __init__(self, u: np.ndarray, y: np.ndarray, Mp, Qp, Ts: float) -> None:
        self.u, self.Ts = u, Ts
        self.Mp, self.Qp = Mp, Qp
        self.a = u - lfilter(Qp, y)  # u − Q·y
        self.b = y - lfilter(Mp, y)  # (1 − M)·y
        du = Ts * np.concatenate([[u[0]], np.diff(u)])  # Ts(1 − q)·u = D*/z²·u
        self.Qdu, self.Mdu = lfilter(Qp, du), lfilter(Mp, du)

    def _over_N(self, x: np.ndarray, rho: np.ndarray, power: int = 1) -> np.ndarray:
        den = np.asarray(rho, float)
        for _ in range(power - 1):
            den = np.convolve(den, rho)
        return signal.lfilter([1.0], den, x)

    def input_discrepancy(self, rho: np.ndarray) -> np.ndarray:
        return self.a - self._over_N(self.Qdu, rho)

    def output_discrepancy(self, rho: np.ndarray) -> np.ndarray:
        return self.b - self._over_N(self.Mdu, rho)

    def minimise(self, delta: float, start: np.ndarray | None) -> np.ndarray:
        w1, w2 = np.sqrt(1.0 - delta), np.sqrt(delta)
        rho = np.array([1.0, 0.0, 0.0]) if start is None else np.asarray(start, float)
        for _ in range(30):  # Steiglitz–McBride on the equation error (ρ₀ + ρ₁q + ρ₂q²)·r = … − (Q or M)·D*u
            rows, target = [], []
            for w, x, c in ((w1, self.a, self.Qdu), (w2, self.b, self.Mdu)):
                if w == 0.0:
                    continue
                xf, cf = self._over_N(x, rho), self._over_N(c, rho)
                rows.append(w * np.column_stack([xf, _shift(xf, 1), _shift(xf, 2)]))
                target.append(w * cf)
            new, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(target), rcond=None)
            new = _stable_rho(new)
            done = np.linalg.norm(new - rho) <= 1e-9 * np.linalg.norm(new)
            rho = new
            if done:
                break

        def residuals(p: np.ndarray) -> np.ndarray:
            return np.concatenate([w1 * self.input_discrepancy(p), w2 * self.output_discrepancy(p)])

        def jacobian(p: np.ndarray) -> np.ndarray:
            cols = []
            for j in range(3):
                g1 = _shift(self._over_N(self.Qdu, p, 2), j)
                g2 = _shift(self._over_N(self.Mdu, p, 2), j)
                cols.append(np.concatenate([w1 * g1, w2 * g2]))
            return np.column_stack(cols)

        try:
            polished = optimize.least_squares(residuals, rho, jac=jacobian, method="lm", max_nfev=50).x
        except (ValueError, np.linalg.LinAlgError):
            return rho
        return polished if _minimum_phase(polished) else rho


def _shift(x: np.ndarray, k: int) -> np.ndarray:
    return np.concatenate([np.zeros(k), x[: x.size - k]]) if k else x


def _minimum_phase(rho: np.ndarray) -> bool:
    return bool(np.all(np.abs(np.roots(rho)) < 1.0))


def _stable_rho(rho: np.ndarray) -> np.ndarray:
    """N̄ with roots outside the unit circle reflected inside (C⁻¹Q must stay stable)."""
    return rho if _minimum_phase(rho) else reflect_into_unit_circle(rho)
