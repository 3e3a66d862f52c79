"""Closed-loop experiments on linear plant models: one loop or a two-loop cascade, exact and noise-aware."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from ._lti import as_poly, check_signals, lfilter
from .controllers import ControllerFamily
from .exceptions import TuningInputError

__all__ = ["ClosedLoopExperiment", "closed_loop_experiment"]

Controller = tuple[ControllerFamily, Sequence[float]]


@dataclass(frozen=True, eq=False)
class ClosedLoopExperiment:
    """Signals of a closed-loop experiment, as a flight log would record them.

    Attributes
    ----------
    u : ndarray
        The controller's total command (torque setpoint), excitation included, disturbance not.
    y_inner, y_outer : ndarray
        Measured inner and outer outputs (noise included); ``y_outer`` is None for one loop.
    r_inner : ndarray
        The inner loop's setpoint as logged (rate setpoint), excitation included when it is
        injected at the reference.
    y_inner_true, y_outer_true : ndarray
        The same outputs without measurement noise.
    """

    u: np.ndarray
    y_inner: np.ndarray
    y_outer: np.ndarray | None
    r_inner: np.ndarray
    y_inner_true: np.ndarray
    y_outer_true: np.ndarray | None


def closed_loop_experiment(
    plant: control.TransferFunction,
    inner: Controller,
    excitation: np.ndarray,
    *,
    where: str = "input",
    outer_plant: control.TransferFunction | None = None,
    outer: Controller | None = None,
    outer_input: str = "inner",
    setpoint: np.ndarray | None = None,
    input_disturbance: np.ndarray | None = None,
    noise_inner: np.ndarray | None = None,
    noise_outer: np.ndarray | None = None,
) -> ClosedLoopExperiment:
    """Simulate an experiment in closed loop with stabilising controllers, exactly (LTI algebra).

    One loop: u = ū_in + C_r·(r + ū_ref) − C_y·(y + ν). Cascade: the outer controller sets the
    inner setpoint r_i = C_r,o·r_o − C_y,o·(y_o + ν_o) + ū_ref and u = ū_in + C_r,i·r_i −
    C_y,i·(y_i + ν_i). The plant sees u + d (an input disturbance: gusts, rotor noise). The
    excitation is ū_in when ``where="input"`` (thesis figure 4.1) and ū_ref when
    ``where="reference"`` (PX4's autotuner: steps on the rate setpoint).

    Every signal is one rational filter of the exogenous inputs over the closed-loop
    characteristic polynomial χ (stable when the controllers stabilise the plant), applied from a
    zero initial state.

    Parameters
    ----------
    plant : control.TransferFunction
        u → y_i (e.g. pitching moment → pitch rate).
    inner, outer : (ControllerFamily, theta)
        The stabilising controllers C_d.
    excitation : array_like
        ū, the injected excitation.
    where : {"input", "reference"}
        Where the excitation enters.
    outer_plant : control.TransferFunction, optional
        y_i → y_o (``outer_input="inner"``, e.g. the integrator) or u → y_o (``"u"``).
    setpoint : array_like, optional
        r (one loop) or r_o (cascade); zero by default (the thesis's θ̄ = 0).
    input_disturbance, noise_inner, noise_outer : array_like, optional
        d, ν_i, ν_o.

    Returns
    -------
    ClosedLoopExperiment

    Examples
    --------
    >>> import control, numpy as np
    >>> from tuning import controllers, simulation
    >>> P = control.tf([0.5], [1, -0.9], 1.0)
    >>> exp = simulation.closed_loop_experiment(P, (controllers.pid(1.0, "p"), [0.4]), np.ones(50))
    >>> round(float(exp.y_inner[-1]), 6)   # P/(1 + C·P) at DC: 5/(1 + 0.4·5)
    1.666667
    """
    if where not in ("input", "reference"):
        raise TuningInputError(f"where must be 'input' or 'reference', got {where!r}")
    if (outer is None) != (outer_plant is None):
        raise TuningInputError("a cascade needs both outer and outer_plant (or neither, for one loop)")
    n = np.asarray(excitation).size
    zeros = np.zeros(n)
    sig = check_signals(
        excitation=excitation,
        setpoint=zeros if setpoint is None else setpoint,
        input_disturbance=zeros if input_disturbance is None else input_disturbance,
        noise_inner=zeros if noise_inner is None else noise_inner,
        noise_outer=zeros if noise_outer is None else noise_outer,
    )
    Ni, D, No = _plant_polys(plant, outer_plant, outer_input)
    (Nri, Dci), (Nyi, _) = inner[0].paths(inner[1])
    if outer is None:
        Nro, Nyo, Dco = np.array([1.0]), np.array([0.0]), np.array([1.0])
    else:
        (Nro, Dco), (Nyo, _) = outer[0].paths(outer[1])
    pm = np.polymul
    chi = np.polyadd(np.polyadd(pm(pm(Dci, Dco), D), pm(pm(Nyi, Dco), Ni)), pm(pm(Nri, Nyo), No))
    roots = np.roots(chi)
    if roots.size and np.max(np.abs(roots)) >= 1.0:
        raise TuningInputError(
            f"the stabilising controller does not stabilise this plant: a closed-loop pole lies at "
            f"|z| = {np.max(np.abs(roots)):.6g}"
        )
    u_in = sig["excitation"] if where == "input" else zeros
    u_ref = sig["excitation"] if where == "reference" else zeros
    drive = [
        (pm(Dci, Dco), u_in),
        (pm(Nri, Dco), u_ref),
        (pm(Nri, Nro), sig["setpoint"]),
        (pm(Dci, Dco), sig["input_disturbance"]),
        (-pm(Nyi, Dco), sig["noise_inner"]),
        (-pm(Nri, Nyo), sig["noise_outer"]),
    ]

    def response(out_num: np.ndarray) -> np.ndarray:
        total = np.zeros(n)
        for num, x in drive:
            if np.any(x) and np.any(num):
                total += lfilter((pm(out_num, num), chi), x)
        return total

    plant_input = response(D)
    y_i = response(Ni)
    u = plant_input - sig["input_disturbance"]
    y_im = y_i + sig["noise_inner"]
    if outer is None:
        return ClosedLoopExperiment(u, y_im, None, sig["setpoint"] + u_ref, y_i, None)
    y_o = response(No)
    y_om = y_o + sig["noise_outer"]
    r_i = lfilter((Nro, Dco), sig["setpoint"]) - lfilter((Nyo, Dco), y_om) + u_ref
    return ClosedLoopExperiment(u, y_im, y_om, r_i, y_i, y_o)


def _plant_polys(
    plant: control.TransferFunction, outer_plant: control.TransferFunction | None, outer_input: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N_i, D, N_o): both plants u → y over one denominator D."""
    Ni, Di = as_poly(plant, "plant")
    if outer_plant is None:
        return Ni, Di, np.array([0.0])
    Ng, Dg = as_poly(outer_plant, "outer_plant")
    if outer_input == "inner":
        return np.polymul(Ni, Dg), np.polymul(Di, Dg), np.polymul(Ni, Ng)
    if outer_input != "u":
        raise TuningInputError(f"outer_input must be 'inner' or 'u', got {outer_input!r}")
    Ni, Di, Ng, Dg = Ni / Di[0], Di / Di[0], Ng / Dg[0], Dg / Dg[0]
    # One denominator for both: the larger when it holds the other (e.g. u → angle = rate·Ts/(z−1)),
    # else the product; a needlessly high order with repeated slow poles would cost accuracy.
    for big, small, n_big, n_small, swap in ((Dg, Di, Ng, Ni, False), (Di, Dg, Ni, Ng, True)):
        q, rem = np.polydiv(big, small)
        if len(big) >= len(small) and np.allclose(rem, 0.0, atol=1e-10 * np.max(np.abs(big))):
            scaled = np.polymul(n_small, q)
            return (n_big, big, scaled) if swap else (scaled, big, n_big)
    return np.polymul(Ni, Dg), np.polymul(Di, Dg), np.polymul(Ng, Di)
