"""Model-based checks of a tuned controller: closed loops, model-matching cost, step metrics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from ._lti import Poly, as_poly, as_state_space, crossover, dt_of, feedback_poles, freqresp, to_tf
from .controllers import ControllerFamily
from .exceptions import TuningInputError

__all__ = [
    "LoopFigures",
    "StepMetrics",
    "cascade_closed_loop",
    "closed_loop",
    "is_stable",
    "loop_figures",
    "model_matching_cost",
    "step_metrics",
]


def closed_loop(
    plant: control.TransferFunction, family: ControllerFamily, theta: Sequence[float]
) -> control.TransferFunction:
    """Closed loop r → y of ``plant`` with u = C_r(z,θ)·r − C_y(z,θ)·y.

    Built by polynomial algebra over the controller's common denominator D*, as
    T = N_p·N_r / (D_p·D* + N_p·N_y), so its poles are exactly the closed-loop poles (no
    spurious pole–zero pairs from a TF quotient).

    Examples
    --------
    >>> import control
    >>> from tuning import controllers, validate
    >>> P = control.tf([1], [1, -0.6], 1.0)
    >>> T = validate.closed_loop(P, controllers.proportional(), [0.5])
    >>> [round(float(c), 12) for c in T.den[0][0]]
    [1.0, -0.1]
    """
    Np, Dp = as_poly(plant, "plant")
    dt = plant.dt
    dt_of(plant, "plant")
    (Nr, Dc), (Ny, _) = family.paths(theta)
    num = np.polymul(Np, Nr)
    den = np.polyadd(np.polymul(Dp, Dc), np.polymul(Np, Ny))
    return _normalised((num, den), dt)


def cascade_closed_loop(
    plant: control.TransferFunction,
    outer_plant: control.TransferFunction,
    inner: ControllerFamily,
    theta_inner: Sequence[float],
    outer: ControllerFamily,
    theta_outer: Sequence[float],
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """(T_i, T_o): the inner loop r_i → y_i and the whole cascade r_o → y_o.

    ``outer_plant`` maps y_i to y_o (e.g. the integrator Ts/(z−1) from pitch rate to angle), so
    the outer loop sees T_i·outer_plant.
    """
    Ti = closed_loop(plant, inner, theta_inner)
    Ni, Di = as_poly(Ti)
    Ng, Dg = as_poly(outer_plant, "outer_plant")
    Po = _normalised((np.polymul(Ni, Ng), np.polymul(Di, Dg)), plant.dt)
    return Ti, closed_loop(Po, outer, theta_outer)


def _normalised(poly: Poly, dt: float | bool) -> control.TransferFunction:
    num, den = poly
    lead = den[np.flatnonzero(np.abs(den) > 0)[0]]
    num, den = np.trim_zeros(num / lead, "f"), np.trim_zeros(den / lead, "f")
    return to_tf((num if num.size else np.array([0.0]), den), dt)


def model_matching_cost(
    T: control.TransferFunction,
    M: control.TransferFunction,
    W: control.TransferFunction | None = None,
    *,
    n_grid: int = 4096,
    convention: str = "mean",
) -> float:
    """J_MR = mean over a uniform grid on [0, π/Ts] of |T − M|²·|W|².

    The grid is the midpoint rule ωₖ = (k + ½)·π/(n·Ts), k = 0…n−1, which for these periodic,
    even integrands converges geometrically. ``convention="2pi"`` returns 2π·Σh², h the impulse
    response of (T − M)·W — the figure Campi, Lecchini and Savaresi (2002) print; by Parseval it
    is 2π times the mean.

    Examples
    --------
    Campi et al. 2002, Example 1, at θ̄ = 0.339 (the paper prints 1.3503):

    >>> import control
    >>> from tuning import controllers, validate
    >>> P = control.tf([1], [1, -0.6], 1.0)
    >>> M = control.tf([0.6], [1, -0.4], 1.0)
    >>> fam = controllers.linear([control.tf([1, 0], [1, -1], 1.0)])
    >>> round(validate.model_matching_cost(validate.closed_loop(P, fam, [0.339]), M, convention="2pi"), 4)
    1.3503
    """
    Ts = _common_dt(T, M, W)
    omega = (np.arange(n_grid) + 0.5) * np.pi / (n_grid * Ts)
    err = freqresp(as_poly(T, "T"), omega, Ts) - freqresp(as_poly(M, "M"), omega, Ts)
    if W is not None:
        err = err * freqresp(as_poly(W, "W"), omega, Ts)
    mean = float(np.mean(np.abs(err) ** 2))
    if convention == "mean":
        return mean
    if convention == "2pi":
        return 2.0 * np.pi * mean
    raise TuningInputError(f"convention must be 'mean' or '2pi', got {convention!r}")


def _common_dt(*systems: control.TransferFunction | None) -> float:
    dts = {dt_of(s, "system") for s in systems if s is not None} - {None}
    if len(dts) != 1:
        raise TuningInputError(f"systems must share one explicit sample time, got {sorted(dts) or 'none'}")
    return float(dts.pop())


@dataclass(frozen=True)
class StepMetrics:
    """Unit-step response figures.

    Attributes
    ----------
    rise_time : float
        10 % → 90 % of the final value [s].
    overshoot : float
        Peak above the final value, in percent of it.
    settling_time : float
        Last entry into the ±2 % band [s].
    steady_state_error : float
        1 − T(1) (the DC gain's shortfall); nan when T is unstable.
    peak : float
        Peak value of the response.
    """

    rise_time: float
    overshoot: float
    settling_time: float
    steady_state_error: float
    peak: float


def step_metrics(T: control.TransferFunction, t_end: float) -> StepMetrics:
    """Rise time, overshoot, settling time and steady-state error of T's unit-step response.

    Uses ``control.step_info`` on [0, t_end]; an unstable T gives inf times and nan error.

    Examples
    --------
    >>> import control
    >>> from tuning import validate
    >>> m = validate.step_metrics(control.tf([0.5], [1, -0.5], 0.01), 1.0)
    >>> round(m.overshoot, 6), round(m.steady_state_error, 12)
    (0.0, 0.0)
    """
    Ts = _common_dt(T)
    t = np.arange(0.0, t_end + 0.5 * Ts, Ts)
    if not is_stable(T):
        return StepMetrics(float("inf"), float("inf"), float("inf"), float("nan"), float("inf"))
    info = control.step_info(T, T=t, SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
    return StepMetrics(
        rise_time=float(info["RiseTime"]),
        overshoot=float(info["Overshoot"]),
        settling_time=float(info["SettlingTime"]),
        steady_state_error=float(1.0 - np.real(control.dcgain(T))),
        peak=float(info["Peak"]),
    )


def is_stable(T: control.TransferFunction) -> bool:
    """True when every pole is strictly inside the unit circle (discrete) or left half-plane.

    Examples
    --------
    >>> import control
    >>> from tuning import validate
    >>> validate.is_stable(control.tf([1], [1, -1.01], 1.0))
    False
    """
    poles = control.poles(T)
    if T.dt is None or T.dt == 0:
        return bool(np.all(np.real(poles) < 0))
    return bool(np.all(np.abs(poles) < 1.0))


@dataclass(frozen=True)
class LoopFigures:
    """How fast and how well damped the feedback loop C_y·G is (:func:`loop_figures`).

    Attributes
    ----------
    crossover : float
        The highest frequency [rad/s] where |C_y·G| falls through 1 (0 when it never reaches 1).
    phase_margin : float
        180° + ∠C_y·G there [degrees] (nan without a crossover).
    stable : bool
        Whether the loop's closed-loop poles are inside the unit circle.
    """

    crossover: float
    phase_margin: float
    stable: bool


def loop_figures(model, family: ControllerFamily, theta: Sequence[float], n_grid: int = 8192) -> LoopFigures:
    """Crossover, phase margin and stability of the loop ``family(θ)``'s feedback path closes on ``model``.

    Only the feedback path C_y enters (the reference path does not change the loop), so these
    compare two gain sets on one plant model: what a log flew and what was tuned from it.

    Examples
    --------
    >>> import control
    >>> from tuning import controllers, validate
    >>> f = validate.loop_figures(control.tf([0.5], [1, -0.9], 0.01), controllers.proportional(), [1.0])
    >>> round(f.crossover, 1), round(f.phase_margin, 1), f.stable
    (52.2, 86.2, True)
    """
    G = as_state_space(model, "model")
    Ts = float(model.dt)
    (_, Dc), (Ny, _) = family.paths(theta)
    w = (np.arange(n_grid) + 0.5) * np.pi / (n_grid * Ts)
    w_c, at_crossover = crossover((Ny, Dc), G, w, Ts)
    poles = feedback_poles((Ny, Dc), G)
    stable = bool(not poles.size or np.max(np.abs(poles)) < 1.0)
    if not w_c:
        return LoopFigures(0.0, float("nan"), stable)
    return LoopFigures(w_c, float(180.0 + np.degrees(np.angle(at_crossover))), stable)
