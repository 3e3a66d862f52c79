"""Correlation-based tuning (CbT): decorrelate the model-matching error from the reference (thesis Alg. 3)."""

from __future__ import annotations

import control
import numpy as np

from ._lti import (
    Poly,
    as_poly,
    check_causal_stable,
    check_signals,
    lfilter,
    poly_sub_one,
    require_identifiable,
)
from ._virtual_reference import excitation_notes, inverse_spectral_factor, regressors, sample_time
from .controllers import ControllerFamily
from .exceptions import TuningInputError
from .result import TuningResult
from .vrft import attach_certificate

__all__ = ["impulse_length", "tune"]

_ONE: Poly = (np.array([1.0]), np.array([1.0]))


def tune(
    r: np.ndarray,
    y: np.ndarray,
    M: control.TransferFunction,
    family: ControllerFamily,
    *,
    l: int | None = None,  # noqa: E741 — the thesis's name for the instrument's half-width
    W: control.TransferFunction | None = None,
    F: control.TransferFunction | None = None,
    S: control.TransferFunction | None = None,
    spectrum_order: int = 20,
    divide_by: str = "factor",
    certify: bool = True,
    plant_integrates: bool = False,
    plant_model: control.TransferFunction | None = None,
) -> TuningResult:
    """Correlation-based tuning of a linearly parametrised controller (Karimi, Mišković, Bonvin).

    The error ε(t, θ) = M·r − (C_r(θ) − M·C_y(θ))·y vanishes, up to noise, at the controller
    that makes the loop match M; CbT makes it uncorrelated with the reference through the
    extended instrument ζ(t) = [r_F(t+l) … r_F(t−l)] and minimises J = fᵀf,
    f = (1/N)Σ ζ(t) ε(t, θ). With open-loop data, r is the plant input u (thesis Alg. 7).

    **The PX4 structure** (not in the thesis). With u = C_r·r − C_y·y the loop r → y is
    T = P·C_r/(1 + P·C_y), and T = M ⇔ P·C_r = M(1 + P·C_y) ⇔ (C_r − M·C_y)·P = M. So

        ε(t, θ) = M·r − (C_r(θ) − M·C_y(θ))·P·r = M·r − Σᵢ θᵢ (aᵢ − M·bᵢ)·y

    (y = P·r in open loop) is still linear in θ and is pure noise, −(C̄_r − M·C̄_y)·ν, at the
    ideal controller, whatever the feed-forward and D-on-measurement paths: for a SISO family
    (aᵢ = bᵢ = βᵢ) it is the thesis's ε = M·r − C(1 − M)·y. Since f is linear in θ,
    J = ‖b − Aθ‖² is minimised in closed form (least squares on the 2l + 1 correlations).

    **The filter.** Over lags |τ| ≤ l → ∞, J = (1/2π)∫|Φ_{r_F ε}|² dω = (1/2π)∫|F|²Φ_r²|Δ|² dω,
    Δ = M − (C_r − M C_y)P, while J_MR ≈ (1/2π)∫|Δ|²|S|²|W|² dω with S ≈ 1 − M. Dividing by the
    spectrum, |F|² = |S|²|W|²/Φ_r² (van Heusden, Karimi & Bonvin 2011), matches the two exactly;
    dividing by its spectral factor, |F|² = |S|²|W|²/Φ_r (thesis Algorithm 3), minimises J_MR
    weighted by Φ_r — by where the data carry information. They coincide up to scale for white
    r. ddtune defaults to the spectral factor, F = S·W·A/σ with A/σ the FIR inverse spectral
    factor of an AR model of r, because dividing by the whole spectrum concentrates the
    instrument where r has least power, which makes it weak under noise: on plant (6.5) with a
    PRBS held 5 samples and 5 % output noise, ``divide_by="spectrum"`` biases ki by about −390 %
    against −9 % for the default, while noise-free it matches J_MR better (1.03× against 1.09× the
    class optimum with a PRBS held 10 samples). Only |F| matters as l → ∞.

    Parameters
    ----------
    r, y : array_like
        Reference (the plant input u for open-loop data) and measured output.
    M : control.TransferFunction
        Reference model.
    family : ControllerFamily
        Linearly parametrised controller (SISO or PX4's two-input rate law).
    l : int, optional
        Instrument half-width in samples; default :func:`impulse_length` of M (the thesis
        used ten times that with high-SNR data).
    W, F, S : control.TransferFunction, optional
        Weighting; a user filter for r (replacing the optimal S·W/Φ_r^½); the sensitivity model
        (default 1 − M).
    spectrum_order : int
        AR order of the reference-spectrum model.
    divide_by : {"factor", "spectrum"}
        Whether the optimal filter divides by a spectral factor of Φ_r (default) or by Φ_r.
    certify, plant_integrates, plant_model
        As in :func:`tuning.vrft.tune`.

    Returns
    -------
    TuningResult

    Examples
    --------
    >>> import control, numpy as np
    >>> from tuning import cbt, controllers, validate
    >>> P = control.tf([0.5], [1, -0.9], 1.0)
    >>> fam = controllers.pid(1.0, "pi")
    >>> M = validate.closed_loop(P, fam, [0.6, 0.2])
    >>> u = np.random.default_rng(0).standard_normal(3000)
    >>> y = control.forced_response(P, U=u).outputs
    >>> np.round(cbt.tune(u, y, M, fam, certify=False).theta, 8).tolist()
    [0.6, 0.2]
    """
    sig = check_signals(r=r, y=y)
    r, y = sig["r"], sig["y"]
    Ts = sample_time(M, family)
    Mp = check_causal_stable(M, "M")
    Wp = check_causal_stable(W, "W") if W is not None else _ONE
    half = impulse_length(M) if l is None else int(l)
    n = r.size
    if half < 0 or 2 * half + 1 < family.n_params:
        raise TuningInputError(f"l = {half} gives {2 * half + 1} correlations for {family.n_params} parameters")
    if n - 2 * half < max(10 * family.n_params, 4 * half):
        raise TuningInputError(
            f"too few samples for l = {half}: {n} samples leave {n - 2 * half} correlation terms; record at least "
            f"{6 * half + 10 * family.n_params} samples or lower l"
        )
    if F is not None:
        rF = lfilter(as_poly(F, "F"), r)
    else:
        Sp = check_causal_stable(S, "S") if S is not None else poly_sub_one(Mp)
        if divide_by not in ("factor", "spectrum"):
            raise TuningInputError(f"divide_by must be 'factor' or 'spectrum', got {divide_by!r}")
        inv = inverse_spectral_factor(r, spectrum_order)
        rF = r
        for factor in (Sp, Wp, inv) if divide_by == "factor" else (Sp, Wp, inv, inv):
            rF = lfilter(factor, rF)
    Phi = regressors(family, y, lfilter(Mp, y))
    target = lfilter(Mp, r)
    # ζ(t) = [r_F(t+l) … r_F(t−l)] for t = l … n−l−1: a sliding window over r_F
    Z = np.lib.stride_tricks.sliding_window_view(rF, 2 * half + 1)
    rows = slice(half, n - half)
    count = n - 2 * half
    A = Z.T @ Phi[rows] / count
    b = Z.T @ target[rows] / count
    require_identifiable(A, family.names, "CbT correlation equations")
    theta, *_ = np.linalg.lstsq(A, b, rcond=None)
    f = b - A @ theta
    result = TuningResult(
        theta=theta,
        gains=family.gains(theta),
        cost=float(f @ f),
        controller=family.controller(theta, Ts),
        warnings=excitation_notes(r, Mp, Ts),
        family=family,
        n_samples=count,
        method=f"CbT, l={half}",
    )
    return attach_certificate(result, r, y, Ts, enabled=certify, plant_integrates=plant_integrates, model=plant_model)


def impulse_length(M: control.TransferFunction, energy: float = 1e-3, cap: int = 20000) -> int:
    """Samples until M's impulse response has left less than ``energy`` of its total energy behind.

    The thesis's rule "l close to the length of M's impulse response", made a number: the
    smallest L with Σ_{k ≥ L} h(k)² ≤ energy·Σ h(k)² (delay included).

    Examples
    --------
    >>> from tuning import cbt, reference
    >>> cbt.impulse_length(reference.second_order(56.0, 0.33, 0.004, delay=5))
    56
    """
    Mp = as_poly(M, "M")
    impulse = np.zeros(cap)
    impulse[0] = 1.0
    h2 = lfilter(Mp, impulse) ** 2
    tail = np.cumsum(h2[::-1])[::-1]
    total = tail[0]
    if total <= 0:
        raise TuningInputError("M has a zero impulse response")
    beyond = np.flatnonzero(tail <= energy * total)
    return int(beyond[0]) if beyond.size else cap
