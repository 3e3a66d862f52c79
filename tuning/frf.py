"""Closed-loop plant models from a frequency sweep: the excitation's cross-spectra, fitted by Sanathanan–Koerner.

A sweep (ArduPilot's SYSTEMID chirp) is a sinusoid at every instant: a past window of a few dozen
samples sees almost one frequency, so time-domain closed-loop identification (PBSID, thesis
Algorithm 5) is ill-conditioned on it, and a fit on the logged u is biased by the noise the
controller feeds back. The frequency response is not: with the injected excitation x, exogenous,

    Ĝ(e^{jω}) = Φ_xy(ω) / Φ_xu(ω)

is consistent in closed loop (both spectra are the excitation's paths x → y and x → u, whose
ratio is the plant whatever the controller; the noise is uncorrelated with x). The parametric
model z^{−nk}·B(z⁻¹)/F(z⁻¹) is then fitted on the excited band by Sanathanan–Koerner iterations
with a relative-error weight (times the coherence), and the delay nk is the one that fits best.
This is what ArduPilot's System ID users otherwise do by hand (its wiki's MATLAB scripts).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

from ._lti import check_signals
from ._memo import Memo, record_key
from .exceptions import NotIdentifiableError

__all__ = ["FrequencyResponse", "closed_loop_frequency_response", "fit_frequency_response", "sweep_model"]

_MIN_BINS = 8


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated frequency response on the excited band.

    Attributes
    ----------
    w : ndarray
        Frequencies [rad/s].
    response : ndarray
        Complex Ĝ(e^{jωTs}) at ``w``.
    coherence : ndarray
        Squared coherence of the excitation with the output, 0..1 (how much of y it explains).
    Ts : float
    """

    w: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    Ts: float


def closed_loop_frequency_response(
    excitation: np.ndarray, u: np.ndarray, y: np.ndarray, Ts: float, *, segment: float = 8.0, floor: float = 1e-2
) -> FrequencyResponse:
    """Ĝ = Φ_xy/Φ_xu by Welch's cross-spectra of the excitation x with y and u, where x has power.

    ``segment`` is the Welch segment length in seconds (a quarter of the record at most), and the
    excited band is where x's spectrum is at least ``floor`` of its peak.

    Examples
    --------
    An open-loop check (x = u): a first-order lag is recovered.

    >>> import numpy as np
    >>> from scipy import signal
    >>> from tuning import frf
    >>> u = np.random.default_rng(0).standard_normal(20000)
    >>> y = signal.lfilter([0, 0.1], [1, -0.9], u)
    >>> g = frf.closed_loop_frequency_response(u, u, y, 0.01)
    >>> k = np.argmin(np.abs(g.w - 10.0))
    >>> round(float(abs(g.response[k])), 1), round(float(abs(0.1 / (np.exp(1j * g.w[k] * 0.01) - 0.9))), 1)
    (0.7, 0.7)
    """
    sig = check_signals(excitation=excitation, u=u, y=y)
    x, uu, yy = sig["excitation"], sig["u"], sig["y"]
    n = x.size
    nperseg = int(2 ** np.floor(np.log2(max(16, min(segment / Ts, n / 4)))))
    fs = 1.0 / Ts
    f, s_xy = signal.csd(x, yy, fs=fs, nperseg=nperseg)
    _, s_xu = signal.csd(x, uu, fs=fs, nperseg=nperseg)
    _, s_xx = signal.welch(x, fs=fs, nperseg=nperseg)
    _, s_yy = signal.welch(yy, fs=fs, nperseg=nperseg)
    band = (f > 0) & (s_xx >= floor * np.max(s_xx)) & (np.abs(s_xu) > 0)
    if band.sum() < _MIN_BINS:
        raise NotIdentifiableError(
            f"the excitation has power at {int(band.sum())} frequencies of the record's spectrum; a sweep "
            f"model needs {_MIN_BINS}: sweep a wider band or record longer",
            ("excitation",),
        )
    coherence = np.abs(s_xy[band]) ** 2 / np.maximum(s_xx[band] * s_yy[band], 1e-300)
    return FrequencyResponse(2 * np.pi * f[band], s_xy[band] / s_xu[band], np.clip(coherence, 0.0, 1.0), float(Ts))


def fit_frequency_response(
    g: FrequencyResponse, nb: int, nf: int, nk: int | None = None, *, max_delay: int = 30, iterations: int = 20
) -> control.TransferFunction:
    """z^{−nk}·B(z⁻¹)/F(z⁻¹) fitted to ``g`` (Sanathanan–Koerner, relative error × coherence); nk searched.

    ``nb`` numerator coefficients b₀…b_{nb−1}, ``nf`` denominator ones f₁…f_nf (F monic); nk
    None tries 1…``max_delay`` and keeps the best fit. The model's ``structure`` and ``nk``
    attributes say what was fitted.

    Examples
    --------
    >>> import numpy as np, control
    >>> from tuning import frf
    >>> G = control.tf([0.2], [1, -0.8, 0, 0], 0.01)                 # z⁻³·0.2/(1 − 0.8z⁻¹)
    >>> w = np.linspace(0.5, 200, 300)
    >>> g = frf.FrequencyResponse(w, G(np.exp(1j * w * 0.01)), np.ones(w.size), 0.01)
    >>> m = frf.fit_frequency_response(g, 1, 1)
    >>> m.nk, [round(float(c), 6) for c in m.den[0][0][:2]]
    (3, [1.0, -0.8])
    """
    if nb < 1 or nf < 0:
        raise ValueError(f"orders must be nb ≥ 1 and nf ≥ 0, got nb={nb}, nf={nf}")
    weight = np.sqrt(g.coherence) / np.maximum(np.abs(g.response), 1e-300)
    delays = range(1, int(max_delay) + 1) if nk is None else (int(nk),)
    best = min((_sk_fit(g, weight, nb, nf, k, iterations) for k in delays), key=lambda fit: fit[0])
    _, b, f, k = best
    n = max(nf, k + nb - 1)
    model = control.TransferFunction(
        np.concatenate([b, np.zeros(n - k - nb + 1)]), np.concatenate([f, np.zeros(n - nf)]), g.Ts
    )
    model.structure = f"sweep FRF fit ({nb},{nf},{k})"
    model.nk = k
    return model


def sweep_model(
    excitation: np.ndarray, u: np.ndarray, y: np.ndarray, Ts: float, orders: tuple[int, int] = (3, 3)
) -> control.TransferFunction:
    """The plant u → y from a closed-loop sweep: :func:`closed_loop_frequency_response`, then
    :func:`fit_frequency_response` at (nb, nf) = ``orders``, lowered until the fit is stable (the
    plant is assumed stable: a slow mode just outside the circle is the fit's error).

    Third order by default, the thesis's rate plant (6.5): on plant (6.5) swept from 0.2 Hz a
    (5, 5) fit trades numerator terms for delay (nk 4 instead of 6) and misplaces the slow modes
    below the band, where the closed loop's slowest pole lives. The model's ``band`` attribute is
    the (lowest, highest) frequency [rad/s] the sweep measured it over.
    """
    key = record_key(excitation, u, y, Ts=float(Ts), orders=tuple(orders))
    return _SWEEP_MODELS.get_or_make(key, lambda: _sweep_model(excitation, u, y, Ts, orders))


_SWEEP_MODELS = Memo(8)  # a bandwidth search certifies one record a dozen times: one fit serves them


def _sweep_model(excitation, u, y, Ts: float, orders: tuple[int, int]) -> control.TransferFunction:
    g = closed_loop_frequency_response(excitation, u, y, Ts)
    nb, nf = orders
    model = None
    for lower in range(0, min(nb, nf)):
        model = fit_frequency_response(g, nb - lower, nf - lower)
        if np.max(np.abs(np.roots(np.asarray(model.den[0][0], float))), initial=0.0) < 1.0:
            break
    model.band = (float(g.w.min()), float(g.w.max()))  # where the sweep measured the plant [rad/s]
    return model


def _sk_fit(g: FrequencyResponse, weight: np.ndarray, nb: int, nf: int, nk: int, iterations: int):
    """(weighted squared error, b, f, nk) of Sanathanan–Koerner's linearised fits B − Ĝ_d·(F − 1) = Ĝ_d."""
    zinv = np.exp(-1j * g.w * g.Ts)
    target = g.response / zinv**nk
    powers_b = np.column_stack([zinv**k for k in range(nb)])
    powers_f = np.column_stack([zinv**k for k in range(1, nf + 1)]) if nf else np.zeros((zinv.size, 0))
    f_prev = np.ones_like(target)
    b, f = np.zeros(nb), np.ones(1)
    for _ in range(iterations):
        scale = (weight / np.abs(f_prev))[:, None]
        X = np.hstack([powers_b, -target[:, None] * powers_f]) * scale
        rhs = target * scale[:, 0]
        theta, *_ = np.linalg.lstsq(np.vstack([X.real, X.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)
        b, f = theta[:nb], np.concatenate([[1.0], theta[nb:]])
        f_new = 1.0 + powers_f @ f[1:] if nf else np.ones_like(target)
        if np.allclose(f_new, f_prev, rtol=1e-10, atol=1e-12):
            break
        f_prev = f_new
    fitted = (powers_b @ b) / f_prev * zinv**nk
    return float(np.sum((weight * np.abs(fitted - g.response)) ** 2)), b, f, nk
