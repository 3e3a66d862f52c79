"""Black-box plant identification used to build instruments: least-squares ARX."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ._lti import check_signals, lfilter
from .exceptions import NotIdentifiableError, TuningInputError

__all__ = ["ARXFit", "ARXModel", "arx", "estimate_delay"]


@dataclass(frozen=True)
class ARXFit:
    """How well an ARX model explains its data.

    Attributes
    ----------
    nrmse : float
        ‖y − ŷ_sim‖ / ‖y − ȳ‖ of the simulated (not predicted) output; 0 is a perfect fit.
    fit_percent : float
        100·(1 − nrmse), the figure MATLAB's ``compare`` prints.
    one_step_rmse : float
        RMS of the one-step-ahead prediction error (the least-squares residual).
    """

    nrmse: float
    fit_percent: float
    one_step_rmse: float


class ARXModel(control.TransferFunction):
    """A control.TransferFunction identified by :func:`arx`, carrying its orders and fit."""

    na: int
    nb: int
    nk: int
    fit: ARXFit


def arx(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, Ts: float | bool = True) -> ARXModel:
    """Least-squares ARX model A(q)y(t) = B(q)u(t − nk) + e(t).

    A(q) = 1 + a₁q⁻¹ + … + a_na q⁻ⁿᵃ, B(q) = b₁ + b₂q⁻¹ + … + b_nb q⁻⁽ⁿᵇ⁻¹⁾.

    Parameters
    ----------
    u, y : array_like
        Input and output, same length, uniformly sampled.
    na, nb, nk : int
        Orders and input delay in samples (nb >= 1; nk >= 0).
    Ts : float, optional
        Sample time given to the returned model.

    Returns
    -------
    ARXModel
        The model B(z)z⁻ⁿᵏ/A(z) as a control.TransferFunction, with ``.fit`` (:class:`ARXFit`).

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import identify
    >>> u = np.random.default_rng(0).standard_normal(500)
    >>> y = np.zeros(500)
    >>> for t in range(2, 500):
    ...     y[t] = 0.8 * y[t - 1] + 0.5 * u[t - 2]
    >>> m = identify.arx(u, y, 1, 1, 2, Ts=0.01)
    >>> [round(float(c), 6) for c in m.den[0][0]], round(m.fit.fit_percent, 3)
    ([1.0, -0.8, 0.0], 100.0)
    """
    sig = check_signals(u=u, y=y)
    u, y = sig["u"], sig["y"]
    for name, v, low in (("na", na, 0), ("nb", nb, 1), ("nk", nk, 0)):
        if int(v) != v or v < low:
            raise TuningInputError(f"{name} must be a whole number >= {low}, got {v!r}")
    na, nb, nk = int(na), int(nb), int(nk)
    start = max(na, nk + nb - 1)
    n_rows = u.size - start
    n_par = na + nb
    if n_rows < 10 * n_par:
        raise TuningInputError(
            f"ARX({na},{nb},{nk}) needs at least {start + 10 * n_par} samples (10 per parameter), got {u.size}"
        )
    Phi, target = _regression(u, y, na, nb, nk)
    _require_full_rank(Phi, [f"a{i}" for i in range(1, na + 1)] + [f"b{j}" for j in range(1, nb + 1)])
    theta, *_ = np.linalg.lstsq(Phi, target, rcond=None)
    a, b = theta[:na], theta[na:]
    n = max(na, nk + nb - 1)
    den = np.zeros(n + 1)
    den[0] = 1.0
    den[1 : na + 1] = a
    num = np.zeros(n + 1)
    num[nk : nk + nb] = b
    model = ARXModel(num, den, Ts)
    model.na, model.nb, model.nk = na, nb, nk
    y_sim = lfilter((num, den), u)
    spread = np.linalg.norm(y - y.mean())
    nrmse = float(np.linalg.norm(y - y_sim) / spread) if spread > 0 else float("inf")
    residual = target - Phi @ theta
    rmse = float(np.sqrt(np.mean(residual**2)))
    model.fit = ARXFit(nrmse=nrmse, fit_percent=100.0 * (1.0 - nrmse), one_step_rmse=rmse)
    return model


def estimate_delay(u: np.ndarray, y: np.ndarray, na: int, nb: int, max_delay: int = 30) -> int:
    """Input delay nk in samples that minimises the one-step error of ARX(na, nb, nk).

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import identify
    >>> u = np.random.default_rng(1).standard_normal(800)
    >>> y = np.zeros(800)
    >>> for t in range(4, 800):
    ...     y[t] = 0.5 * y[t - 1] + u[t - 4]
    >>> identify.estimate_delay(u, y, 2, 2)
    4
    """
    sig = check_signals(u=u, y=y)
    losses = np.array([_one_step_loss(sig["u"], sig["y"], na, nb, nk) for nk in range(0, int(max_delay) + 1)])
    # Delays nk-1 and nk fit alike when B's leading coefficient can vanish: take the longest delay
    # whose loss is indistinguishable from the least.
    tied = np.flatnonzero(losses <= losses.min() * (1.0 + 1e-3) + 1e-12)
    return int(tied.max())


def _regression(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> tuple[np.ndarray, np.ndarray]:
    start = max(na, nk + nb - 1)
    cols = [-y[start - i : u.size - i] for i in range(1, na + 1)]
    cols += [u[start - nk - j : u.size - nk - j] for j in range(nb)]
    return np.column_stack(cols), y[start:]


def _one_step_loss(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> float:
    # Rank deficiency is no obstacle here: an over-parametrised exact fit still has the least loss.
    Phi, target = _regression(u, y, na, nb, nk)
    theta, *_ = np.linalg.lstsq(Phi, target, rcond=None)
    return float(np.sqrt(np.mean((target - Phi @ theta) ** 2)))


def _require_full_rank(Phi: np.ndarray, names: list[str], what: str = "ARX regression") -> None:
    """Raise NotIdentifiableError naming the parameters a rank-deficient regressor cannot fix."""
    bad = unidentifiable(Phi, names)
    if bad:
        raise NotIdentifiableError(
            f"the excitation leaves the {what} rank-deficient: {', '.join(bad)} cannot be told apart "
            "from the others; excite more frequencies (e.g. a PRBS) or drop those parameters",
            tuple(bad),
        )


def unidentifiable(Phi: np.ndarray, names: list[str], rcond: float = 1e-8) -> list[str]:
    """Names of the columns of ``Phi`` that lie in (or near) its null space."""
    norms = np.linalg.norm(Phi, axis=0)
    dead = [names[i] for i in np.flatnonzero(norms == 0)]
    if dead:
        return dead
    _, s, vt = np.linalg.svd(Phi / norms, full_matrices=False)
    small = s < rcond * s[0]
    if not small.any():
        return []
    null = vt[small]
    weight = np.sqrt((null**2).sum(axis=0))
    return [names[i] for i in np.flatnonzero(weight > 0.1)]
