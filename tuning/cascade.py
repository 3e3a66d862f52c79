"""Cascade VRFT: inner and outer loop from one open-loop experiment (thesis Algorithm 2)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import control
import numpy as np

from . import _virtual_reference as _vr
from . import cbt, certify, px4, vrft
from . import refine as _refine
from ._lti import as_state_space, check_signals, family_closed_loop, integrate, integrates, lfilter
from .certify import plant_model as _plant_model
from .controllers import ControllerFamily
from .exceptions import NonMinimumPhaseError, NotIdentifiableError, TuningInputError
from .instruments import OE, ClosedLoop

__all__ = ["CascadeResult", "certify_pair", "inner_reference", "tune"]


@dataclass(frozen=True, eq=False)
class CascadeResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    inner, outer : VRFTResult
        The two loops' results.
    inner_reference : ndarray
        r̄_i, the inner loop's virtual setpoint that the outer loop was tuned to produce.
    plant_model : control.TransferFunction, control.StateSpace or None
        The model u → y_i the certificates were built on (None when not certified), for a
        predicted closed loop.
    """

    inner: vrft.VRFTResult
    outer: vrft.VRFTResult
    inner_reference: np.ndarray
    plant_model: object = None


def tune(
    u: np.ndarray,
    y_inner: np.ndarray,
    y_outer: np.ndarray,
    Mi: control.TransferFunction,
    Mo: control.TransferFunction,
    *,
    inner: ControllerFamily,
    outer: ControllerFamily,
    Wi: control.TransferFunction | None = None,
    Wo: control.TransferFunction | None = None,
    instrument: vrft.Instrument | tuple[vrft.Instrument | None, vrft.Instrument | None] | None = None,
    prefilter: str = "optimal",
    trim: int | None = None,
    spectrum_order: int | None = None,
    method: str = "vrft",
    l: tuple[int | None, int | None] = (None, None),  # noqa: E741 — CbT's instrument half-widths
    certify: bool = True,
    outer_integrator: control.TransferFunction | str | None = "auto",
    inner_plant_integrates: bool = False,
    inner_output_rate: np.ndarray | None = None,
    refine: bool = False,
    closed_loop_identification: str = "pbsid",
) -> CascadeResult:
    """Tune two nested loops from one open-loop record {u, y_i, y_o} (thesis Algorithm 2).

    1. The inner loop is VRFT on (u, y_i) with M_i, W_i.
    2. C_i(z, θ̂_i) must be minimum phase; then r̄_i — the setpoint that, in closed loop, would
       have produced y_i — is formed. For the two-input PX4 structure u = C_r·r − C_y·y the
       r-path is inverted with the y-path moved to the other side (thesis section 4.2):
       r̄_i = C_r⁻¹·(u + C_y·y_i), computed as (D*/N_r)·u + (N_y/N_r)·y_i, with no integrator.
    3. The outer loop is VRFT on (r̄_i, y_o) with M_o, W_o; its optimal prefilter uses the
       spectrum of r̄_i (step 9).

    The outer loop's instrument never comes from r̄_i, which carries the inner loop's measurement
    noise: an ARX instrument is identified from the exogenous excitation u to y_o.

    Parameters
    ----------
    u, y_inner, y_outer : array_like
        Excitation (plant input), inner output (e.g. pitch rate) and outer output (pitch angle).
    Mi, Mo : control.TransferFunction
        Inner and outer reference models.
    inner, outer : ControllerFamily
        E.g. ``controllers.px4_rate(Ts)`` and ``controllers.proportional()``.
    Wi, Wo : control.TransferFunction, optional
        Weightings of the two criteria.
    instrument : instrument or (inner, outer) pair, optional
        One instrument for both loops, or a pair (inner, outer). A single ``vrft.ARX`` serves both
        loops as it is. A single ``vrft.OE`` fits the inner plant once: where the data confirm
        y_o = Ts/(z − 1)·y_i (angle from rate, position from velocity), the outer instrument is
        that model's output integrated, and the inner certificate reuses the same model;
        otherwise the outer loop gets an OE fit of its own with one more integrator.
        ``Repeated`` and ``SimulatedOutput`` carry one signal each and must be given as a pair.
    prefilter, trim, spectrum_order
        As in :func:`tuning.vrft.tune`, for both loops (the closed-loop spectrum order with a
        :class:`~tuning.instruments.ClosedLoop` instrument).
    method : {"vrft", "cbt"}
        ``"cbt"``: thesis Algorithm 7 — :func:`tuning.cbt.tune` for the inner loop with r = u,
        the same minimum-phase check, then CbT for the outer loop on r̄_i; ``l`` gives the two
        instruments' half-widths (default: each M's impulse length). Instruments do not apply.
    certify : bool
        Certify both loops (:mod:`tuning.certify`). The inner loop on (u, y_i); the outer loop's
        plant r̄_i → y_o integrates, so the integrator is moved into the controller and the
        outer loop is certified against the stable remainder r̄_i → y_i, the new inner closed
        loop — only when the inner loop passed, and with the exogenous u (ū in closed loop) as
        the spectral instrument, since r̄_i carries the inner loop's noise.
    outer_integrator : control.TransferFunction, "auto" or None
        The y_i → y_o integrator for that factorisation. "auto": Ts/(z − 1), once the data
        confirm y_o(t) − y_o(t−1) ≈ Ts·y_i(t−1); otherwise (or with None) the outer loop is
        "uncertified".
    inner_plant_integrates : bool
        The inner plant itself integrates (a velocity loop: pitch → v). Without
        ``inner_output_rate`` both certificates are then "uncertified".
    inner_output_rate : array_like, optional
        The derivative of y_i as logged (a velocity loop's acceleration), when the inner plant
        integrates: once the data confirm y_i = Ts/(z − 1)·ẏ_i, the inner loop is certified on
        the stable plant u → ẏ_i with the integrator moved into the controller, and the outer
        loop against that model's closed loop, as for an attitude cascade.
    refine : bool
        VRFT only, inner plant not integrating: after each loop's VRFT, move its gains to the least
        model-matching cost on the plant model the certificates use (:func:`tuning.refine.model_matching`,
        gains kept ≥ 0 and stabilising on the model); the outer loop is then tuned on r̄_i of the
        refined inner gains and refined on the model's inner closed loop followed by the integrator.
        VRFT's criterion equals J_MR only near the ideal controller: where the family cannot reach
        M (PX4's filtered D term) the refinement closes the gap to the class optimum.
    closed_loop_identification : {"pbsid", "sweep"}
        How the refinement's and the certificates' plant model is identified on closed-loop data
        (:func:`tuning.certify.plant_model`): PBSID, or the sweep's frequency-domain fit.

    Returns
    -------
    CascadeResult

    Examples
    --------
    >>> import control, numpy as np
    >>> from tuning import cascade, controllers, validate
    >>> P = control.tf([0.5], [1, -0.9], 1.0)          # rate plant
    >>> G = control.tf([1.0], [1, -1], 1.0)            # rate -> angle
    >>> inner, outer = controllers.pid(1.0, "pi"), controllers.proportional()
    >>> Mi, Mo = validate.cascade_closed_loop(P, G, inner, [0.6, 0.2], outer, [0.3])
    >>> u = np.random.default_rng(2).standard_normal(3000)
    >>> yi = control.forced_response(P, U=u).outputs
    >>> yo = control.forced_response(G, U=yi).outputs
    >>> res = cascade.tune(u, yi, yo, Mi, Mo, inner=inner, outer=outer)
    >>> np.round(res.inner.theta, 8).tolist(), np.round(res.outer.theta, 8).tolist()
    ([0.6, 0.2], [0.3])
    """
    sig = check_signals(u=u, y_inner=y_inner, y_outer=y_outer)
    u, y_inner, y_outer = sig["u"], sig["y_inner"], sig["y_outer"]
    Ts_i, Ts_o = _vr.sample_time(Mi, inner), _vr.sample_time(Mo, outer)
    inner_model = None  # an OE instrument's plant model, which the inner certificate reuses
    if method == "cbt":
        if instrument is not None:
            raise TuningInputError("CbT needs no instrument: its correlation with r removes the noise bias")
        order = _vr.spectrum_order_for(spectrum_order, False, u.size)
        inner_res = cbt.tune(u, y_inner, Mi, inner, l=l[0], W=Wi, spectrum_order=order, certify=False)
        rbar = inner_reference(u, y_inner, inner, inner_res.theta)
        outer_res = cbt.tune(rbar, y_outer, Mo, outer, l=l[1], W=Wo, spectrum_order=order, certify=False)
        exogenous = u
    elif method == "vrft":
        # Both loops' instruments come from the exogenous excitation (u in open loop, ū in closed
        # loop), never from r̄_i, which carries the inner loop's measurement noise.
        if isinstance(instrument, ClosedLoop):
            zeta_i, zeta_o, notes_i = instrument.cascade_outputs(u, y_inner, y_outer, Ts_i)
            notes_o = list(notes_i)
            method_i = method_o = instrument.describe()
        else:
            inst_i, inst_o = _split_instrument(instrument)
            zeta_i, notes_i, method_i, inner_model = _vr.instrument_output(inst_i, u, y_inner, Ts_i)
            confirmed, figures = integrates(y_inner, y_outer, Ts_i)
            if isinstance(instrument, OE) and inner_model is not None and confirmed:
                # y_o = Ts/(z − 1)·y_i holds in the data: the inner model, integrated, is the outer
                # loop's noise-free output, and a second OE fit would only add its own error
                zeta_o = integrate(zeta_i, Ts_i)
                notes_o = [*notes_i, f"outer instrument: the inner {method_i} model followed by Ts/(z − 1) ({figures})"]
                method_o = f"{method_i} + Ts/(z − 1)"
            else:
                zeta_o, notes_o, method_o, _ = _vr.instrument_output(inst_o, u, y_outer, Ts_o)
        order = _vr.spectrum_order_for(spectrum_order, isinstance(instrument, ClosedLoop), u.size)
        common = dict(prefilter=prefilter, trim=trim, S=None, spectrum_order=order)
        inner_res = _vr.solve(
            u, y_inner, Mi, inner, W=Wi, zeta_source=zeta_i, Ts=Ts_i, notes=notes_i, method=method_i, **common
        )
        exogenous = instrument.excitation if isinstance(instrument, ClosedLoop) else u
        if refine and not inner_plant_integrates:
            if inner_model is None:
                try:
                    # `certify` is this function's flag here: the module's plant_model by its own name
                    inner_model = _plant_model(
                        u,
                        y_inner,
                        Ts_i,
                        excitation=exogenous if isinstance(instrument, ClosedLoop) else None,
                        identification=closed_loop_identification,
                    )
                except NotIdentifiableError:
                    inner_model = None
            if inner_model is not None:
                inner_res = _refined(inner_res, inner_model, Mi, Wi)
        rbar = inner_reference(u, y_inner, inner, inner_res.theta)
        outer_res = _vr.solve(
            rbar, y_outer, Mo, outer, W=Wo, zeta_source=zeta_o, Ts=Ts_o, notes=notes_o, method=method_o, **common
        )
        if refine and not inner_plant_integrates and inner_model is not None:
            integrator, _ = _outer_integrator(outer_integrator, y_inner, y_outer, Ts_i)
            if integrator is not None:
                inner_loop = family_closed_loop(as_state_space(inner_model), inner.paths(inner_res.theta))
                outer_model = control.ss(integrator) * control.ss(*inner_loop, Ts_i)
                outer_res = _refined(outer_res, outer_model, Mo, Wo)
    else:
        raise TuningInputError(f"method must be 'vrft' or 'cbt', got {method!r}")
    closed_loop_data = isinstance(instrument, ClosedLoop)
    inner_res, outer_res, plant = _certify_pair(
        inner_res,
        outer_res,
        u,
        y_inner,
        y_outer,
        rbar,
        Ts_i,
        exogenous if closed_loop_data else None,
        exogenous,
        model=inner_model,
        enabled=certify,
        outer_integrator=outer_integrator,
        inner_plant_integrates=inner_plant_integrates,
        inner_output_rate=None if inner_output_rate is None else check_signals(rate=inner_output_rate)["rate"],
        identification=closed_loop_identification,
    )
    return CascadeResult(inner=inner_res, outer=outer_res, inner_reference=rbar, plant_model=plant)


def certify_pair(
    inner: vrft.VRFTResult,
    outer: vrft.VRFTResult,
    u: np.ndarray,
    y_inner: np.ndarray,
    y_outer: np.ndarray,
    *,
    excitation: np.ndarray | None = None,
    outer_integrator: control.TransferFunction | str | None = "auto",
) -> CascadeResult:
    """Certify a cascade tuned some other way (e.g. an unfalsified inner loop, a VRFT outer loop) as :func:`tune` does.

    ``inner`` and ``outer`` are the loops' results; r̄_i is formed from ``inner``; ``excitation``
    is the exogenous ū of closed-loop data (None: open-loop data, u itself).
    """
    sig = check_signals(u=u, y_inner=y_inner, y_outer=y_outer)
    u, y_inner, y_outer = sig["u"], sig["y_inner"], sig["y_outer"]
    Ts = float(inner.controller.dt)
    rbar = inner_reference(u, y_inner, inner.family, inner.theta)
    inner_res, outer_res, plant = _certify_pair(
        inner,
        outer,
        u,
        y_inner,
        y_outer,
        rbar,
        Ts,
        excitation,
        u if excitation is None else excitation,
        model=None,
        enabled=True,
        outer_integrator=outer_integrator,
        inner_plant_integrates=False,
        inner_output_rate=None,
    )
    return CascadeResult(inner=inner_res, outer=outer_res, inner_reference=rbar, plant_model=plant)


def _certify_pair(
    inner_res,
    outer_res,
    u,
    y_inner,
    y_outer,
    rbar,
    Ts,
    excitation,
    exogenous,
    *,
    model,
    enabled,
    outer_integrator,
    inner_plant_integrates,
    inner_output_rate,
    identification="pbsid",
):
    """Both loops' certificates: the inner on (u, y_i), the outer against the stable remainder."""
    if not enabled:
        return (
            vrft.attach_certificate(inner_res, u, y_inner, Ts, enabled=False),
            vrft.attach_certificate(outer_res, rbar, y_inner, Ts, enabled=False),
            None,
        )
    inner_integrator, measured = None, y_inner
    if inner_plant_integrates and inner_output_rate is not None:
        # a velocity loop: u → ẏ_i (pitch → acceleration) is stable; its integrator moves into K
        confirmed, figures = integrates(inner_output_rate, y_inner, Ts)
        if confirmed:
            inner_integrator, measured = px4.integrator(Ts), inner_output_rate
        else:
            notes = [*inner_res.warnings, f"y_i is not the integral of the rate given for it ({figures})"]
            inner_res = replace(inner_res, warnings=notes)
    if inner_plant_integrates and inner_integrator is None:
        model = None
    elif model is None or inner_integrator is not None:
        try:
            model = certify.plant_model(u, measured, Ts, excitation=excitation, identification=identification)
        except NotIdentifiableError:
            model = None  # check() says why, as "uncertified"
    # a sweep measures nothing below its start: the certificate is not to judge there
    lowest = getattr(model, "band", (None,))[0] if identification == "sweep" else None
    inner_res = vrft.attach_certificate(
        inner_res,
        u,
        measured,
        Ts,
        excitation=excitation,
        lowest=lowest,
        model=model,
        plant_integrates=inner_plant_integrates and inner_integrator is None,
        integrator=inner_integrator,
    )
    if model is not None and inner_integrator is not None:
        # u → y_i, in state space (python-control's series forms block matrices, not a polynomial product)
        model = control.ss(inner_integrator) * control.ss(model)
    integrator, why = _outer_integrator(outer_integrator, y_inner, y_outer, Ts)
    if inner_res.certificate.status != "pass":
        why = "the inner loop is not certified, so its closed loop r̄_i → y_i is not known to be stable"
    if why is not None or model is None:
        cert = certify.uncertified(why or "no inner plant model to build the outer loop's M_c")
        notes = [*outer_res.warnings, f"stability certificate: uncertified: {cert.reason}"]
        return inner_res, replace(outer_res, certificate=cert, warnings=notes), model
    # r̄_i → y_i, realised as one interconnection: its poles cluster near 1 (integrators, slow modes)
    remainder = family_closed_loop(as_state_space(model), inner_res.family.paths(inner_res.theta))
    outer_res = vrft.attach_certificate(
        outer_res, rbar, y_inner, Ts, excitation=exogenous, model=remainder, integrator=integrator, lowest=lowest
    )
    return inner_res, outer_res, model


def _refined(res: vrft.VRFTResult, model, M, W) -> vrft.VRFTResult:
    """``res`` with its gains moved to the least model-matching cost on ``model`` (PID gains kept ≥ 0)."""
    family = res.family
    # ki may rise from VRFT's, never fall below it: J_MR barely sees ki on a plant like (6.5), and a free
    # search there drives it to 0 (tuning.refine); on a near-integrator it matters, and more is what M needs
    start = dict(zip(family.names, res.theta, strict=True))
    floors = {"kp": 1e-9, "ki": max(float(start.get("ki", 0.0)), 0.0), "kd": 0.0, "kff": 0.0}
    lower = [floors.get(n) for n in family.names]
    found = _refine.model_matching(model, family, res.theta, M, W=W, lower=lower)
    if not found.improved:
        return res
    note = (
        f"gains refined on the plant model to the least model-matching cost: J_MR {found.cost_start:.4g} → "
        f"{found.cost:.4g}, ki no lower than VRFT's (VRFT's {family.gains(res.theta)})"
    )
    return replace(
        res,
        theta=found.theta,
        gains=family.gains(found.theta),
        controller=family.controller(found.theta, float(M.dt)),
        warnings=[*res.warnings, note],
        method=f"{res.method} + model-matching refinement",
    )


def _outer_integrator(option, y_inner: np.ndarray, y_outer: np.ndarray, Ts: float):
    """(integrator TF, None) when the factorisation applies, else (None, why not)."""
    if option is None:
        return None, "no y_i → y_o integrator was given: the outer plant integrates and small gain does not apply"
    if isinstance(option, control.TransferFunction):
        return option, None
    if option != "auto":
        raise TuningInputError(f"outer_integrator must be a TransferFunction, 'auto' or None, got {option!r}")
    confirmed, figures = integrates(y_inner, y_outer, Ts)
    if not confirmed:
        return None, f"y_o is not the integral of y_i in these data ({figures}): give outer_integrator explicitly"
    return px4.integrator(Ts), None


def inner_reference(u: np.ndarray, y_inner: np.ndarray, family: ControllerFamily, theta: Sequence[float]) -> np.ndarray:
    """r̄_i = C_r⁻¹(u + C_y·y_i): the inner setpoint consistent with the recorded u and y_i.

    Raises :class:`~tuning.exceptions.NonMinimumPhaseError` when C_r(z, θ) has a zero on or
    outside the unit circle (its inverse would be unstable), and TuningInputError when C_r is
    strictly proper (its inverse would be non-causal).

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import cascade, controllers
    >>> fam = controllers.proportional()
    >>> cascade.inner_reference(np.array([2.0, 4.0]), np.array([1.0, 1.0]), fam, [2.0]).tolist()
    [2.0, 3.0]
    """
    sig = check_signals(u=u, y_inner=y_inner)
    (Nr, Dc), (Ny, _) = family.paths(theta)
    if len(Nr) < len(Dc) or not np.any(Nr):
        raise TuningInputError(
            "the inner controller's reference path is strictly proper (e.g. a pure integrator), so "
            "r̄_i = C_i⁻¹u + y_i would be non-causal: include a proportional term in the inner family"
        )
    zeros = np.roots(Nr)
    if zeros.size and np.max(np.abs(zeros)) >= 1.0 - 1e-9:
        worst = zeros[np.argmax(np.abs(zeros))]
        raise NonMinimumPhaseError(
            f"the tuned inner controller C_i(z, θ̂_i) = {family.gains(theta)} has a zero at z = {worst:.6g} "
            f"(|z| = {abs(worst):.4g} >= 1): it is not minimum phase, so r̄_i = C_i⁻¹u + y_i is unbounded. "
            "Relax M_i (lower its bandwidth or raise its damping) and tune again (thesis Algorithm 2, step 7)",
            tuple(zeros),
        )
    rbar = lfilter((Dc, Nr), sig["u"])
    if family.is_siso:
        return rbar + sig["y_inner"]
    return rbar + lfilter((Ny, Nr), sig["y_inner"])


def _split_instrument(instrument):
    if instrument is None:
        return None, None
    if isinstance(instrument, tuple):
        if len(instrument) != 2:
            raise TuningInputError("instrument pair must be (inner, outer)")
        return instrument
    if isinstance(instrument, vrft.ARX):
        return instrument, instrument
    if isinstance(instrument, vrft.OE):
        # y_o integrates y_i in every cascade ddtune tunes (angle from rate, position from velocity).
        return instrument, vrft.OE(instrument.nb, instrument.nf, None, instrument.integrators + 1)
    raise TuningInputError(
        f"a single {type(instrument).__name__} instrument carries one signal; give a pair (inner, outer), "
        "e.g. (vrft.Repeated(y_inner2), vrft.Repeated(y_outer2))"
    )
