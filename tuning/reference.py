"""Reference models M(z) and weighting filters W(z) for model-reference tuning."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

from .exceptions import TuningInputError

__all__ = ["BandwidthSearch", "BandwidthStep", "butterworth", "pure_delay", "search_bandwidth", "second_order"]


def second_order(
    wn: float,
    zeta: float,
    Ts: float,
    delay: int = 0,
    pole: float | None = None,
    zero: float | None = None,
) -> control.TransferFunction:
    """Unit-DC-gain second-order reference model, discretised with a zero-order hold.

    M(s) = wn² / (s² + 2ζ·wn·s + wn²) · p/(s + p) · (s + q)/q, sampled with a ZOH at ``Ts``
    and followed by ``delay`` samples of pure delay, z⁻ᵈ (the thesis's models 6.2, 6.3 and
    table 6.9 reproduce to every printed digit this way).

    Parameters
    ----------
    wn : float
        Natural frequency [rad/s], > 0.
    zeta : float
        Damping ratio, > 0.
    Ts : float
        Sample time [s].
    delay : int, optional
        Pure delay in samples (not seconds).
    pole : float, optional
        An added real pole at s = −pole [rad/s], with unit DC gain.
    zero : float, optional
        An added real zero at s = −zero [rad/s], with unit DC gain.

    Returns
    -------
    control.TransferFunction
        M(z) with ``dt = Ts``.

    Examples
    --------
    The inner reference model (6.2) of the thesis:

    >>> from tuning import reference
    >>> M = reference.second_order(56.0, 0.33, 0.004, delay=5)
    >>> [round(float(c), 4) for c in M.num[0][0]]
    [0.0238, 0.0227]
    """
    if not (np.isfinite(wn) and wn > 0):
        raise TuningInputError(f"wn must be a positive natural frequency in rad/s, got {wn!r}")
    if not (np.isfinite(zeta) and zeta > 0):
        raise TuningInputError(f"zeta must be a positive damping ratio, got {zeta!r}")
    _check_Ts(Ts)
    if int(delay) != delay or delay < 0:
        raise TuningInputError(f"delay is a whole number of samples >= 0, got {delay!r}")
    num = np.array([wn**2])
    den = np.array([1.0, 2.0 * zeta * wn, wn**2])
    for name, value in (("pole", pole), ("zero", zero)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise TuningInputError(f"{name} is a frequency in rad/s and must be > 0, got {value!r}")
    if pole is not None:
        num = num * pole
        den = np.polymul(den, [1.0, pole])
    if zero is not None:
        num = np.polymul(num, [1.0 / zero, 1.0])
    Mc = control.TransferFunction(num, den)
    Md = control.sample_system(Mc, Ts, method="zoh")
    return Md * pure_delay(int(delay), Ts)


def pure_delay(samples: int, Ts: float) -> control.TransferFunction:
    """The pure delay z⁻ⁿ as a transfer function with ``dt = Ts``.

    Examples
    --------
    >>> from tuning import reference
    >>> reference.pure_delay(2, 0.01).den[0][0].tolist()
    [1.0, 0.0, 0.0]
    """
    _check_Ts(Ts)
    den = np.zeros(int(samples) + 1)
    den[0] = 1.0
    return control.TransferFunction([1.0], den, Ts)


def butterworth(order: int, cutoff: float, Ts: float) -> control.TransferFunction:
    """Digital low-pass Butterworth weighting W(z) with its −3 dB point at ``cutoff`` rad/s.

    Designed by the bilinear transform with pre-warping (``scipy.signal.butter``), so the
    cut-off is exact in the discrete domain; unit DC gain.

    Examples
    --------
    The outer-loop weighting of thesis table 6.1 (9th order, 200 rad/s, 250 Hz):

    >>> import numpy as np
    >>> from tuning import reference
    >>> W = reference.butterworth(9, 200.0, 0.004)
    >>> round(float(abs(W(np.exp(1j * 200.0 * 0.004)))), 4)
    0.7071
    """
    _check_Ts(Ts)
    if int(order) != order or order < 1:
        raise TuningInputError(f"butterworth order must be a whole number >= 1, got {order!r}")
    nyquist = np.pi / Ts
    if not (0 < cutoff < nyquist):
        raise TuningInputError(
            f"butterworth cutoff {cutoff!r} rad/s must lie in (0, {nyquist:.6g}) rad/s, the Nyquist band at Ts={Ts}"
        )
    b, a = signal.butter(int(order), cutoff / nyquist)
    return control.TransferFunction(b, a, Ts)


def _check_Ts(Ts: float) -> None:
    if not (np.isfinite(Ts) and Ts > 0):
        raise TuningInputError(f"Ts must be a positive sample time in seconds, got {Ts!r}")


@dataclass(frozen=True)
class BandwidthStep:
    """One ω_n tried by :func:`search_bandwidth`."""

    wn: float
    passed: bool
    gains: dict
    margin: float
    status: str
    reason: str


@dataclass(frozen=True)
class BandwidthSearch:
    """Outcome of :func:`search_bandwidth`.

    Attributes
    ----------
    wn : float or None
        The largest ω_n tried whose tuning passed the gate (None when even the lower bound failed).
    result : object
        That tuning's result.
    trace : tuple of BandwidthStep
        Every ω_n tried, in the order tried, for a report to plot.
    """

    wn: float | None
    result: object
    trace: tuple[BandwidthStep, ...]


def search_bandwidth(
    tune: Callable[[float], object],
    *,
    bounds: tuple[float, float],
    rtol: float = 0.02,
    max_steps: int = 30,
    on_step: Callable[[BandwidthStep], None] | None = None,
) -> BandwidthSearch:
    """The largest ω_n in ``bounds`` whose tuned controller passes the stability gate, by bisection.

    ``tune(wn)`` tunes for the reference model of natural frequency ``wn`` (the caller builds it:
    :func:`second_order`, and whatever else scales with ω_n) and returns a result carrying a
    certificate (:class:`tuning.result.TuningResult`) or two (a cascade's ``inner`` and
    ``outer``); it passes when every certificate passes. An exception from ``tune`` (a
    non-minimum-phase inner controller, an unfalsification that fails at δ = 0) counts as a
    failure with its message as the reason. Bisection is geometric (ω_n spans decades) and stops
    when the bracket is narrower than ``rtol``; it assumes the gate passes below some ω_n and fails
    above, which the trace lets a reader check. ``on_step`` is called with each step as it is
    made (a progress display).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from tuning import reference
    >>> def fake_tune(wn):  # passes below 70 rad/s
    ...     cert = SimpleNamespace(passed=wn < 70.0, margin=0.95 - wn / 70.0, status="pass" if wn < 70 else "fail",
    ...                            reason="")
    ...     return SimpleNamespace(certificate=cert, gains={"kp": wn})
    >>> search = reference.search_bandwidth(fake_tune, bounds=(10.0, 200.0))
    >>> 68.6 < search.wn < 70.0, len(search.trace) < 12
    (True, True)
    """
    lo, hi = (float(b) for b in bounds)
    if not 0 < lo < hi:
        raise TuningInputError(f"bounds must be 0 < low < high in rad/s, got {bounds!r}")
    trace: list[BandwidthStep] = []

    def attempt(wn: float):
        try:
            result = tune(wn)
        except (TuningInputError, ValueError) as exc:
            trace.append(BandwidthStep(wn, False, {}, float("nan"), "failed", str(exc)))
            if on_step is not None:
                on_step(trace[-1])
            return False, None
        labelled = _certificates(result)
        certs = [c for _, c in labelled]
        passed = bool(certs) and all(c.passed for c in certs)
        margin = min(float(c.margin) for c in certs) if certs else float("nan")
        status = "pass" if passed else next((c.status for c in certs if not c.passed), "uncertified")
        reason = "; ".join(f"{label}{c.status}: {c.reason}" for label, c in labelled if not c.passed)
        trace.append(BandwidthStep(wn, passed, _gains(result), margin, status, reason))
        if on_step is not None:
            on_step(trace[-1])
        return passed, result

    ok, best = attempt(lo)
    if not ok:
        return BandwidthSearch(None, None, tuple(trace))
    ok_hi, res_hi = attempt(hi)
    if ok_hi:
        return BandwidthSearch(hi, res_hi, tuple(trace))
    good = lo
    for _ in range(max_steps):
        if hi / good <= 1.0 + rtol:
            break
        mid = float(np.sqrt(good * hi))
        ok, res = attempt(mid)
        if ok:
            good, best = mid, res
        else:
            hi = mid
    return BandwidthSearch(good, best, tuple(trace))


def _certificates(result) -> list:
    """[(label, certificate)]: "" for one loop, "inner "/"outer " for a cascade's two."""
    if hasattr(result, "certificate"):
        return [("", result.certificate)] if result.certificate is not None else []
    pairs = (("inner ", result.inner), ("outer ", result.outer))
    return [(label, r.certificate) for label, r in pairs if r.certificate is not None]


def _gains(result) -> dict:
    if hasattr(result, "gains"):
        return dict(result.gains)
    return {"inner": dict(result.inner.gains), "outer": dict(result.outer.gains)}
