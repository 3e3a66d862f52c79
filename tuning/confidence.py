"""Confidence bounds of a gain estimated through an exogenous signal, per frequency.

A data-driven certificate estimates a transfer function Δ as the cross-spectral ratio
Δ̂ = Φ_xε/Φ_xu, with x an excitation that drives u but not the noise. Welch's estimate averages K
windowed segments; at a low frequency a record holds only a few periods of it, so K is small and Δ̂
there is as noisy as it is large. A verdict that rests on one such bin flips with the noise seed.
This module gives each bin its error bound.

With segment spectra X_m, U_m, E_m (m = 1…K) and ε = Δ·u + n, n uncorrelated with x,

    Δ̂ − Δ = Σ X_m*·N_m / Σ X_m*·U_m,   E|Δ̂ − Δ|² = σ_n² Σ|X_m|² / |Σ X_m*·U_m|²,

and the noise power σ_n² is estimated from the residuals r_m = E_m − Δ̂·U_m with K − 1 complex
degrees of freedom. The standardised error |Δ̂ − Δ|²/s² is then F(2, 2(K_e − 1))-distributed
(the FRF bound of Bendat & Piersol, *Random Data*, 4th ed., eq. 9.89, written for an instrument x),
where K_e = (K + 1)/2 counts Hann segments at 50 % overlap as independent ones — conservative, as
their correlation is 0.17 (Welch 1967). The radius at confidence 1 − α is

    ρ(α) = s·√F⁻¹(1 − α; 2, 2(K_e − 1)).

Examples
--------
An open-loop gain of 2 through white noise: the bound holds the true gain.

>>> import numpy as np
>>> from tuning import confidence
>>> rng = np.random.default_rng(0)
>>> x = rng.standard_normal(20000)
>>> est = confidence.gain_estimate(x, 2.0 * x + 0.5 * rng.standard_normal(20000), x, 0.01, 512)
>>> k = 40
>>> bool(abs(est.gain[k] - 2.0) < est.radius(0.05)[k]), est.averages
(True, 77)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

__all__ = ["GainEstimate", "gain_estimate"]

_OVERLAP_VARIANCE = 1.06  # Welch (1967): a Hann window at 50 % overlap leaves 1 + 2·0.167² of the variance


@dataclass(frozen=True)
class GainEstimate:
    """Δ̂(ω) = Φ_x,out/Φ_x,inp with its standard error, per Welch bin.

    Attributes
    ----------
    w : ndarray
        Bin frequencies [rad/s].
    gain : ndarray
        |Δ̂| per bin.
    error : ndarray
        s: the estimated standard error of Δ̂ per bin (√E|Δ̂ − Δ|²).
    averages : int
        K, the Welch segments averaged.
    """

    w: np.ndarray
    gain: np.ndarray
    error: np.ndarray
    averages: int

    @property
    def dof(self) -> float:
        """2(K_e − 1): the residuals' degrees of freedom, with K_e = (K + 1)/2 independent segments."""
        return max(2.0 * ((self.averages + 1) / 2.0 - 1.0), 1.0)

    def radius(self, alpha: float) -> np.ndarray:
        """ρ(α): |Δ̂ − Δ| ≤ ρ with probability 1 − α at each bin.

        Examples
        --------
        >>> import numpy as np
        >>> from tuning.confidence import GainEstimate
        >>> e = GainEstimate(np.array([1.0]), np.array([0.5]), np.array([0.1]), 7)
        >>> round(float(e.radius(0.05)[0]), 3)         # √F⁻¹(0.95; 2, 6) = 2.268
        0.227
        """
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
        return self.error * np.sqrt(stats.f.ppf(1.0 - alpha, 2, self.dof))

    def upper(self, alpha: float) -> np.ndarray:
        """|Δ̂| + ρ(α): the bound |Δ| stays below with probability 1 − α."""
        return self.gain + self.radius(alpha)

    def lower(self, alpha: float) -> np.ndarray:
        """max(|Δ̂| − ρ(α), 0): the bound |Δ| stays above with probability 1 − α."""
        return np.maximum(self.gain - self.radius(alpha), 0.0)


def gain_estimate(x: np.ndarray, out: np.ndarray, inp: np.ndarray, Ts: float, nperseg: int) -> GainEstimate:
    """|Φ_x,out/Φ_x,inp| and its standard error in Welch bins of ``nperseg`` samples (Hann, 50 % overlap).

    The gain equals :func:`scipy.signal.csd`'s ratio bin for bin (same window, overlap and
    per-segment mean removal); the error is from the segments' residuals (module docstring).

    Parameters
    ----------
    x : array_like
        The exogenous signal (excitation).
    out, inp : array_like
        The gain's output and input signals, as long as ``x``.
    Ts : float
        Sample time [s].
    nperseg : int
        Segment length [samples]; the record must hold at least two segments.

    Returns
    -------
    GainEstimate

    Examples
    --------
    >>> import numpy as np
    >>> from tuning.confidence import gain_estimate
    >>> x = np.random.default_rng(1).standard_normal(4096)
    >>> e = gain_estimate(x, 3.0 * x, x, 0.01, 256)
    >>> round(float(e.gain[10]), 6), float(e.error[10]) < 1e-9
    (3.0, True)
    """
    x, out, inp = (np.asarray(a, float) for a in (x, out, inp))
    if not (x.shape == out.shape == inp.shape) or x.ndim != 1:
        raise ValueError(f"x, out and inp must be 1-D of one length, got {x.shape}, {out.shape}, {inp.shape}")
    nperseg = int(nperseg)
    step = nperseg // 2
    if nperseg < 4 or x.size < nperseg + step:
        raise ValueError(f"nperseg = {nperseg} leaves fewer than two segments in {x.size} samples")
    starts = np.arange(0, x.size - nperseg + 1, step)
    window = signal.get_window("hann", nperseg)

    def segments(a: np.ndarray) -> np.ndarray:
        seg = np.lib.stride_tricks.sliding_window_view(a, nperseg)[starts]
        return np.fft.rfft((seg - seg.mean(axis=1, keepdims=True)) * window, axis=1)

    X, O, I = segments(x), segments(out), segments(inp)  # noqa: E741 (input spectra)
    sxo = np.sum(np.conj(X) * O, axis=0)
    sxi = np.sum(np.conj(X) * I, axis=0)
    sxx = np.sum(np.abs(X) ** 2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = sxo / sxi
        residual = O - delta * I
        k = starts.size
        noise = np.sum(np.abs(residual) ** 2, axis=0) / max(k - 1, 1)
        var = _OVERLAP_VARIANCE * noise * sxx / np.abs(sxi) ** 2
    w = 2.0 * np.pi * np.fft.rfftfreq(nperseg, Ts)
    return GainEstimate(w, np.abs(delta), np.sqrt(var), int(k))
