"""Model-matching refinement: the gains of a family that best match a reference model on an identified plant.

VRFT minimises the virtual-reference cost, which equals the model-matching cost
J_MR = mean |T(θ) − M|²·|W|² only to second order around the ideal controller. When the family
cannot reach M — PX4's D term acts on a derivative low-passed at ``IMU_DGYRO_CUTOFF``, which costs
about −38° at 56 rad/s — the two minimisers part: on the thesis's plant (6.5) with its models
(6.2), VRFT's inner gains cost 1.18 × the class optimum. The data already gave a plant model Ĝ
(the OE instrument's, or the closed-loop PBSID one the certificate uses); :func:`model_matching`
minimises J_MR on Ĝ from VRFT's gains, over the stabilising gains within the bounds given (PX4's
documented ranges: kp > 0, ki ≥ 0, kd ≥ 0). The result is certified on the data as any other
tuning is — the refinement is only as good as Ĝ, and the certificate is what checks Ĝ's errors.

The cascade keeps VRFT's integral gain (``fixed=("ki",)``): J_MR on a uniform grid to π/Ts is
nearly blind to it — on plant (6.5) it changes by 5 % over ki ∈ [0, 0.25], since the integrator
acts below a few rad/s — so a free search drives ki to its bound, losing the integral action that
rejects a steady torque and leaving C_r's zero on the unit circle (r̄_i unbounded), for a gain in
J_MR of a few per cent that the data cannot confirm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import optimize

from ._lti import as_state_space, feedback_poles, freqresp, state_space_freqresp
from .controllers import ControllerFamily
from .exceptions import TuningInputError

__all__ = ["Refinement", "model_matching"]

_RESTARTS = 4


@dataclass(frozen=True)
class Refinement:
    """Outcome of :func:`model_matching`.

    Attributes
    ----------
    theta : ndarray
        The refined parameters (``theta_start`` when nothing better was found).
    cost, cost_start : float
        J_MR on the model at ``theta`` and at the start.
    improved : bool
        Whether ``theta`` differs from the start.
    """

    theta: np.ndarray
    cost: float
    cost_start: float
    improved: bool


def model_matching(
    model,
    family: ControllerFamily,
    theta_start: Sequence[float],
    M: control.TransferFunction,
    *,
    W: control.TransferFunction | None = None,
    lower: Sequence[float | None] | None = None,
    upper: Sequence[float | None] | None = None,
    fixed: Sequence[str] = (),
    n_grid: int = 1024,
    max_evaluations: int = 600,
) -> Refinement:
    """θ minimising J_MR = mean over [0, π/Ts] of |T(θ) − M|²|W|² with T the loop ``family(θ)`` closes on ``model``.

    Parameters
    ----------
    model : control.TransferFunction or control.StateSpace
        The plant model Ĝ (u → y), discrete.
    family, theta_start : ControllerFamily, array_like
        The controller family and where to start (VRFT's estimate).
    M, W : control.TransferFunction
        The reference model and an optional weighting.
    lower, upper : sequence, optional
        Bounds per parameter (None: unbounded); a bound of 0 is kept strictly for kp-like
        parameters by the caller giving a small positive value.
    fixed : sequence of str
        Parameters kept at ``theta_start`` (by name, e.g. ``("ki",)``).
    n_grid, max_evaluations
        Frequency grid (midpoint rule, as :func:`tuning.validate.model_matching_cost`) and the
        Nelder–Mead budget.

    Returns
    -------
    Refinement
        Only stabilising θ (on the model) are admitted; the start is returned when it is the best.

    Examples
    --------
    A PI controller detuned from the one that generated M comes back to it:

    >>> import control
    >>> from tuning import controllers, refine, validate
    >>> P = control.tf([0.5], [1, -0.9], 1.0)
    >>> fam = controllers.pid(1.0, "pi")
    >>> M = validate.closed_loop(P, fam, [0.6, 0.2])
    >>> r = refine.model_matching(P, fam, [0.4, 0.3], M)
    >>> [round(float(x), 4) for x in r.theta], r.cost < 1e-10
    ([0.6, 0.2], True)
    """
    theta0 = np.asarray(theta_start, float)
    if theta0.ndim != 1 or theta0.size != len(family.names):
        raise TuningInputError(f"theta_start must have {len(family.names)} values ({family.names}), got {theta0}")
    G = as_state_space(model, "model")
    Ts = float(M.dt)
    w = (np.arange(n_grid) + 0.5) * np.pi / (n_grid * Ts)
    g = state_space_freqresp(G, w, Ts)
    m = np.squeeze(control.frequency_response(M, w).complex)
    weight = np.ones(n_grid) if W is None else np.abs(np.squeeze(control.frequency_response(W, w).complex)) ** 2
    low = np.array([-np.inf if b is None else b for b in (lower or [None] * theta0.size)], float)
    high = np.array([np.inf if b is None else b for b in (upper or [None] * theta0.size)], float)

    # C_r and C_y are linear in θ over a fixed denominator: their numerators and responses are
    # formed once per parameter (family.paths costs milliseconds; the search calls it hundreds of times)
    Nr, Ny, Dc = _linear_paths(family, theta0)
    cr_basis = np.array([freqresp((n, Dc), w, Ts) for n in Nr])
    cy_basis = np.array([freqresp((n, Dc), w, Ts) for n in Ny])

    def cost(theta: np.ndarray) -> float:
        if np.any(theta < low) or np.any(theta > high):
            return np.inf
        poles = feedback_poles((theta @ Ny, Dc), G)
        if poles.size and np.max(np.abs(poles)) >= 1.0:
            return np.inf
        T = (theta @ cr_basis) * g / (1.0 + (theta @ cy_basis) * g)
        return float(np.mean(np.abs(T - m) ** 2 * weight))

    unknown = sorted(set(fixed) - set(family.names))
    if unknown:
        raise TuningInputError(f"fixed names {unknown} are not parameters of the family ({family.names})")
    free = np.array([n not in fixed for n in family.names])
    original = cost(theta0)
    theta0 = np.clip(theta0, low, high)  # a start outside the bounds starts from the nearest point inside
    start = cost(theta0)
    # Nelder–Mead's simplex collapses on a ridge (a gain at its bound, scales decades apart): restart it
    # from where it stopped, rescaled there, until a restart gains nothing (the standard remedy)
    best, value = theta0, start
    for _ in range(_RESTARTS):
        scale = np.where(np.abs(best) > 0, np.abs(best), np.where(np.abs(theta0) > 0, np.abs(theta0), 1e-3))
        origin = best

        def full(x: np.ndarray, origin=origin, scale=scale) -> np.ndarray:
            theta = origin.copy()
            theta[free] = x * scale[free]
            return theta

        with np.errstate(invalid="ignore"):  # a simplex of infeasible (inf) points: inf − inf in its test
            res = optimize.minimize(
                lambda x, full=full: cost(full(x)),
                np.ones(int(free.sum())),
                method="Nelder-Mead",
                options={
                    "xatol": 1e-6,
                    "fatol": 1e-12 * (start if np.isfinite(start) else 1.0),
                    "maxfev": max_evaluations,
                },
            )
        found = full(res.x)
        found_value = cost(found)
        if not found_value < value - 1e-6 * abs(value):
            break
        best, value = found, found_value
    if not np.isfinite(value) or value >= start - 1e-9 * start - 1e-20:  # no gain beyond rounding
        moved = not np.array_equal(theta0, np.asarray(theta_start, float)) and np.isfinite(start)
        return Refinement(theta0, start, original, moved)
    return Refinement(best, value, original, True)


def _linear_paths(family: ControllerFamily, theta0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N_r rows, N_y rows, D*): C_r(θ) = (θ·N_r)/D*, C_y(θ) = (θ·N_y)/D*, one row per parameter."""
    rows_r, rows_y, den = [], [], None
    for unit in np.eye(theta0.size):
        (nr, dc), (ny, _) = family.paths(unit)
        den = dc
        width = len(dc)
        rows_r.append(np.concatenate([np.zeros(width - len(nr)), nr]))
        rows_y.append(np.concatenate([np.zeros(width - len(ny)), ny]))
    Nr, Ny = np.array(rows_r), np.array(rows_y)
    (nr0, _), (ny0, _) = family.paths(theta0)
    if not (np.allclose(theta0 @ Nr[:, -len(nr0) :], nr0) and np.allclose(theta0 @ Ny[:, -len(ny0) :], ny0)):
        raise TuningInputError(f"the {family.kind} family is not linear in its parameters: it cannot be refined")
    return Nr, Ny, den
