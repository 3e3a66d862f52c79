"""Linearly parametrised controller families C(z, θ): SISO, and the two-input rate laws of PX4 and ArduPilot."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

from ._lti import Poly, as_poly, dt_of, poly_is, to_tf
from .exceptions import TuningInputError

__all__ = [
    "ControllerFamily",
    "ac_pid",
    "d_term_filter",
    "first_order_lowpass",
    "linear",
    "pid",
    "proportional",
    "px4_rate",
]


@dataclass(frozen=True, eq=False)
class ControllerFamily:
    """A controller linear in its parameters, u = Σ θᵢ (aᵢ(z)·r − bᵢ(z)·y).

    Every family ddtune tunes has this form. A SISO family acting on the error e = r − y has
    aᵢ = bᵢ = βᵢ; PX4's rate law has different r and y paths (feed-forward on r only, D on y
    only), which makes it a two-input (MISO) controller.

    Attributes
    ----------
    names : tuple of str
        Parameter names in the order of θ (``"kp", "ki", "kd", "kff"`` or ``"theta0"``...).
    r_basis, y_basis : tuple of (num, den)
        aᵢ(z) and bᵢ(z) as coefficient arrays in descending powers of z.
    Ts : float or None
        Sample time the basis was built for; None for a sample-time-free basis (constants).
    kind : str
        ``"linear"``, ``"pid"``, ``"px4_rate"``, ``"ac_pid"`` or ``"proportional"``.
    """

    names: tuple[str, ...]
    r_basis: tuple[Poly, ...]
    y_basis: tuple[Poly, ...]
    Ts: float | None
    kind: str

    @property
    def n_params(self) -> int:
        """Number of parameters in θ."""
        return len(self.names)

    @property
    def is_siso(self) -> bool:
        """True when the controller acts on the error only (aᵢ = bᵢ for every i)."""
        return all(poly_is(a, b) for a, b in zip(self.r_basis, self.y_basis, strict=True))

    @property
    def px4_flyable(self) -> bool:
        """True when stock PX4 runs this structure: its rate law, a P loop, or PI/P on the error.

        A SISO PID differentiates the error (the setpoint too), which PX4's rate law never does;
        a generic linear family has no PX4 counterpart.
        """
        if self.kind in ("px4_rate", "proportional"):
            return True
        return self.kind == "pid" and "kd" not in self.names

    @property
    def autopilot_law(self) -> bool:
        """True when an autopilot flies this structure as it stands: PX4's (:attr:`px4_flyable`) or AC_PID."""
        return self.px4_flyable or self.kind == "ac_pid"

    def gains(self, theta: Sequence[float]) -> dict[str, float]:
        """Map θ to a ``{name: value}`` dict."""
        theta = self._check_theta(theta)
        return {name: float(v) for name, v in zip(self.names, theta, strict=True)}

    def theta(self, gains: Mapping[str, float]) -> np.ndarray:
        """Inverse of :meth:`gains`: θ from a ``{name: value}`` dict (missing names are errors)."""
        missing = [n for n in self.names if n not in gains]
        if missing:
            raise TuningInputError(f"gains lack {missing} for a {self.kind} family with parameters {self.names}")
        return np.array([float(gains[n]) for n in self.names])

    def paths(self, theta: Sequence[float]) -> tuple[Poly, Poly]:
        """(C_r, C_y) over one common denominator: u = C_r(z)·r − C_y(z)·y."""
        theta = self._check_theta(theta)
        den = _common_denominator(self.r_basis + self.y_basis)
        return (
            (_combine(self.r_basis, theta, den), den),
            (_combine(self.y_basis, theta, den), den),
        )

    def controller(self, theta: Sequence[float], Ts: float | None = None) -> control.TransferFunction:
        """The tuned controller as a control object.

        SISO families give C(z) acting on e = r − y; two-input families give the 1×2 system
        [C_r(z), −C_y(z)] acting on [r; y].
        """
        dt = self._dt(Ts)
        (nr, den), (ny, _) = self.paths(theta)
        if self.is_siso:
            return to_tf((nr, den), dt)
        return control.TransferFunction([[nr, -ny]], [[den, den]], dt)

    def _dt(self, Ts: float | None) -> float | bool:
        if Ts is not None and self.Ts is not None and not np.isclose(Ts, self.Ts):
            raise TuningInputError(f"this {self.kind} family was built for Ts={self.Ts}, not Ts={Ts}")
        dt = Ts if Ts is not None else self.Ts
        return True if dt is None else float(dt)

    def _check_theta(self, theta: Sequence[float]) -> np.ndarray:
        t = np.asarray(theta, dtype=float).ravel()
        if t.size != self.n_params:
            raise TuningInputError(f"theta has {t.size} entries; this family has {self.n_params}: {self.names}")
        return t


def _common_denominator(basis: Sequence[Poly]) -> np.ndarray:
    """Product of the distinct (monic) denominators of ``basis``."""
    unique: list[np.ndarray] = []
    for _, den in basis:
        d = den / den[0]
        if not any(u.shape == d.shape and np.allclose(u, d, rtol=1e-12, atol=1e-14) for u in unique):
            unique.append(d)
    out = np.array([1.0])
    for d in unique:
        out = np.polymul(out, d)
    return out


def _combine(basis: Sequence[Poly], theta: np.ndarray, den: np.ndarray) -> np.ndarray:
    """Numerator of Σ θᵢ·basisᵢ over the common denominator ``den``."""
    total = np.zeros(len(den))
    for (num, d), t in zip(basis, theta, strict=True):
        if t == 0.0 or not np.any(num):
            continue
        quotient, _ = np.polydiv(den, d / d[0])
        scaled = np.polymul(num / d[0], quotient)
        total[len(total) - len(scaled) :] += t * scaled
    return _trim(total)


def _trim(p: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(np.abs(p) > 0)
    return p[nz[0] :] if nz.size else np.array([0.0])


_ONE: Poly = (np.array([1.0]), np.array([1.0]))
_ZERO: Poly = (np.array([0.0]), np.array([1.0]))


def _integral(Ts: float) -> Poly:
    # Backward-shifted sum: the integral used at step k holds samples up to k-1 (PX4's one-sample lag).
    return np.array([Ts]), np.array([1.0, -1.0])


def _derivative(Ts: float) -> Poly:
    # (z - 1)/(z·Ts): backward difference.
    return np.array([1.0, -1.0]), np.array([Ts, 0.0])


def linear(basis: Sequence[control.TransferFunction | float]) -> ControllerFamily:
    """SISO family C(z, θ) = Σ θᵢ βᵢ(z) acting on the error, from a list of basis functions.

    Parameters
    ----------
    basis : list of control.TransferFunction (or constants)
        βᵢ(z), all with the same sample time.

    Examples
    --------
    Bazanella et al.'s example 3.1 basis:

    >>> import control
    >>> from tuning import controllers
    >>> fam = controllers.linear([control.tf([1, 0], [1, -1], 1.0), control.tf([1], [1, -1], 1.0)])
    >>> fam.names
    ('theta0', 'theta1')
    """
    if len(basis) == 0:
        raise TuningInputError("a linear family needs at least one basis function")
    polys = []
    dts = set()
    for i, b in enumerate(basis):
        polys.append(as_poly(b, f"basis[{i}]"))
        if isinstance(b, control.TransferFunction):
            dt = dt_of(b, f"basis[{i}]")
            if dt is not None:
                dts.add(dt)
    if len(dts) > 1:
        raise TuningInputError(f"basis functions have different sample times {sorted(dts)}")
    polys_t = tuple(polys)
    return ControllerFamily(
        names=tuple(f"theta{i}" for i in range(len(polys))),
        r_basis=polys_t,
        y_basis=polys_t,
        Ts=dts.pop() if dts else None,
        kind="linear",
    )


def pid(Ts: float, terms: str = "pid") -> ControllerFamily:
    """SISO PID on the error: kp + ki·Ts/(z−1) + kd·(z−1)/(z·Ts) (thesis section 3.4).

    Parameters
    ----------
    Ts : float
        Sample time [s].
    terms : str
        Which of ``p``, ``i``, ``d`` to include, e.g. ``"pi"`` or ``"pd"``; θ is always ordered
        kp, ki, kd (those present).

    Examples
    --------
    >>> from tuning import controllers
    >>> controllers.pid(0.004, "pi").names
    ('kp', 'ki')
    """
    _check_Ts(Ts)
    terms = terms.lower()
    if not terms or set(terms) - set("pid") or len(set(terms)) != len(terms):
        raise TuningInputError(f"terms must be letters from 'pid' without repeats, got {terms!r}")
    table = {"p": ("kp", _ONE), "i": ("ki", _integral(Ts)), "d": ("kd", _derivative(Ts))}
    chosen = [table[t] for t in "pid" if t in terms]
    basis = tuple(b for _, b in chosen)
    return ControllerFamily(tuple(n for n, _ in chosen), basis, basis, float(Ts), "pid")


def d_term_filter(cutoff_hz: float, Ts: float) -> control.TransferFunction:
    """PX4's D-term low-pass: a 2nd-order Butterworth biquad at ``IMU_DGYRO_CUTOFF`` Hz.

    PX4's ``LowPassFilter2p`` is the bilinear-transform Butterworth with pre-warping, which is
    what ``scipy.signal.butter(2, fc, fs=1/Ts)`` designs.

    Examples
    --------
    >>> from tuning import controllers
    >>> D = controllers.d_term_filter(30.0, 0.0025)
    >>> round(float(D.dcgain()), 12)
    1.0
    """
    _check_Ts(Ts)
    fs = 1.0 / Ts
    if not (0 < cutoff_hz < fs / 2):
        raise TuningInputError(
            f"D-term cutoff {cutoff_hz!r} Hz must lie in (0, {fs / 2:.6g}) Hz at a {fs:.6g} Hz loop rate"
        )
    b, a = signal.butter(2, cutoff_hz, fs=fs)
    return control.TransferFunction(b, a, Ts)


def px4_rate(
    Ts: float,
    feedforward: bool = False,
    d_filter: float | control.TransferFunction | None = None,
    output_filter: float | None = None,
) -> ControllerFamily:
    """PX4's rate law as a two-input family (thesis section 3.2 with PX4's D-term filter).

        u = kff·r + (kp + ki·Ts/(z−1))·(r − y) − kd·D(z)·(z−1)/(z·Ts)·y

    The integral lags one sample (PX4 adds this step's error after using the integral), D acts
    on the measurement through PX4's low-pass D(z), and FF acts on the setpoint. The sign of the
    D term follows PX4 and thesis (3.2), not the thesis's (6.6) (an erratum, REFERENCES 3c).

    Parameters
    ----------
    Ts : float
        Rate-loop sample time [s].
    feedforward : bool
        Include kff (PX4's ``MC_*RATE_FF``).
    d_filter : None, float or control.TransferFunction
        None: D(z) = 1 (as in the thesis). A float: PX4's ``IMU_DGYRO_CUTOFF`` in Hz
        (:func:`d_term_filter`). A TransferFunction: D(z) itself. A kd tuned without the filter
        the aircraft runs belongs to a different controller.
    output_filter : float, optional
        A first-order low-pass on the whole output, in Hz (:func:`first_order_lowpass`): PX4
        filters the yaw torque at ``MC_YAW_TQ_CUTOFF`` (:func:`tuning.px4.output_cutoff`).

    Examples
    --------
    >>> from tuning import controllers
    >>> fam = controllers.px4_rate(0.004, feedforward=True, d_filter=30.0)
    >>> fam.names, fam.is_siso
    (('kff', 'kp', 'ki', 'kd'), False)

    PX4's yaw, its torque low-passed at 2 Hz: at 2 Hz the output is 0.70 of the unfiltered law's

    >>> import numpy as np
    >>> z = np.exp(2j * np.pi * 2.0 * 0.004)
    >>> def y_path(fam):
    ...     num, den = fam.paths([0.2, 0.1, 0.0])[1]
    ...     return np.polyval(num, z) / np.polyval(den, z)
    >>> yaw, plain = controllers.px4_rate(0.004, output_filter=2.0), controllers.px4_rate(0.004)
    >>> round(float(abs(y_path(yaw) / y_path(plain))), 2)
    0.7
    """
    _check_Ts(Ts)
    deriv = _derivative(Ts)
    if d_filter is not None:
        if isinstance(d_filter, control.TransferFunction):
            dt = dt_of(d_filter, "d_filter")
            if dt is not None and not np.isclose(dt, Ts):
                raise TuningInputError(f"d_filter has dt={dt} but the family has Ts={Ts}")
            filt = as_poly(d_filter, "d_filter")
        else:
            filt = as_poly(d_term_filter(float(d_filter), Ts))
        deriv = (np.polymul(deriv[0], filt[0]), np.polymul(deriv[1], filt[1]))
    names: list[str] = []
    r_basis: list[Poly] = []
    y_basis: list[Poly] = []
    if feedforward:
        names.append("kff")
        r_basis.append(_ONE)
        y_basis.append(_ZERO)
    names += ["kp", "ki", "kd"]
    r_basis += [_ONE, _integral(Ts), _ZERO]
    y_basis += [_ONE, _integral(Ts), deriv]
    if output_filter is not None:
        lowpass = _lowpass(float(output_filter), Ts)
        # one denominator for every term: the filter's pole would otherwise recur in the product
        den = np.polymul(np.polymul(_integral(Ts)[1], deriv[1]), lowpass[1])
        r_basis, y_basis = ([_over(_series(b, lowpass), den) for b in basis] for basis in (r_basis, y_basis))
    return ControllerFamily(tuple(names), tuple(r_basis), tuple(y_basis), float(Ts), "px4_rate")


def first_order_lowpass(cutoff_hz: float, Ts: float) -> control.TransferFunction:
    """ArduPilot's first-order low-pass ``x̂_k = x̂_{k−1} + α·(x_k − x̂_{k−1})``: α·z/(z − (1 − α)).

    α = Ts/(Ts + 1/(2π·f_c)) (AP_Math's ``calc_lowpass_alpha_dt``); a cutoff of 0 is no filter
    (α = 1), as ArduPilot's ``FLTE = 0`` means.

    Examples
    --------
    >>> from tuning import controllers
    >>> F = controllers.first_order_lowpass(20.0, 0.0025)
    >>> round(float(F.dcgain()), 12), controllers.first_order_lowpass(0.0, 0.0025).num[0][0].tolist()
    (1.0, [1.0])
    """
    return to_tf(_lowpass(cutoff_hz, Ts), float(Ts))


def _lowpass(cutoff_hz: float, Ts: float) -> Poly:
    _check_Ts(Ts)
    if not np.isfinite(cutoff_hz) or cutoff_hz < 0:
        raise TuningInputError(f"a low-pass cutoff must be ≥ 0 Hz (0: off), got {cutoff_hz!r}")
    if cutoff_hz == 0:
        return _ONE
    alpha = Ts / (Ts + 1.0 / (2.0 * np.pi * cutoff_hz))
    return np.array([alpha, 0.0]), np.array([1.0, alpha - 1.0])


def ac_pid(
    Ts: float, target_hz: float = 0.0, error_hz: float = 0.0, derivative_hz: float = 0.0, feedforward: bool = False
) -> ControllerFamily:
    """ArduPilot's AC_PID as a two-input family on the unfiltered target r and the measurement y.

        r_T = F_T·r,  e = F_E·(r_T − y),  u = kff·r_T + kp·e + ki·Ts·z/(z−1)·e + kd·F_D·(z−1)/(z·Ts)·e

    F_T, F_E, F_D are :func:`first_order_lowpass` at ``FLTT``, ``FLTE``, ``FLTD`` (0: off). Unlike
    PX4's law, D acts on the (filtered) error, and the integral takes this step's error before it
    is used (AC_PID's ``update_i`` runs before the output is formed): no one-sample lag.

    Examples
    --------
    >>> from tuning import controllers
    >>> fam = controllers.ac_pid(0.0025, 20.0, 0.0, 20.0)
    >>> fam.names, fam.is_siso, fam.autopilot_law
    (('kp', 'ki', 'kd'), False, True)
    >>> controllers.ac_pid(0.0025).is_siso
    True
    """
    _check_Ts(Ts)
    target, error, derivative_filter = (_lowpass(f, Ts) for f in (target_hz, error_hz, derivative_hz))
    integral = (np.array([Ts, 0.0]), np.array([1.0, -1.0]))
    terms = [_ONE, integral, _series(_derivative(Ts), derivative_filter)]
    y_basis = [_series(error, t) for t in terms]
    r_basis = [_series(target, b) for b in y_basis]
    names = ["kp", "ki", "kd"]
    if feedforward:
        names.insert(0, "kff")
        r_basis.insert(0, target)
        y_basis.insert(0, _ZERO)
    # every term over one denominator: the filters' poles recur across terms, and a product of the
    # terms' denominators would repeat them (spurious closed-loop poles on the unit circle at z = 1)
    den = np.array([1.0])
    for factor in (integral[1], _derivative(Ts)[1], *(f[1] for f in (target, error, derivative_filter))):
        den = np.polymul(den, factor)
    r_basis, y_basis = ([_over(b, den) for b in basis] for basis in (r_basis, y_basis))
    return ControllerFamily(tuple(names), tuple(r_basis), tuple(y_basis), float(Ts), "ac_pid")


def _over(b: Poly, den: np.ndarray) -> Poly:
    """``b`` = num/d rewritten over ``den``, a multiple of d: (num·den/d, den)."""
    num, d = b
    quotient, remainder = np.polydiv(den, d)
    if np.any(np.abs(remainder) > 1e-9 * np.max(np.abs(den))):
        raise AssertionError("the common denominator must be a multiple of every term's")
    return np.polymul(num, quotient), den


def _series(a: Poly, b: Poly) -> Poly:
    return np.polymul(a[0], b[0]), np.polymul(a[1], b[1])


def proportional() -> ControllerFamily:
    """Proportional outer-loop controller C = kp on the error (PX4's attitude and position P).

    Examples
    --------
    >>> from tuning import controllers
    >>> controllers.proportional().gains([12.0])
    {'kp': 12.0}
    """
    return ControllerFamily(("kp",), (_ONE,), (_ONE,), None, "proportional")


def _check_Ts(Ts: float) -> None:
    if not (np.isfinite(Ts) and Ts > 0):
        raise TuningInputError(f"Ts must be a positive sample time in seconds, got {Ts!r}")
