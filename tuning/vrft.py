"""Virtual Reference Feedback Tuning for SISO and two-input (PX4) controller families."""

from __future__ import annotations

from dataclasses import replace

import control
import numpy as np

from . import _virtual_reference as _vr
from . import certify as _certify
from ._lti import check_signals
from .controllers import ControllerFamily
from .instruments import ARX, OE, ClosedLoop, Instrument, Repeated, SimulatedOutput
from .result import TuningResult

__all__ = [
    "ARX",
    "OE",
    "ClosedLoop",
    "Instrument",
    "Repeated",
    "SimulatedOutput",
    "TuningResult",
    "VRFTResult",
    "attach_certificate",
    "tune",
]

VRFTResult = TuningResult  # the name the tuning-core API promised


def tune(
    u: np.ndarray,
    y: np.ndarray,
    M: control.TransferFunction,
    family: ControllerFamily,
    *,
    W: control.TransferFunction | None = None,
    prefilter: str | control.TransferFunction = "optimal",
    instrument: Instrument | None = None,
    trim: int | None = None,
    S: control.TransferFunction | None = None,
    spectrum_order: int | None = None,
    certify: bool = True,
    plant_integrates: bool = False,
    plant_model: control.TransferFunction | None = None,
) -> TuningResult:
    """Tune ``family`` so that the closed loop r → y matches ``M``, from one open-loop record.

    Minimises J_VR(θ) = (1/N)Σ(L·u − φ_L(t)ᵀθ)², with φ_L the regressors that the virtual
    reference r̄ (M·r̄ = y) induces. M is never inverted: L always contains M, so that
    L·r̄ = (L/M)·y is formed with a causal filter (thesis Algorithm 1; Algorithm 6 for the
    two-input PX4 structure, where φ = [a(z) − b(z)·M(z)]·(L/M)·y).

    Parameters
    ----------
    u, y : array_like
        Plant input and measured output, equal length, sampled at M's ``dt``.
    M : control.TransferFunction
        Discrete, causal, stable reference model for r → y.
    family : ControllerFamily
        From :mod:`tuning.controllers`.
    W : control.TransferFunction, optional
        Stable causal weighting of the model-matching criterion (default 1).
    prefilter : {"optimal", "none"} or control.TransferFunction
        ``"optimal"``: L = S·M·W·U⁻¹ with S = 1 − M unless given (thesis (2.4) and (4.11)), U⁻¹
        the FIR inverse spectral factor A(z)/σ of a Yule–Walker AR(``spectrum_order``) model of
        u, so that coloured excitation (held PRBS, a cascade's r̄_i) is handled. A
        TransferFunction F: L = (1 − M)·M·F. ``"none"``: L = 1, which needs M⁻¹: allowed only
        when M's non-delay part is minimum phase (the last samples, as many as M's delay plus
        relative degree, are lost).

        Closed-loop data use the same filter with Φ_u the spectrum of the recorded closed-loop u
        (the thesis's choice, Algorithm 5), not Campestrini et al.'s |L|² ∝ Φ_r/Φ_u: the
        approximation J_VR ≈ J_MR weighs the matching error by the spectrum of the u the
        regression is fed, whatever generated it, and Φ_r — the excitation's spectrum — needs a
        reference the data need not have (an input-excited flight has r = 0).
    instrument : Repeated, ARX, OE, SimulatedOutput or ClosedLoop, optional
        Instrumental variable for noisy y (default: plain least squares, biased under noise);
        :class:`ClosedLoop` for data recorded in closed loop.
    trim : int, optional
        Initial samples dropped from the regression (default: until the slowest filter pole
        decays to 1e-4, at most a fifth of the record).
    S : control.TransferFunction, optional
        Sensitivity model used by the optimal prefilter (default 1 − M).
    spectrum_order : int, optional
        AR order of the input-spectrum model. Default 20 for open-loop data and 80 (at most
        n/100) with a :class:`ClosedLoop` instrument, whose closed-loop u has the loop's resonance
        and a DC notch in its spectrum that a low order smooths away.
    certify : bool
        Attach the data-driven stability certificate (:func:`tuning.certify.check`, on the same
        data; with a :class:`ClosedLoop` instrument its excitation is the exogenous signal).
        False leaves the result "uncertified".
    plant_integrates : bool
        The plant u → y integrates (e.g. a velocity loop's pitch → v): small gain then does not
        apply and the certificate is "uncertified".
    plant_model : control.TransferFunction, optional
        Ĝ for the certificate (default: an OE instrument's own model, else identified from the data).

    Returns
    -------
    VRFTResult

    Examples
    --------
    Exact recovery of a PI controller that is in the class (Bazanella et al., example 3.1):

    >>> import control, numpy as np
    >>> from tuning import controllers, vrft
    >>> G = control.tf([0.5], [1, -0.9], 1.0)
    >>> M = control.tf([0.4], [1, -0.6], 1.0)
    >>> fam = controllers.linear([control.tf([1, 0], [1, -1], 1.0), control.tf([1], [1, -1], 1.0)])
    >>> u = np.random.default_rng(0).standard_normal(400)
    >>> y = control.forced_response(G, U=u).outputs
    >>> np.round(vrft.tune(u, y, M, fam).theta, 10).tolist()
    [0.8, -0.72]
    """
    sig = check_signals(u=u, y=y)
    u, y = sig["u"], sig["y"]
    Ts = _vr.sample_time(M, family)
    zeta_source, notes, method, fitted = _vr.instrument_output(instrument, u, y, Ts)
    result = _vr.solve(
        u,
        y,
        M,
        family,
        W=W,
        prefilter=prefilter,
        zeta_source=zeta_source,
        trim=trim,
        S=S,
        spectrum_order=_vr.spectrum_order_for(spectrum_order, isinstance(instrument, ClosedLoop), u.size),
        Ts=Ts,
        notes=notes,
        method=method,
    )
    excitation = instrument.excitation if isinstance(instrument, ClosedLoop) else None
    return attach_certificate(
        result,
        u,
        y,
        Ts,
        enabled=certify,
        excitation=excitation,
        plant_integrates=plant_integrates,
        model=plant_model if plant_model is not None else fitted,
    )


def attach_certificate(
    result: TuningResult,
    u: np.ndarray,
    y: np.ndarray,
    Ts: float,
    enabled: bool = True,
    **check_options: object,
) -> TuningResult:
    """``result`` with its :func:`tuning.certify.check` certificate on (u, y), and a warning unless it passes.

    ``enabled=False`` attaches an "uncertified" certificate instead (the check was not asked for).
    """
    if not enabled:
        return replace(result, certificate=_certify.uncertified("the stability certificate was not asked for"))
    cert = _certify.check(u, y, result.family, result.theta, Ts, **check_options)
    notes = list(result.warnings)
    if cert.status != "pass":
        notes.append(f"stability certificate: {cert.status}: {cert.reason}")
    return replace(result, certificate=cert, warnings=notes)
