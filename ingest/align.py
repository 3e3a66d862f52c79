"""Pairing a motion-capture stream with a flight log: the clock offset from the angular-speed signature."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ulog import IngestError

__all__ = ["Alignment", "AlignmentError", "angular_speed", "estimate_offset"]


class AlignmentError(IngestError):
    """The two streams do not match well enough to align them; the message gives the correlation."""


@dataclass(frozen=True)
class Alignment:
    """``t_log = t_mocap + offset`` (+ drift·t_mocap when estimated).

    Attributes
    ----------
    offset : float
        Seconds to add to mocap times.
    quality : float
        Peak normalised cross-correlation of the two |ω| signals (1 is a perfect match).
    drift : float
        Clock-rate difference (s/s) from the offsets of the two halves; 0 when not estimated.
    """

    offset: float
    quality: float
    drift: float = 0.0


def angular_speed(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|ω| [rad/s] between successive attitude quaternions (w, x, y, z), at the midpoints.

    Frame-independent: the rotation angle between two attitudes does not depend on how the
    world or body axes are named, so a Y-up mocap stream and an NED log agree on it.
    """
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    dot = np.abs(np.sum(q[1:] * q[:-1], axis=1)).clip(0.0, 1.0)  # cos(θ/2) of the relative rotation
    angle = 2.0 * np.arccos(dot)
    return 0.5 * (t[1:] + t[:-1]), angle / np.diff(t)


def estimate_offset(
    t_mocap: np.ndarray,
    q_mocap: np.ndarray,
    t_gyro: np.ndarray,
    gyro: np.ndarray,
    *,
    max_offset: float = 2.0,
    rate: float = 1000.0,
    cutoff: float = 15.0,
    min_quality: float = 0.8,
    estimate_drift: bool = False,
) -> Alignment:
    """The offset that best lines up mocap |ω| (from its quaternions) with the gyro's |ω|.

    Both are resampled onto one ``rate`` Hz grid over their overlap, low-passed at ``cutoff`` Hz
    (zero-phase), normalised, and cross-correlated over lags within ±``max_offset`` s; the peak
    is refined to sub-sample resolution by a parabola through its three neighbours. With
    ``estimate_drift`` the offset is estimated on each half and the drift is their difference
    over the halves' spacing.

    Raises
    ------
    AlignmentError
        When the peak correlation is below ``min_quality`` (the streams do not show the same
        motion: wrong pairing, too little rotation, or an offset beyond ``max_offset``).
    """
    tm, wm = angular_speed(t_mocap, q_mocap)
    tg = np.asarray(t_gyro, float)
    wg = np.linalg.norm(np.asarray(gyro, float), axis=1)
    offset, quality = _offset(tm, wm, tg, wg, max_offset, rate, cutoff)
    if quality < min_quality:
        raise AlignmentError(
            f"the mocap and gyro angular speeds correlate at {quality:.2f} at best (need {min_quality:.2f}): "
            "check that the stream and the log are of the same flight and that the aircraft rotated enough"
        )
    drift = 0.0
    if estimate_drift:
        mid = 0.5 * (tm[0] + tm[-1])
        a, _ = _offset(tm[tm < mid], wm[tm < mid], tg, wg, max_offset, rate, cutoff)
        b, _ = _offset(tm[tm >= mid], wm[tm >= mid], tg, wg, max_offset, rate, cutoff)
        drift = (b - a) / (0.5 * (tm[-1] - tm[0]))
    return Alignment(float(offset), float(quality), float(drift))


def _offset(tm, wm, tg, wg, max_offset, rate, cutoff) -> tuple[float, float]:
    dt = 1.0 / rate
    grid_m = np.arange(tm[0], tm[-1], dt)
    grid_g = np.arange(tg[0], tg[-1], dt)
    if grid_m.size < 10 or grid_g.size < 10:
        raise AlignmentError("the streams are too short to align")
    from scipy import signal  # here, not at import: scipy.signal costs ~1 s to import, and only pairing needs it

    sos = signal.butter(4, cutoff, fs=rate, output="sos")
    a = signal.sosfiltfilt(sos, np.interp(grid_m, tm, wm))
    b = signal.sosfiltfilt(sos, np.interp(grid_g, tg, wg))
    a = (a - a.mean()) / (a.std() or 1.0)
    b = (b - b.mean()) / (b.std() or 1.0)
    # c[ℓ] = Σₙ b[n+ℓ]·a[n] pairs log time grid_g[0] + (n+ℓ)dt with mocap time grid_m[0] + n·dt, so the
    # offset (t_log = t_mocap + offset) of lag ℓ is grid_g[0] − grid_m[0] + ℓ·dt.
    corr = signal.correlate(b, a, mode="full", method="fft")
    lags = np.arange(-a.size + 1, b.size)
    offsets = grid_g[0] - grid_m[0] + lags * dt
    counts = np.minimum(b.size, a.size + lags) - np.maximum(0, lags)
    norm_corr = np.where(counts > 0, corr / np.maximum(counts, 1), 0.0)
    allowed = (np.abs(offsets) <= max_offset) & (counts >= min(a.size, b.size) // 4)
    if not allowed.any():
        raise AlignmentError(f"the streams do not overlap enough within ±{max_offset} s")
    k = int(np.argmax(np.where(allowed, norm_corr, -np.inf)))
    frac = 0.0
    if 0 < k < len(norm_corr) - 1:
        y0, y1, y2 = norm_corr[k - 1], norm_corr[k], norm_corr[k + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    lag = int(lags[k])
    seg_b = b[max(0, lag) : max(0, lag) + counts[k]]
    seg_a = a[max(0, -lag) : max(0, -lag) + counts[k]]
    quality = float(np.corrcoef(seg_a, seg_b)[0, 1])  # Pearson over the overlap at the peak
    return float(offsets[k] + frac * dt), quality
