"""Reference models M(z) and weighting filters W(z) for model-reference tuning."""

from __future__ import annotations

import control
import numpy as np
from scipy import signal

from .exceptions import TuningInputError

__all__ = ["butterworth", "pure_delay", "second_order"]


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
