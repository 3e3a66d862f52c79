"""Private machinery of virtual-reference tuning shared by ``vrft``, ``cascade`` and ``cbt``."""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np
from scipy import linalg, signal

from ._lti import (
    Poly,
    as_poly,
    check_causal_stable,
    dt_of,
    freqresp,
    lfilter,
    poly_is,
    poly_sub_one,
    require_identifiable,
    settling_samples,
    welch_segment,
)
from .controllers import ControllerFamily
from .exceptions import NonMinimumPhaseError, NotIdentifiableError, TuningInputError
from .instruments import OE, Instrument
from .result import TuningResult

_ONE: Poly = (np.array([1.0]), np.array([1.0]))

# AR orders of the input-spectrum model in the optimal prefilter. A closed-loop u = S_u·ū carries
# the loop's resonance and the notch its integrator puts at DC, which AR(20) smooths away: on
# plant (6.5) in closed loop, 20 → 1.12–1.18 × the class optimum, 80 → 1.08, 120–160 → 1.07
# (benchmarks/thesis_closed_loop.py), while PX4's D-filtered family, which cannot reach M_i as
# closely, drifts up again past 80 (1.14 at 60–80, 1.16 at 200; tests/test_tuning_from_logs.py).
# Open-loop PRBS data are best served by 20 (1.03 against 1.05 at 120).
OPEN_LOOP_SPECTRUM_ORDER = 20
CLOSED_LOOP_SPECTRUM_ORDER = 80


def spectrum_order_for(order: int | None, closed_loop: bool, n: int) -> int:
    """The AR order of the input spectrum: ``order`` if given, else the default for the data's kind.

    The closed-loop default is capped at n/100 (at least the open-loop one) for short records.
    """
    if order is not None:
        return order
    if not closed_loop:
        return OPEN_LOOP_SPECTRUM_ORDER
    return int(min(CLOSED_LOOP_SPECTRUM_ORDER, max(OPEN_LOOP_SPECTRUM_ORDER, n // 100)))


def instrument_output(
    instrument: Instrument | None, u: np.ndarray, y: np.ndarray, Ts: float
) -> tuple[np.ndarray | None, list[str], str, control.TransferFunction | None]:
    """(signal the instrument is filtered from, warnings, method name, plant model or None).

    (None, [], "least squares", None) without an instrument. An OE instrument's model of the
    plant u → y is returned so that the certificate reuses it instead of fitting its own (the
    same OE(nb, nf, nk) by Steiglitz–McBride that :func:`tuning.certify.plant_model` would fit).
    """
    if instrument is None:
        return None, [], "least squares", None
    if isinstance(instrument, OE) and instrument.is_plant_model:
        model = instrument.fit(u, y, Ts)
        zeta, notes = instrument.output(u, y, Ts, model=model)
        return zeta, list(notes), instrument.describe(), model
    zeta, notes = instrument.output(u, y, Ts)
    return zeta, list(notes), instrument.describe(), None


def solve(
    u: np.ndarray,
    y: np.ndarray,
    M: control.TransferFunction,
    family: ControllerFamily,
    *,
    W: control.TransferFunction | None,
    prefilter: str | control.TransferFunction,
    zeta_source: np.ndarray | None,
    trim: int | None,
    S: control.TransferFunction | None,
    spectrum_order: int,
    Ts: float,
    notes: list[str],
    method: str,
) -> TuningResult:
    """VRFT given the signal the instrument is filtered from (None: least squares)."""
    Mp = check_causal_stable(M, "M")
    Wp = check_causal_stable(W, "W") if W is not None else _ONE
    dc = np.polyval(Mp[0], 1.0) / np.polyval(Mp[1], 1.0)
    if not np.isclose(dc, 1.0, rtol=1e-6):
        notes.append(f"M has DC gain {dc:.6g}, not 1: the tuned loop will not track constant references")

    notes += excitation_notes(u, Mp, Ts)
    if isinstance(prefilter, str) and prefilter == "none":
        uL, regress = _inverse_model_path(u, Mp, family)
    else:
        factors = _prefilter_factors(u, Mp, Wp, prefilter, S, spectrum_order)

        def L_over_M(x: np.ndarray) -> np.ndarray:
            for f in factors:
                x = lfilter(f, x)
            return x

        uL = lfilter(Mp, L_over_M(u))

        def regress(x: np.ndarray) -> np.ndarray:
            xL = L_over_M(x)
            return regressors(family, xL, lfilter(Mp, xL))

    Phi = regress(y)
    Z = regress(zeta_source) if zeta_source is not None else None
    n = uL.size
    if trim is None:
        polys = [Mp, Wp, *family.r_basis, *family.y_basis]
        trim = settling_samples(polys, cap=n // 5) + spectrum_order
    trim = int(trim)
    if trim < 0:
        raise TuningInputError(f"trim must be >= 0 samples, got {trim}")
    n_used = n - trim
    need = max(10 * family.n_params, 50)
    if n_used < need:
        raise TuningInputError(
            f"too few samples: {n_used} remain after trimming {trim} of {n}, but {family.n_params} "
            f"parameters need at least {need}; record a longer experiment or lower trim"
        )
    uL, Phi = uL[trim:], Phi[trim:]
    require_identifiable(Phi, family.names, "VRFT regression")
    if Z is None:
        theta, *_ = np.linalg.lstsq(Phi, uL, rcond=None)
    else:
        Z = Z[trim:]
        require_identifiable(Z, family.names, "VRFT instrument")
        notes += _instrument_correlation_notes(Z, Phi, family.names)
        theta = np.linalg.solve(Z.T @ Phi, Z.T @ uL)
    cost = float(np.mean((uL - Phi @ theta) ** 2))
    controller = family.controller(theta, Ts)
    notes += _minimum_phase_notes(family, theta)
    return TuningResult(
        theta=theta,
        gains=family.gains(theta),
        cost=cost,
        controller=controller,
        warnings=notes,
        family=family,
        n_samples=n_used,
        method=method,
    )


def _instrument_correlation_notes(Z: np.ndarray, Phi: np.ndarray, names: Sequence[str]) -> list[str]:
    """Refuse an instrument that does not correlate with its regressor; warn when it barely does.

    ρᵢ = ζᵢ·φᵢ/(‖ζᵢ‖‖φᵢ‖): a valid instrument is a noise-free copy of φᵢ (ρ near 1); one from an
    unrelated signal has ρ of order 1/√N and would return noise.
    """
    rho = np.abs(np.sum(Z * Phi, axis=0)) / (np.linalg.norm(Z, axis=0) * np.linalg.norm(Phi, axis=0))
    dead = [f"{n} (ρ = {r:.3f})" for n, r in zip(names, rho, strict=True) if r < 0.1]
    if dead:
        raise NotIdentifiableError(
            f"the instrument is uncorrelated with the regressors of {', '.join(dead)}: it must come from the "
            "same excitation as the data (a repeated run, or a model driven by the same input)",
            tuple(n for n, r in zip(names, rho, strict=True) if r < 0.1),
        )
    weak = [f"{n} (ρ = {r:.2f})" for n, r in zip(names, rho, strict=True) if r < 0.5]
    if weak:
        return [f"the instrument correlates weakly with the regressors of {', '.join(weak)}: expect a noisy estimate"]
    return []


def sample_time(M: control.TransferFunction, family: ControllerFamily) -> float:
    if not isinstance(M, control.TransferFunction):
        raise TuningInputError(f"M must be a control.TransferFunction, got {type(M).__name__}")
    Ts = dt_of(M, "M")
    if Ts is None:
        if family.Ts is None:
            raise TuningInputError("M has no sample time (dt=True) and the family has none: give M a dt")
        Ts = family.Ts
    if family.Ts is not None and not np.isclose(Ts, family.Ts):
        raise TuningInputError(f"M has dt={Ts} but the controller family was built for Ts={family.Ts}")
    return float(Ts)


def _prefilter_factors(
    u: np.ndarray,
    Mp: Poly,
    Wp: Poly,
    prefilter: str | control.TransferFunction,
    S: control.TransferFunction | None,
    spectrum_order: int,
) -> list[Poly]:
    """The factors of L/M, applied in sequence (better conditioned than one product)."""
    one_minus_M = poly_sub_one(Mp)
    if isinstance(prefilter, control.TransferFunction):
        return [one_minus_M, as_poly(prefilter, "prefilter")]
    if prefilter != "optimal":
        raise TuningInputError(f"prefilter must be 'optimal', 'none' or a TransferFunction, got {prefilter!r}")
    Sp = check_causal_stable(S, "S") if S is not None else one_minus_M
    return [Sp, Wp, inverse_spectral_factor(u, spectrum_order)]


def excitation_notes(u: np.ndarray, Mp: Poly, Ts: float, floor: float = 0.1) -> list[str]:
    """Warn when u has (almost) no power somewhere in the band that M shapes.

    The band is where |(1 − M)·M| is at least a tenth of its peak, the weight the optimal
    prefilter gives the model-matching error; there, a smoothed (Welch) input spectrum below
    ``floor`` times its median means the tuning is extrapolated (e.g. a PRBS held so long that
    its first spectral null falls near M's bandwidth).
    """
    nperseg = welch_segment(u.size)
    f, power = signal.welch(u - np.mean(u), fs=1.0 / Ts, nperseg=nperseg)
    w = 2.0 * np.pi * f
    weight = np.abs(freqresp(poly_sub_one(Mp), w, Ts) * freqresp(Mp, w, Ts))
    band = weight >= 0.1 * weight.max()
    if band.sum() < 2 or not np.any(power[band] > 0):
        return []
    ratio = power[band] / np.median(power[band])
    worst = int(np.argmin(ratio))
    if ratio[worst] >= floor:
        return []
    return [
        f"the excitation's spectrum falls to {100 * ratio[worst]:.1f}% of its median at {w[band][worst]:.3g} rad/s, "
        f"inside the band {w[band].min():.3g}-{w[band].max():.3g} rad/s that M shapes: the tuning is "
        "extrapolated there; excite that band (a shorter PRBS hold, or a sweep that covers it)"
    ]


def inverse_spectral_factor(x: np.ndarray, order: int) -> Poly:
    """FIR U⁻¹(z) = A(z)/σ with |U(e^{jω})|² the AR(order) Yule–Walker spectrum of x.

    The biased autocorrelation estimate makes the Toeplitz system positive definite, so A(z) is
    minimum phase and U⁻¹ needs no inversion at all.
    """
    order = int(order)
    if order < 0:
        raise TuningInputError(f"spectrum_order must be >= 0, got {order}")
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    if not np.any(x):
        raise NotIdentifiableError("the input u is constant: there is no excitation to tune from")
    if order == 0:
        return np.array([1.0 / np.std(x)]), np.array([1.0])
    spec = np.fft.rfft(x, 2 * n)
    r = np.fft.irfft(spec * np.conj(spec))[: order + 1] / n
    a = linalg.solve_toeplitz(r[:order], r[1 : order + 1])
    sigma2 = max(float(r[0] - a @ r[1 : order + 1]), 1e-300)
    A = np.concatenate([[1.0], -a])
    den = np.zeros(order + 1)
    den[0] = 1.0
    return A / np.sqrt(sigma2), den


def regressors(family: ControllerFamily, xL: np.ndarray, mxL: np.ndarray) -> np.ndarray:
    """Columns aᵢ(z)·xL − bᵢ(z)·M·xL; with aᵢ = bᵢ the difference is taken before filtering."""
    cols = []
    diff = None
    for a, b in zip(family.r_basis, family.y_basis, strict=True):
        if poly_is(a, b):
            if diff is None:
                diff = xL - mxL
            cols.append(lfilter(a, diff))
        else:
            col = np.zeros_like(xL)
            if np.any(a[0]):
                col = col + lfilter(a, xL)
            if np.any(b[0]):
                col = col - lfilter(b, mxL)
            cols.append(col)
    return np.column_stack(cols)


def _inverse_model_path(u: np.ndarray, Mp: Poly, family: ControllerFamily):
    """L = 1: u_L = u and regressors from r̄ = M⁻¹y, formed with a causal filter and an advance."""
    num, den = Mp
    num = num[np.flatnonzero(num)[0] :]
    zeros = np.roots(num)
    if zeros.size and np.max(np.abs(zeros)) >= 1.0:
        worst = zeros[np.argmax(np.abs(zeros))]
        raise NonMinimumPhaseError(
            f"prefilter='none' needs M⁻¹, but M has a zero at z = {worst:.6g} on or outside the unit "
            "circle; use prefilter='optimal' or a TransferFunction prefilter, which never invert M",
            tuple(zeros),
        )
    # M = z^-k·Ñ(z⁻¹)/D̃(z⁻¹) with k the delay plus relative degree: M⁻¹ is a causal filter and an advance by k.
    advance = (len(den) - 1) - (len(num) - 1)
    n = u.size - advance
    if n <= 0:
        raise TuningInputError(f"the record is shorter than M's delay plus relative degree ({advance} samples)")
    inv = (den / num[0], np.concatenate([num / num[0], np.zeros(len(den) - len(num))]))

    def regress(x: np.ndarray) -> np.ndarray:
        rbar = lfilter(inv, x)[advance:]
        return regressors(family, rbar, x[:n])

    return u[:n], regress


def _minimum_phase_notes(family: ControllerFamily, theta: np.ndarray) -> list[str]:
    (nr, _), _ = family.paths(theta)
    z = np.roots(nr) if nr.size > 1 else np.array([])
    if z.size and np.max(np.abs(z)) >= 1.0:
        worst = z[np.argmax(np.abs(z))]
        return [f"the tuned controller's reference path has a zero at z = {worst:.4g} outside the unit circle"]
    return []
