"""Private helpers: polynomial transfer functions, causal filtering and input checks."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import control
import numpy as np
from scipy import linalg, signal

from .exceptions import NotIdentifiableError, TuningInputError

# A transfer function as (num, den): coefficient arrays in descending powers of z.
Poly = tuple[np.ndarray, np.ndarray]


def as_poly(sys: control.TransferFunction | float, name: str = "system") -> Poly:
    """Return the (num, den) pair of a SISO transfer function or a constant gain."""
    if np.isscalar(sys):
        return np.array([float(sys)]), np.array([1.0])
    if not isinstance(sys, control.TransferFunction):
        raise TuningInputError(f"{name}: expected a control.TransferFunction, got {type(sys).__name__}")
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise TuningInputError(f"{name}: expected a SISO transfer function, got {sys.noutputs}x{sys.ninputs}")
    num = np.trim_zeros(np.atleast_1d(np.asarray(sys.num[0][0], dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(sys.den[0][0], dtype=float)), "f")
    if num.size == 0:
        num = np.array([0.0])
    return num, den


def to_tf(poly: Poly, dt: float | bool) -> control.TransferFunction:
    """Build a control.TransferFunction from a (num, den) pair."""
    num, den = poly
    return control.TransferFunction(np.asarray(num, float), np.asarray(den, float), dt)


def dt_of(sys: control.TransferFunction, name: str) -> float | None:
    """Sample time of a discrete system (None when it is unspecified); errors for continuous time."""
    dt = sys.dt
    if dt is None or dt is True:
        return None
    if dt == 0:
        raise TuningInputError(f"{name} is a continuous-time system: discretise it first (e.g. reference.second_order)")
    return float(dt)


def relative_degree(poly: Poly) -> int:
    num, den = poly
    return (len(den) - 1) - (len(num) - 1)


def check_causal_stable(sys: control.TransferFunction, name: str) -> Poly:
    """Return (num, den) of ``sys``, raising when it is non-causal or unstable."""
    poly = as_poly(sys, name)
    dt_of(sys, name)
    if relative_degree(poly) < 0:
        raise TuningInputError(
            f"{name} is not causal: numerator degree {len(poly[0]) - 1} exceeds denominator degree "
            f"{len(poly[1]) - 1}; add delay or poles so that it is proper"
        )
    poles = np.roots(poly[1])
    if poles.size and np.max(np.abs(poles)) >= 1.0:
        worst = poles[np.argmax(np.abs(poles))]
        raise TuningInputError(
            f"{name} is unstable: it has a pole at z = {worst:.6g} (|z| = {abs(worst):.6g} >= 1); "
            "a reference model or weighting filter must be stable"
        )
    return poly


def poly_mul(a: Poly, b: Poly) -> Poly:
    return np.polymul(a[0], b[0]), np.polymul(a[1], b[1])


def poly_sub_one(poly: Poly) -> Poly:
    """1 - H as a (num, den) pair, with no cancellation attempted."""
    num, den = poly
    return np.polysub(den, num), den


def poly_is(a: Poly, b: Poly) -> bool:
    """True when two (num, den) pairs are the same rational function coefficient for coefficient."""
    return _same(a[0], b[0]) and _same(a[1], b[1])


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    return x.shape == y.shape and bool(np.allclose(x, y, rtol=1e-12, atol=1e-15))


def lfilter(poly: Poly, x: np.ndarray) -> np.ndarray:
    """Filter ``x`` causally, from zero initial state, through H(z) = num(z)/den(z)."""
    num, den = poly
    n = len(den) - 1
    b = np.concatenate([np.zeros(n - (len(num) - 1)), num])
    return signal.lfilter(b / den[0], den / den[0], x)


def freqresp(poly: Poly, omega: np.ndarray, Ts: float) -> np.ndarray:
    """Frequency response H(e^{jωTs}) on the grid ``omega`` [rad/s]."""
    z = np.exp(1j * np.asarray(omega) * Ts)
    return np.polyval(poly[0], z) / np.polyval(poly[1], z)


def settling_samples(polys: Sequence[Poly], tol: float = 1e-4, cap: int | None = None) -> int:
    """Samples until the slowest stable pole of ``polys`` has decayed below ``tol`` (integrators ignored)."""
    radius = 0.0
    for _, den in polys:
        p = np.abs(np.roots(den))
        p = p[p < 1.0 - 1e-9]
        if p.size:
            radius = max(radius, float(p.max()))
    n = 0 if radius <= 0.0 else int(np.ceil(np.log(tol) / np.log(radius)))
    return n if cap is None else min(n, cap)


def check_signals(**signals: object) -> dict[str, np.ndarray]:
    """Convert named 1-D signals to float64 arrays, checking equal length and finiteness."""
    out: dict[str, np.ndarray] = {}
    for name, x in signals.items():
        a = np.asarray(x, dtype=float)
        if a.ndim != 1:
            a = np.squeeze(a)
            if a.ndim != 1:
                raise TuningInputError(f"signal '{name}' must be 1-D, got shape {np.shape(x)}")
        bad = ~np.isfinite(a)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise TuningInputError(
                f"signal '{name}' has {int(bad.sum())} NaN/inf samples (first at index {first}): "
                "choose a window without gaps or fill them before tuning"
            )
        out[name] = a
    lengths = {name: a.size for name, a in out.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"'{k}' has {v}" for k, v in lengths.items())
        raise TuningInputError(f"signals differ in length ({desc} samples): resample them onto one grid")
    return out


def require_identifiable(Phi: np.ndarray, names: Sequence[str], what: str) -> None:
    """Raise NotIdentifiableError naming the parameters whose columns of ``Phi`` are (nearly) dependent."""
    bad = unidentifiable(Phi, list(names))
    if bad:
        raise NotIdentifiableError(
            f"the excitation leaves the {what} rank-deficient: {', '.join(bad)} cannot be identified "
            "(their regressors are zero or linearly dependent); excite a wider band (e.g. a PRBS) or drop "
            "those terms",
            tuple(bad),
        )


def truncated_lstsq(
    Phi: np.ndarray,
    target: np.ndarray,
    names: Sequence[str],
    inputs: Sequence[int],
    what: str,
    rcond: float = 1e-8,
) -> tuple[np.ndarray, list[str]]:
    """Least squares that refuses a rank-deficient *input* and truncates collinear *outputs*.

    The columns ``inputs`` of ``Phi`` are the excitation's own lags: when they are dependent
    (a constant or too narrow an input) nothing can be identified and NotIdentifiableError
    names them. Collinear output lags — noise-free data, or an output that integrates another
    (an estimator's angle from the gyro) — only mean the regression has more freedom than the
    data: the minimum-norm solution with singular values below ``rcond`` (relative, on the
    column-normalised matrix) dropped is returned, with a warning saying so.
    """
    names = list(names)
    idx = list(inputs)
    require_identifiable(Phi[:, idx], [names[i] for i in idx], f"{what} (the input's own lags)")
    bad = unidentifiable(Phi, names, rcond)
    norms = np.linalg.norm(Phi, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    theta, *_ = np.linalg.lstsq(Phi / norms, target, rcond=rcond if bad else None)
    theta = (theta.T / norms).T
    if not bad:
        return theta, []
    shown = ", ".join(bad[:4]) + (f" and {len(bad) - 4} more" if len(bad) > 4 else "")
    return theta, [
        f"the {what} has collinear regressors ({shown}) although the input alone is rich: noise-free data, or "
        f"an output that integrates another; solved with singular values below {rcond:g} of the largest truncated"
    ]


def unidentifiable(Phi: np.ndarray, names: list[str], rcond: float = 1e-8) -> list[str]:
    """Names of the columns of ``Phi`` that are zero or carry weight in its (near) null space."""
    norms = np.linalg.norm(Phi, axis=0)
    dead = [names[i] for i in np.flatnonzero(norms == 0)]
    if dead:
        return dead
    # the SVD of R (Phi = QR) has Phi's singular values and right vectors, without the tall U
    r = np.linalg.qr(Phi / norms, mode="r") if Phi.shape[0] > Phi.shape[1] else Phi / norms
    _, s, vt = np.linalg.svd(r, full_matrices=False)
    small = s < rcond * s[0]
    if not small.any():
        return []
    weight = np.sqrt((vt[small] ** 2).sum(axis=0))
    return [names[i] for i in np.flatnonzero(weight > 0.1)]


def welch_segment(n: int, nperseg: int = 512) -> int:
    """Welch segment length for a record of n samples: ``nperseg``, or an eighth of the record."""
    return int(min(nperseg, max(16, n // 8)))


def excited_band(x: np.ndarray, Ts: float, power_floor: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """(ω [rad/s], mask) of the Welch bins where x's spectrum is at least ``power_floor`` of its peak (ω > 0)."""
    f, Pxx = signal.welch(x - x.mean(), fs=1.0 / Ts, nperseg=nperseg)
    return 2.0 * np.pi * f, (Pxx >= power_floor * Pxx.max()) & (f > 0)


def spectral_gain(x: np.ndarray, out: np.ndarray, inp: np.ndarray, Ts: float, nperseg: int) -> np.ndarray:
    """|Φ_x,out / Φ_x,inp| per Welch bin: the gain inp → out seen through the exogenous x."""
    xc = x - x.mean()
    _, Pxo = signal.csd(xc, out, fs=1.0 / Ts, nperseg=nperseg)
    _, Pxi = signal.csd(xc, inp - inp.mean(), fs=1.0 / Ts, nperseg=nperseg)
    return np.abs(Pxo / Pxi)


def integrate(x: np.ndarray, Ts: float) -> np.ndarray:
    """Ts/(z − 1)·x from a zero state: y[k] = Ts·Σ_{j<k} x[j] (the ZOH integrator of an angle from its rate)."""
    return Ts * np.concatenate([[0.0], np.cumsum(x)[:-1]])


def _integrator_evidence(y_inner: np.ndarray, y_outer: np.ndarray, Ts: float) -> tuple[float, float]:
    """(slope, fit) of y_o against Ts·Σy_i: slope ≈ 1 with a high fit means y_o = Ts/(z − 1)·y_i.

    Levels, not differences (differencing drowns the signal in the angle's noise), with an offset
    and a drift for an estimator's bias.
    """
    integral = integrate(y_inner, Ts)
    X = np.column_stack([np.ones_like(integral), np.arange(integral.size, dtype=float), integral])
    coef, *_ = np.linalg.lstsq(X, y_outer, rcond=None)
    resid = y_outer - X @ coef
    centred = y_outer - y_outer.mean()
    fit = 1.0 - float(resid @ resid) / max(float(centred @ centred), 1e-300)
    return float(coef[2]), fit


def integrates(y_inner: np.ndarray, y_outer: np.ndarray, Ts: float) -> tuple[bool, str]:
    """Whether the data confirm y_o = Ts/(z − 1)·y_i (fit ≥ 0.8, slope within 10 % of 1), and the figures."""
    slope, fit = _integrator_evidence(y_inner, y_outer, Ts)
    return fit >= 0.8 and abs(slope - 1.0) <= 0.1, f"y_o ≈ {slope:.3g}·Σ Ts·y_i, fit {fit:.2f}"


def reflect_into_unit_circle(coeffs: np.ndarray, radius: float = 1.0 - 1e-5) -> np.ndarray:
    """The polynomial with its roots on or outside the unit circle reflected inside (r → 1/r̄).

    Reflection keeps the magnitude response up to a constant; roots still beyond ``radius``
    (on the circle, or reflected onto it) are pulled in to ``radius`` so that the polynomial is
    strictly stable as a denominator and minimum phase as a numerator. The leading coefficient
    is kept; a polynomial with every root inside ``radius`` comes back unchanged.
    """
    coeffs = np.asarray(coeffs, float)
    roots = np.roots(coeffs)
    if not roots.size or np.all(np.abs(roots) <= radius):
        return coeffs
    roots = np.where(np.abs(roots) >= 1.0, 1.0 / np.conj(roots), roots)
    roots = np.where(np.abs(roots) > radius, radius * roots / np.abs(roots), roots)
    return np.real(coeffs[0] * np.poly(roots))


# A discrete SISO system in state space: (A, B, C, D), x(k+1) = A x + B u, y = C x + D u.
StateSpace = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
Filter = Callable[[np.ndarray], np.ndarray]


def as_state_space(
    sys: control.TransferFunction | control.StateSpace | Poly | StateSpace, name: str = "model"
) -> StateSpace:
    """(A, B, C, D) of a SISO transfer function, state-space system, (num, den) pair or (A, B, C, D)."""
    if isinstance(sys, tuple) and len(sys) == 4:
        return sys  # already (A, B, C, D)
    if isinstance(sys, control.StateSpace):
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise TuningInputError(f"{name}: expected a SISO system, got {sys.noutputs}x{sys.ninputs}")
        return tuple(np.asarray(m, float) for m in (sys.A, sys.B, sys.C, sys.D))  # type: ignore[return-value]
    num, den = sys if isinstance(sys, tuple) else as_poly(sys, name)
    num, den = np.trim_zeros(np.asarray(num, float), "f"), np.trim_zeros(np.asarray(den, float), "f")
    if len(num) > len(den):
        raise TuningInputError(f"{name} is not causal: its numerator degree exceeds its denominator's")
    return signal.tf2ss(num if num.size else [0.0], den)


def state_space_freqresp(sys: StateSpace, omega: np.ndarray, Ts: float) -> np.ndarray:
    """C(zI − A)⁻¹B + D on z = e^{jωTs}, without forming a transfer function."""
    A, B, C, D = sys
    z = np.exp(1j * np.asarray(omega, float) * Ts)
    if not A.size:
        return np.full(z.shape, complex(D.item() if D.size else 0.0))
    eye = np.eye(A.shape[0])
    x = np.linalg.solve(z[:, None, None] * eye - A, np.broadcast_to(B.astype(complex), (z.size, *B.shape)))
    return (C @ x)[:, 0, 0] + (D.item() if D.size else 0.0)


def feedback_filters(K: Poly, G: StateSpace) -> tuple[np.ndarray, Filter, Filter]:
    """(closed-loop poles, x ↦ KG/(1 + KG)·x, x ↦ K/(1 + KG)·x) for unity feedback around K·G.

    The polynomial 1 + KG has every slow pole of K and G (integrators, an estimator's slow
    modes) clustered near z = 1, where its roots are only accurate to about ε^(1/m) for a
    cluster of m: a stable loop can show a pole at |z| = 1.002 and a filter through it
    diverges. So the closed loop is the state-space interconnection of K and G (no polynomial
    product is formed), its poles the eigenvalues, and each filter second-order sections built
    from those poles, the transmission zeros and the relative degree as a delay. ``K`` and ``G``
    are proper (a feedthrough in both closes an algebraic loop, solved exactly).
    """
    (A, B, Ck, Dk, d), (Ag, _, Cg, Dg) = _feedback_interconnection(K, G)
    poles = np.linalg.eigvals(A)
    # the zeros, factor by factor: KG/(1 + KG) keeps K's and G's; K/(1 + KG) K's and G's poles
    zeros_k = np.roots(np.trim_zeros(np.asarray(K[0], float), "f"))
    zeros_g = transmission_zeros(G)
    to_y = (A, B, np.hstack([Dg @ Ck / d, Cg / d]), Dg @ Dk / d)
    to_u = (A, B, np.hstack([Ck / d, -Dk @ Cg / d]), Dk / d)
    loop = _sections(to_y, poles, np.concatenate([zeros_k, zeros_g]))
    sensitivity = _sections(to_u, poles, np.concatenate([zeros_k, np.linalg.eigvals(Ag)]))
    return poles, loop, sensitivity


def crossover(K: Poly, G: StateSpace, omega: np.ndarray, Ts: float) -> tuple[float, complex]:
    """(ω_c, K·G at ω_c): the highest grid frequency where |K·G| ≥ 1, or (0, nan) when it never reaches 1."""
    loop = freqresp(K, omega, Ts) * state_space_freqresp(G, omega, Ts)
    above = np.flatnonzero(np.abs(loop) >= 1.0)
    if not above.size:
        return 0.0, complex("nan")
    return float(omega[above[-1]]), complex(loop[above[-1]])


def feedback_poles(K: Poly, G: StateSpace) -> np.ndarray:
    """The closed-loop poles of unity feedback around K·G: the interconnection's eigenvalues."""
    (A, *_), _ = _feedback_interconnection(K, G)
    return np.linalg.eigvals(A)


def _feedback_interconnection(K: Poly, G: StateSpace):
    """((A, B, C_k, D_k, d), G) of the loop r → e = r − y → K → u → G → y, states (x_k, x_g)."""
    Ak, Bk, Ck, Dk = as_state_space(K, "K")
    Ag, Bg, Cg, Dg = G
    # r enters K as e = r − y, K's output u drives G; with feedthrough in both the loop is algebraic:
    # u·(1 + D_k·D_g) = C_k·x_k − D_k·C_g·x_g + D_k·r
    d = 1.0 + float(Dk.item() * Dg.item()) if Dk.size and Dg.size else 1.0
    A = np.block([[Ak - Bk @ Dg @ Ck / d, -Bk @ Cg / d], [Bg @ Ck / d, Ag - Bg @ Dk @ Cg / d]])
    B = np.vstack([Bk / d, Bg @ Dk / d])
    return (A, B, Ck, Dk, d), (Ag, Bg, Cg, Dg)


def transmission_zeros(sys: StateSpace) -> np.ndarray:
    """The finite zeros of a SISO (A, B, C, D): the finite generalised eigenvalues of its system pencil."""
    A, B, C, D = sys
    n = A.shape[0]
    pencil = np.block([[A, B], [C, D]])
    metric = np.zeros_like(pencil)
    metric[:n, :n] = np.eye(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeros = linalg.eigvals(pencil, metric)
    return zeros[np.isfinite(zeros)]


def _sections(sys: StateSpace, poles: np.ndarray, zeros: np.ndarray) -> Filter:
    """A causal filter for ``sys`` as second-order sections of its poles and zeros, its gain from ``sys``."""
    A, B, C, D = sys
    n = A.shape[0]
    # scipy's zpk pads missing zeros at the origin (no delay): the relative degree is a shift
    lag = poles.size - zeros.size
    z0 = 1.0 + 2.0 * max(1.0, float(np.max(np.abs(np.concatenate([poles, zeros])), initial=0.0)))
    value = (C @ np.linalg.solve(z0 * np.eye(n) - A, B) + D).item()
    gain = float(np.real(value * np.prod(z0 - poles) / np.prod(z0 - zeros)))
    sos = signal.zpk2sos(zeros, poles, gain)
    return lambda x: signal.sosfilt(sos, np.concatenate([np.zeros(lag), x])[: x.size])


def family_closed_loop(G: StateSpace, paths: tuple[Poly, Poly]) -> StateSpace:
    """r → y of u = C_r·r − C_y·y around the proper G, as one minimal interconnection.

    C_r and C_y share their denominator, so the controller is realised once with two inputs
    (a series connection of C_r after G/(1 + C_y·G) would carry C_r's integrator as a mode
    that cancels only on paper).
    """
    (Nr, Dc), (Ny, _) = paths
    deg = len(Dc) - 1
    Nr = np.concatenate([np.zeros(deg + 1 - len(Nr)), Nr])
    Ny = np.concatenate([np.zeros(deg + 1 - len(Ny)), Ny])
    # the dual of the SIMO realisation of [C_r; −C_y] is a MISO realisation with one state set
    Ad, Bd, Cd, Dd = signal.tf2ss(np.vstack([Nr, -Ny]), Dc)
    Ac, Bc, Cc, Dc2 = Ad.T, Cd.T, Bd.T, Dd.T  # inputs (r, y)
    Ag, Bg, Cg, Dg = G
    Br, By = Bc[:, [0]], Bc[:, [1]]
    Dr, Dy = Dc2[:, [0]], Dc2[:, [1]]
    # u = C_c·x_c + D_r·r + D_y·y with y = C_g·x_g + D_g·u: solved for u (D_y carries the minus sign)
    d = 1.0 - float(Dy.item() * Dg.item())
    Cu, Du = np.hstack([Cc, Dy @ Cg]) / d, Dr / d  # u = Cu·x + Du·r
    Cy, Dyr = np.hstack([np.zeros((1, Ac.shape[0])), Cg]) + Dg @ Cu, Dg @ Du  # y = Cy·x + Dyr·r
    A = np.vstack(
        [
            np.hstack([Ac, np.zeros((Ac.shape[0], Ag.shape[0]))]) + By @ Cy,
            np.hstack([np.zeros((Ag.shape[0], Ac.shape[0])), Ag]) + Bg @ Cu,
        ]
    )
    B = np.vstack([Br + By @ Dyr, Bg @ Du])
    return A, B, Cy, Dyr
