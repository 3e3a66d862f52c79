"""Black-box plant identification for instruments and certificates: ARX, output-error (Steiglitz–McBride), PBSID."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg, signal

from ._lti import (
    check_signals,
    lfilter,
    reflect_into_unit_circle,
    require_identifiable,
    truncated_lstsq,
    unidentifiable,
)
from ._memo import Memo, record_key
from .exceptions import NotIdentifiableError, TuningInputError

__all__ = ["ARXFit", "IdentifiedModel", "SubspaceModel", "arx", "choose_order", "estimate_delay", "oe", "pbsid"]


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


class IdentifiedModel(control.TransferFunction):
    """A control.TransferFunction identified from data, carrying its structure and fit.

    Attributes
    ----------
    structure : str
        E.g. ``"ARX(5,5,6)"`` or ``"OE(5,5,6)+1 integrator"``.
    nk : int
        Input delay in samples.
    fit : ARXFit
        Fit figures on the identification data.
    warnings : tuple of str
        What the fit had to work around (orders lowered on collinear regressors).
    """

    structure: str
    nk: int
    fit: ARXFit
    warnings: tuple[str, ...]


def arx(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, Ts: float | bool = True) -> IdentifiedModel:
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
    IdentifiedModel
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
    na, nb, nk = _check_orders(u.size, na=na, nb=nb, nk=nk)
    na, nb, notes = _identifiable_orders(u, y, na, nb, nk, "ARX")
    a, b, residual, _ = _arx_fit(u, y, na, nb, nk)
    num, den = _from_q(np.concatenate([np.zeros(nk), b]), np.concatenate([[1.0], a]))
    rmse = float(np.sqrt(np.mean(residual**2)))
    return _model((num, den), Ts, f"ARX({na},{nb},{nk})", nk, u, y, rmse, notes=notes)


def _identifiable_orders(
    u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int, structure: str, intercept: bool = False
) -> tuple[int, int, list[str]]:
    """Orders (na, nb) at which A(q)y = B(q)u(t − nk) is identifiable, lowered together if need be.

    An input too poor for nb lags is refused (that is the excitation's fault, and no order
    helps). Collinear regressors with a rich input mean the model has more poles and zeros than
    the data carry — noise-free data, or a plant of lower order — so both orders are lowered
    until the regression is well posed, and a warning says so.
    """
    Phi, _ = _regression(u, y, na, nb, nk)
    b_names = [f"b{j}" for j in range(1, nb + 1)]
    require_identifiable(Phi[:, na:], b_names, f"{structure} regression (the input's own lags)")
    lowered = na, nb
    while True:
        Phi, _ = _regression(u, y, *lowered, nk)
        if intercept:
            Phi = np.column_stack([Phi, np.ones(Phi.shape[0])])
        names = [f"c{i}" for i in range(Phi.shape[1])]
        if not unidentifiable(Phi, names) or lowered[0] == 0 or lowered[1] == 1:
            break
        lowered = lowered[0] - 1, max(lowered[1] - 1, 1)
    if lowered == (na, nb):
        return na, nb, []
    return (
        *lowered,
        [
            f"{structure} orders ({na}, {nb}) are over-parametrised for these data (collinear regressors: noise-free "
            f"data, or a plant of lower order): fitted with ({lowered[0]}, {lowered[1]})"
        ],
    )


def oe(
    u: np.ndarray,
    y: np.ndarray,
    nb: int,
    nf: int,
    nk: int,
    Ts: float | bool = True,
    *,
    integrators: int = 0,
    iterations: int = 50,
    tol: float = 1e-6,
) -> IdentifiedModel:
    """Output-error model y(t) = B(q)/F(q)·u(t − nk) [· 1/(1 − q⁻¹)ᵏ] + e(t), by Steiglitz–McBride.

    An ARX fit is biased when the noise is added at the output (the usual case for a gyro or an
    estimator); the Steiglitz–McBride iteration refits ARX on data filtered by 1/F̂ of the
    previous step until F̂ settles, which removes that bias for white output noise
    (Steiglitz & McBride 1965; Stoica & Söderström 1981). ``integrators`` known pure
    integrators (an angle from a rate, a position from a velocity) are taken out through
    the input (summing it) with a fitted constant for y's offset, so that the iteration never
    filters through a pole at z = 1 and the output noise stays white; they are put back in the
    returned model. The record may start mid-response (a log that is experiment from its first
    sample): each filtered fit carries the free responses of 1/F̂ as regressors, and the reported
    simulation error has the best-fitting free response added, so the plant's initial state
    neither biases the slow modes nor ranks candidate models (the delay estimate).

    Parameters
    ----------
    u, y : array_like
        Input and output, same length.
    nb, nf, nk : int
        Numerator terms, denominator order and input delay in samples.
    Ts : float, optional
        Sample time given to the returned model.
    integrators : int
        Known integrators between the identified dynamics and y.
    iterations, tol : int, float
        Iteration cap, and the relative change of the model's simulated output at which to stop.

    Returns
    -------
    IdentifiedModel
        With ``fit.one_step_rmse`` the RMS of the simulation error (the OE predictor is the
        simulation).

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> from tuning import identify
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal(4000)
    >>> y = signal.lfilter([0, 0.5], [1, -0.8], u) + 0.5 * rng.standard_normal(4000)
    >>> m = identify.oe(u, y, 1, 1, 1)
    >>> round(float(m.den[0][0][1]), 2)       # the pole 0.8, where ARX(1,1,1) is biased towards 0
    -0.8
    """
    sig = check_signals(u=u, y=y)
    u, y = sig["u"], sig["y"]
    nf, nb, nk = _check_orders(u.size, na=nf, nb=nb, nk=nk)
    if int(integrators) != integrators or integrators < 0:
        raise TuningInputError(f"integrators must be a whole number >= 0, got {integrators!r}")
    k = int(integrators)
    # y = G·u/(1 − q⁻¹)ᵏ: fit G from the k-times summed input, which keeps the output noise white
    # (differencing y instead would colour it and drown the signal). A constant absorbs y's offset.
    u_in = u
    for _ in range(k):
        u_in = np.cumsum(u_in)
    nf, nb, notes = _identifiable_orders(u_in, y, nf, nb, nk, "OE", intercept=k > 0)
    a, b, _, d = _arx_fit(u_in, y, nf, nb, nk, intercept=k > 0)
    previous = _simulate_q(a, b, nk, u_in)
    for _ in range(int(iterations)):
        F = reflect_into_unit_circle(np.concatenate([[1.0], a]))
        try:
            a_new, b_new, _, d_new = _arx_fit(
                signal.lfilter([1.0], F, u_in),
                signal.lfilter([1.0], F, y),
                nf,
                nb,
                nk,
                intercept=k > 0,
                free_response=F,
            )
        except NotIdentifiableError:
            break  # the filtered data degenerated: keep the last well-posed estimate
        # y/F carries the constant c/F(1): the intercept of the filtered fit is d·F(1)/A(1) in y's terms
        a, b, d = a_new, b_new, d_new * float(np.sum(F))
        # Judge convergence on the model's output, not its parameters: over-parametrised orders
        # leave a near pole-zero cancellation that wanders long after the response has settled.
        current = _simulate_q(a, b, nk, u_in)
        with np.errstate(over="ignore", invalid="ignore"):  # an unstable iterate's output diverges: not settled
            change, size = np.linalg.norm(current - previous), np.linalg.norm(current)
        settled = bool(np.isfinite(size) and change <= tol * size)
        previous = current
        if settled:
            break
    denq = np.concatenate([[1.0], a])
    for _ in range(k):
        denq = np.convolve(denq, [1.0, -1.0])
    num, den = _from_q(np.concatenate([np.zeros(nk), b]), denq)
    offset = d / (1.0 + float(np.sum(a))) if k else 0.0
    y_sim = _with_initial_response(lfilter((num, den), u) + offset, denq, y)
    with np.errstate(over="ignore"):  # a diverging fit's error is inf, and ranks last
        rmse = float(np.sqrt(np.mean((y - y_sim) ** 2)))
    suffix = f"+{k} integrator{'s' if k > 1 else ''}" if k else ""
    return _model((num, den), Ts, f"OE({nb},{nf},{nk}){suffix}", nk, u, y, rmse, y_sim=y_sim, notes=notes)


def _with_initial_response(y_sim: np.ndarray, denq: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The simulated output plus the free response (of 1/F) that best explains what it misses.

    A record that starts mid-response has the plant's initial state in it; simulated from rest,
    the model's error would carry that transient and rank models by it (the delay estimate, the
    reported fit) instead of by the noise.
    """
    # an unstable fit's free responses grow without bound: its reflection spans the same slow directions
    if not np.all(np.isfinite(y_sim)) or np.max(np.abs(y_sim)) > 1e100:
        return y_sim  # a diverging simulation: nothing to correct
    basis = _free_responses(reflect_into_unit_circle(np.asarray(denq, float)), y.size, 0)
    return y_sim + basis @ (basis.T @ (y - y_sim))


def _simulate_q(a: np.ndarray, b: np.ndarray, nk: int, u: np.ndarray) -> np.ndarray:
    return signal.lfilter(np.concatenate([np.zeros(nk), b]), np.concatenate([[1.0], a]), u)


def _check_orders(n: int, **orders: int) -> tuple[int, int, int]:
    lows = {"na": 0, "nb": 1, "nk": 0}
    for name, v in orders.items():
        if int(v) != v or v < lows[name]:
            raise TuningInputError(f"{name} must be a whole number >= {lows[name]}, got {v!r}")
    na, nb, nk = (int(orders[k]) for k in ("na", "nb", "nk"))
    start = max(na, nk + nb - 1)
    n_par = na + nb
    if n - start < 10 * n_par:
        raise TuningInputError(
            f"a model with {na} poles, {nb} zeros and delay {nk} needs at least {start + 10 * n_par} samples "
            f"(10 per parameter), got {n}"
        )
    return na, nb, nk


def _arx_fit(
    u: np.ndarray,
    y: np.ndarray,
    na: int,
    nb: int,
    nk: int,
    intercept: bool = False,
    free_response: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Least-squares (a, b, residual, constant) of A(q)y = B(q)u(t − nk) [+ constant].

    The orders come checked (:func:`_identifiable_orders`); this is the inner loop of the
    Steiglitz–McBride iteration, so it solves by :func:`_fast_lstsq` and raises
    NotIdentifiableError only when the filtered data degenerate.

    ``free_response``: the filter F̂ that u and y were passed through from rest. A record that
    starts mid-response (a log that is experiment from its first sample) makes that filtering
    add, to the regression, a transient in the free responses of 1/F̂ — with poles near z = 1 it
    lasts the whole record and biases the slow modes (a zero placed at z = 1.0001). Those nf free
    responses are fitted as regressors of their own, so the fit no longer assumes the plant at rest.
    """
    Phi, target = _regression(u, y, na, nb, nk)
    if intercept:
        Phi = np.column_stack([Phi, np.ones(len(target))])
    if free_response is not None:
        # Fitting the free responses alongside θ is projecting them out of both sides first
        # (Frisch–Waugh–Lovell): the same θ, and the normal equations stay as well conditioned
        # as without them (their columns next to y's lags made the Cholesky test fall back to an SVD).
        basis = _free_responses(free_response, u.size, u.size - len(target))
        Phi = Phi - basis @ (basis.T @ Phi)
        target = target - basis @ (basis.T @ target)
    theta = _fast_lstsq(Phi, target)
    const = float(theta[-1]) if intercept else 0.0
    return theta[:na], theta[na : na + nb], target - Phi @ theta, const


def _free_responses(F: np.ndarray, n: int, start: int) -> np.ndarray:
    """An orthonormal basis of the free responses of 1/F̂ over samples start…n − 1 (impulses just before ``start``)."""
    order = len(F) - 1
    if order == 0:
        return np.zeros((n - start, 0))
    impulses = np.zeros((n - start + order, order))
    impulses[order - 1 - np.arange(order), np.arange(order)] = 1.0
    responses = signal.lfilter([1.0], F, impulses, axis=0)[order:]
    if not np.all(np.isfinite(responses)):
        return np.zeros((n - start, 0))
    # Poles near z = 1 make these responses nearly parallel: an orthonormal basis of the directions
    # they really span keeps the regression well posed (only their sum matters, not each weight).
    # From the small Gram matrix's eigenvectors: an SVD of the tall matrix cost more than the fit.
    scale = np.linalg.norm(responses, axis=0)
    scale[scale == 0] = 1.0
    unit = responses / scale
    values, vectors = np.linalg.eigh(unit.T @ unit)
    keep = values > 1e-10 * values.max()
    return unit @ (vectors[:, keep] / np.sqrt(values[keep]))


def _fast_lstsq(Phi: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least squares by the normal equations of the column-scaled regressors (Cholesky).

    Ten times cheaper than an SVD on 15 000 rows, and as accurate while the scaled Cholesky
    pivots stay within 1e-5 of each other (condition ≲ 1e10 of the normal matrix); past that,
    an SVD solve; a zero column or a singular matrix raises NotIdentifiableError.
    """
    norms = np.linalg.norm(Phi, axis=0)
    if not np.all(norms > 0):
        raise NotIdentifiableError("a regressor is identically zero", ())
    X = Phi / norms
    try:
        factor = linalg.cho_factor(X.T @ X, check_finite=False)
        pivots = np.abs(np.diag(factor[0]))
        if pivots.min() >= 1e-5 * pivots.max():
            return linalg.cho_solve(factor, X.T @ target, check_finite=False) / norms
    except linalg.LinAlgError:
        pass
    theta, _, rank, _ = np.linalg.lstsq(X, target, rcond=None)
    if rank < X.shape[1]:
        raise NotIdentifiableError("the regressors are linearly dependent", ())
    return theta / norms


def _from_q(numq: np.ndarray, denq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in descending powers of z from coefficients in ascending powers of q⁻¹."""
    n = max(len(numq), len(denq))
    return np.pad(numq, (0, n - len(numq))), np.pad(denq, (0, n - len(denq)))


def _model(
    poly,
    Ts,
    structure: str,
    nk: int,
    u: np.ndarray,
    y: np.ndarray,
    rmse: float,
    y_sim: np.ndarray | None = None,
    notes: Sequence[str] = (),
) -> IdentifiedModel:
    num, den = poly
    model = IdentifiedModel(num, den, Ts)
    model.structure, model.nk, model.warnings = structure, nk, tuple(notes)
    if y_sim is None:
        y_sim = lfilter((num, den), u)
    spread = np.linalg.norm(y - y.mean())
    nrmse = float(np.linalg.norm(y - y_sim) / spread) if spread > 0 else float("inf")
    model.fit = ARXFit(nrmse=nrmse, fit_percent=100.0 * (1.0 - nrmse), one_step_rmse=rmse)
    return model


def _busiest_stretch(u: np.ndarray, length: int) -> int:
    """Start of the ``length``-sample stretch (on a half-length grid) where Σ(Δu)² is largest; 0 if all fits."""
    if u.size <= length:
        return 0
    energy = np.concatenate([[0.0], np.cumsum(np.diff(u) ** 2)])
    starts = np.arange(0, u.size - length + 1, max(1, length // 2))
    return int(starts[np.argmax(energy[starts + length - 1] - energy[starts])])


def estimate_delay(
    u: np.ndarray,
    y: np.ndarray,
    na: int,
    nb: int,
    max_delay: int = 30,
    *,
    output_error: bool = False,
    max_samples: int = 5000,
    min_delay: int = 0,
) -> int:
    """Input delay nk in samples that minimises the one-step error of ARX(na, nb, nk).

    ``min_delay`` 1 is for closed-loop data of a strictly proper plant: there the controller's
    feedthrough (u_k reacting to y_k) makes nk = 0 fit best — the controller's inverse, not the
    plant.

    With ``output_error=True`` the ARX choice is refined among its neighbours (±2 samples) by the
    simulation error of short OE(nb, na, nk) fits: under output noise ARX's bias can prefer a
    delay one sample too long (seen on plant (6.5) with white measurement noise). Only the first
    ``max_samples`` samples are used.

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
    # a delay shows in a long stretch that moves fast: max_samples (20 s at 250 Hz) decide it at a
    # fraction of the cost of 30-odd fits on the whole record. The stretch is the one where u
    # changes most (a PRBS: any; a chirp: its fast end — its first 20 s hold only slow sines,
    # on which a closed loop's fed-back noise, not the delay, decides the fit)
    start = _busiest_stretch(sig["u"], int(max_samples))
    u, y = sig["u"][start : start + max_samples], sig["y"][start : start + max_samples]
    first = int(min_delay)
    losses = np.array([_one_step_loss(u, y, na, nb, nk) for nk in range(first, int(max_delay) + 1)])
    # Delays nk-1 and nk fit alike when B's leading coefficient can vanish (noise-free data): take
    # the longest delay whose loss is indistinguishable from the least.
    tied = np.flatnonzero(losses <= losses.min() * (1.0 + 1e-8) + 1e-14)
    nk = first + int(tied.max())
    if not output_error:
        return nk
    candidates = range(max(0, nk - 2), min(int(max_delay), nk + 2) + 1)
    errors = []
    for k in candidates:
        try:
            with np.errstate(all="ignore"):  # a delay that is far off can make the short fit diverge
                err = oe(u, y, nb, na, k, iterations=8).fit.one_step_rmse
        except NotIdentifiableError:
            err = np.inf
        errors.append(err if np.isfinite(err) else np.inf)
    return int(list(candidates)[int(np.argmin(errors))])


def _regression(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> tuple[np.ndarray, np.ndarray]:
    start = max(na, nk + nb - 1)
    cols = [-y[start - i : u.size - i] for i in range(1, na + 1)]
    cols += [u[start - nk - j : u.size - nk - j] for j in range(nb)]
    return np.column_stack(cols), y[start:]


def _one_step_loss(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> float:
    # Rank deficiency is no obstacle here: an over-parametrised exact fit still has the least loss.
    Phi, target = _regression(u, y, na, nb, nk)
    try:
        theta = _fast_lstsq(Phi, target)
    except NotIdentifiableError:
        theta, *_ = np.linalg.lstsq(Phi, target, rcond=None)
    return float(np.sqrt(np.mean((target - Phi @ theta) ** 2)))


@dataclass(frozen=True, eq=False)
class SubspaceModel:
    """A state-space model in innovation form, identified by :func:`pbsid`.

        x(k+1) = A x(k) + B u(k − d) + K e(k),   y(k) = C x(k) + D u(k − d) + e(k)

    Attributes
    ----------
    A, B, C, D, K : ndarray
        The model matrices (n×n, n×m, p×n, p×m, n×p); the input delay d is kept apart.
    delay : int
        Known input delay d in samples.
    Ts : float or bool
        Sample time.
    singular_values : ndarray
        Singular values of the predictor's Γ·K·Z̄ product: the order is where they drop.
    warnings : tuple of str
        What the identification had to work around (collinear output lags, truncated).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray
    delay: int
    Ts: float | bool
    singular_values: np.ndarray
    warnings: tuple[str, ...] = ()

    @property
    def order(self) -> int:
        """State dimension n (without the delay)."""
        return self.A.shape[0]

    def tf(self, output: int = 0, input: int = 0) -> control.TransferFunction:
        """The deterministic transfer function from input ``input`` to output ``output``, delay included."""
        sys = control.ss(self.A, self.B[:, [input]], self.C[[output], :], self.D[[output], [input]], self.Ts)
        tf = control.ss2tf(sys)
        num, den = np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)
        return control.TransferFunction(num, np.concatenate([den, np.zeros(self.delay)]), self.Ts)

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Noise-free output (N×p) for input ``u`` (N×m or N), from a zero state."""
        u2 = _as_columns(np.asarray(u, float), "u")
        ud = np.vstack([np.zeros((self.delay, u2.shape[1])), u2])[: u2.shape[0]]
        _, y, _ = signal.dlsim((self.A, self.B, self.C, self.D, 1.0), ud)
        return y


def pbsid(
    u: np.ndarray,
    y: np.ndarray,
    order: int | None,
    past: int,
    future: int | None = None,
    delay: int = 0,
    *,
    Ts: float | bool = True,
    feedthrough: bool = False,
) -> SubspaceModel:
    """Predictor-based subspace identification (PBSID), valid on closed-loop data.

    Thesis section 4.1.1 (after Chiuso 2007 and van Wingerden): the one-step predictor
    x(k+1) = Ā x(k) + B̃ z(k), z = [u; y], has Ā = A − KC stable, so over a long enough past
    window x(k) ≈ 𝒦ᵖ·Z_p(k). The steps:

    1. VARX: least squares y(k) ≈ C𝒦ᵖ·Z_p(k) [+ D u(k)] over the past window ``past``.
    2. The product Γᶠ𝒦ᵖ, built from C𝒦ᵖ by shifting its blocks (the "LambdaKappa" matrix, its
       upper block-triangular structure using Āᵖ ≈ 0), times Z̄.
    3. SVD of Γᶠ𝒦ᵖZ̄ = UΣVᵀ; the state sequence X̂ = Σₙ^½Vₙᵀ.
    4. Least squares for C, D, then the innovations E, then A, B, K.

    Because the regressors are past inputs *and outputs* and the innovation is white, nothing
    assumes u uncorrelated with the noise: closed-loop data are fine. The approximation Āᵖ ≈ 0
    needs ``past`` long against the predictor's slowest mode: with measurement noise only the
    Kalman gain is small and Ā ≈ A, so a slow plant needs a long window.

    An input whose own past window is rank-deficient (constant, or narrower than the window)
    is refused. Collinear *output* lags — noise-free data, or one output integrating another —
    are solved by truncated SVD and reported in ``warnings``.

    Parameters
    ----------
    u, y : array_like
        Inputs (N or N×m) and outputs (N or N×p).
    order : int or None
        State dimension n; None picks it at the largest drop of the singular values
        (:func:`choose_order`).
    past, future : int
        Window lengths p and f (f = p by default); f·p_y must exceed n.
    delay : int
        Known input delay in samples, taken out before identification and kept in the model.
    Ts : float, optional
        Sample time of the returned model.
    feedthrough : bool
        Estimate D. Off by default: in closed loop a controller with direct feedthrough makes
        u(k) depend on the noise e(k), which biases D; a plant with delay has D = 0 anyway.

    Returns
    -------
    SubspaceModel

    Examples
    --------
    A first-order plant under proportional feedback, identified from the loop's own data:

    >>> import numpy as np
    >>> from scipy import signal
    >>> from tuning import identify
    >>> rng = np.random.default_rng(0)
    >>> r, e = rng.standard_normal(6000), 0.1 * rng.standard_normal(6000)
    >>> u, y, x = np.zeros(6000), np.zeros(6000), 0.0
    >>> for k in range(6000):
    ...     y[k] = x + e[k]
    ...     u[k] = r[k] - 0.5 * y[k]          # feedback on the noisy measurement
    ...     x = 0.9 * x + 0.5 * u[k]
    >>> m = identify.pbsid(u, y, 1, past=20)
    >>> round(float(np.linalg.eigvals(m.A)[0]), 2)
    0.9

    The same record identified again with the same settings returns the model already made
    (a bandwidth search identifies one dataset for each reference model it tries).
    """
    key = record_key(u, y, order=order, past=past, future=future, delay=delay, Ts=Ts, feedthrough=feedthrough)
    return _PBSID_MODELS.get_or_make(key, lambda: _pbsid(u, y, order, past, future, delay, Ts, feedthrough))


_PBSID_MODELS = Memo(8)


def _pbsid(u, y, order, past, future, delay, Ts, feedthrough) -> SubspaceModel:
    u2 = _as_columns(np.asarray(u, float), "u")
    y2 = _as_columns(np.asarray(y, float), "y")
    _check_same_rows(u2, y2)
    N, m = u2.shape
    p_y = y2.shape[1]
    p = _whole(past, "past", 1)
    f = p if future is None else _whole(future, "future", 1)
    d = _whole(delay, "delay", 0)
    if order is not None:
        order = _whole(order, "order", 1)
        if order > f * p_y:
            raise TuningInputError(f"order {order} exceeds future·outputs = {f}·{p_y}: lengthen the future window")
    ud = np.vstack([np.zeros((d, m)), u2])[:N]
    z = np.hstack([ud, y2])
    nz = m + p_y
    cols = N - p
    n_par = p * nz + (m if feedthrough else 0)
    if cols < 5 * n_par or cols < f + 2:
        raise TuningInputError(
            f"too little data for the windows: a past window of {p} samples needs at least {5 * n_par + p} "
            f"samples here (5 per VARX parameter), got {N}; shorten past or record longer"
        )
    # Z_p(k) = [z(k−p); …; z(k−1)], columns k = p … N−1
    Zp = np.vstack([z[j : j + cols].T for j in range(p)])
    regress = np.vstack([Zp, ud[p:].T]) if feedthrough else Zp
    names = [f"{'u' if i < m else 'y'}{i if i < m else i - m}[k-{p - j}]" for j in range(p) for i in range(nz)]
    if feedthrough:
        names += [f"u{i}[k]" for i in range(m)]
    inputs = [j * nz + i for j in range(p) for i in range(m)] + ([p * nz + i for i in range(m)] if feedthrough else [])
    Y = y2[p:].T
    theta, notes = truncated_lstsq(regress.T, Y.T, names, inputs, "PBSID past-window regression")
    theta = theta.T  # p_y × n_par
    CK = theta[:, : p * nz]
    # Γᶠ𝒦ᵖ: row block i is C𝒦ᵖ shifted right by i blocks (Āᵖ ≈ 0 zeroes the rest)
    LK = np.zeros((f * p_y, p * nz))
    for i in range(f):
        if i < p:
            LK[i * p_y : (i + 1) * p_y, i * nz :] = CK[:, : (p - i) * nz]
    _, s, vt = np.linalg.svd(LK @ Zp, full_matrices=False)
    n = choose_order(s) if order is None else order
    X = np.sqrt(s[:n])[:, None] * vt[:n]  # n × cols, states x(k) for k = p … N−1
    Uk = ud[p:].T
    if feedthrough:
        CD = np.linalg.lstsq(np.vstack([X, Uk]).T, Y.T, rcond=None)[0].T
        C, Dm = CD[:, :n], CD[:, n:]
    else:
        C = np.linalg.lstsq(X.T, Y.T, rcond=None)[0].T
        Dm = np.zeros((p_y, m))
    E = Y - C @ X - Dm @ Uk
    ABK = np.linalg.lstsq(np.vstack([X[:, :-1], Uk[:, :-1], E[:, :-1]]).T, X[:, 1:].T, rcond=None)[0].T
    A, B, K = ABK[:, :n], ABK[:, n : n + m], ABK[:, n + m :]
    return SubspaceModel(A=A, B=B, C=C, D=Dm, K=K, delay=d, Ts=Ts, singular_values=s, warnings=tuple(notes))


def choose_order(singular_values: np.ndarray, max_order: int = 20) -> int:
    """The order n at the largest drop log(σₙ/σₙ₊₁) among the first ``max_order`` singular values.

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import identify
    >>> identify.choose_order(np.array([10.0, 8.0, 5.0, 0.01, 0.008, 0.007]))
    3
    """
    s = np.asarray(singular_values, float)
    s = s[: max_order + 1]
    s = np.maximum(s, np.finfo(float).tiny)
    if s.size < 2:
        return 1
    return int(np.argmax(np.log(s[:-1] / s[1:])) + 1)


def _as_columns(x: np.ndarray, name: str) -> np.ndarray:
    x = x.reshape(-1, 1) if x.ndim == 1 else x
    if x.ndim != 2:
        raise TuningInputError(f"{name} must be 1-D or N×channels, got shape {x.shape}")
    if x.shape[0] < x.shape[1]:
        raise TuningInputError(f"{name} has shape {x.shape}: pass samples along the first axis (N×channels)")
    bad = ~np.isfinite(x)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise TuningInputError(
            f"signal '{name}' has {int(bad.sum())} NaN/inf values (first at sample {row}): choose a window "
            "without gaps or fill them before identification"
        )
    return x


def _check_same_rows(u: np.ndarray, y: np.ndarray) -> None:
    if u.shape[0] != y.shape[0]:
        raise TuningInputError(f"signals differ in length ('u' has {u.shape[0]}, 'y' has {y.shape[0]} samples)")


def _whole(v: int, name: str, low: int) -> int:
    if int(v) != v or v < low:
        raise TuningInputError(f"{name} must be a whole number >= {low}, got {v!r}")
    return int(v)
