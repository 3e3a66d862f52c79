"""The field check: a loop's step response estimated from an ordinary flight, compared with the response tuned for."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .exceptions import TuningInputError

__all__ = [
    "FieldCheck",
    "StepEstimate",
    "StepMetrics",
    "check_against_reference",
    "estimate_step_response",
    "step_metrics",
]


@dataclass(frozen=True)
class StepEstimate:
    """A closed loop's step response estimated from a flight: the mean over the windows used and their spread."""

    t: np.ndarray  # [s] from the step
    mean: np.ndarray
    spread: np.ndarray  # the windows' standard deviation at each t
    windows_used: int
    windows_total: int


@dataclass(frozen=True)
class StepMetrics:
    """Rise time (10–90 %) [s], overshoot (fraction of the final value), 5 % settling time [s], final value."""

    rise_time: float
    overshoot: float
    settling_time: float
    final: float


@dataclass(frozen=True)
class FieldCheck:
    """A field check's verdict: ``delivered``, ``deviates`` or ``not enough excitation``, with its figures."""

    verdict: str
    reason: str
    estimated: StepMetrics | None
    reference: StepMetrics | None
    matching_error: float | None  # RMS of (estimated − reference step) over the response, per unit step
    windows_used: int

    def as_dict(self) -> dict[str, object]:
        """Plain numbers for JSON and the store (metrics prefixed ``estimated_`` and ``reference_``)."""
        out: dict[str, object] = {
            "verdict": self.verdict,
            "reason": self.reason,
            "matching_error": self.matching_error,
            "windows_used": self.windows_used,
        }
        for prefix, m in (("estimated", self.estimated), ("reference", self.reference)):
            for name in ("rise_time", "overshoot", "settling_time", "final"):
                out[f"{prefix}_{name}"] = None if m is None else float(getattr(m, name))
        return out


def estimate_step_response(
    setpoint: np.ndarray,
    response: np.ndarray,
    Ts: float,
    *,
    window: float = 1.5,
    length: float = 0.5,
    shift: float = 0.2,
    min_movement: float = 0.05,
    regularisation: float = 1e-3,
) -> StepEstimate:
    """Step response from setpoint to response by regularised deconvolution over overlapping windows.

    The windowing is PID-Analyzer's (Plasmatree; its README: "a 0.5 s long response is
    calculated from a 1.5 s long windowed region of interest", the window shifted ≈ 0.2 s) and
    PIDtoolbox's. In each window of ``window`` s the impulse response h of ``length`` s is the
    Tikhonov-regularised least-squares deconvolution of the response by the setpoint,
    h = (AᵀA + λI)⁻¹Aᵀy with A the setpoint's lagged values and λ = ``regularisation``·tr(AᵀA)/n —
    the time-domain form of the Wiener filter those tools apply with FFTs, without their
    circular-convolution and taper bias (unregularised, a loop one sample late comes out exact). The step
    response is h's running sum. Only windows where the setpoint moves — its standard deviation
    at least ``min_movement``, in the setpoint's units (rad/s for a rate loop) — are used; the
    estimate is their mean, with their standard deviation as its spread.

    Parameters
    ----------
    setpoint, response : numpy.ndarray
        The loop's setpoint and its measured output on one time axis, sampled every ``Ts``.
    Ts : float
        Sample time [s].

    Returns
    -------
    StepEstimate
        ``windows_used`` 0 means nothing moved enough (``mean`` is then all NaN).

    Examples
    --------
    A loop that follows its setpoint one sample late, excited by a random walk of setpoints:

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> r = np.repeat(rng.normal(0, 0.5, 400), 25)  # a new setpoint every 0.1 s at 250 Hz
    >>> y = np.concatenate([[0.0], r[:-1]])
    >>> est = estimate_step_response(r, y, 0.004, regularisation=0.0)
    >>> [round(abs(float(v)), 3) for v in est.mean[:3]], round(float(est.mean[-1]), 3)
    ([0.0, 1.0, 1.0], 1.0)
    >>> est.windows_used, est.windows_total
    (191, 191)
    """
    r = np.asarray(setpoint, dtype=float)
    y = np.asarray(response, dtype=float)
    if r.shape != y.shape or r.ndim != 1:
        raise TuningInputError(f"setpoint and response: one-dimensional and of one length; got {r.shape}, {y.shape}")
    if not (np.isfinite(Ts) and Ts > 0):
        raise TuningInputError(f"Ts: must be > 0; got {Ts}")
    n_win, n_len, n_shift = round(window / Ts), round(length / Ts), max(1, round(shift / Ts))
    if not 0 < n_len < n_win:
        raise TuningInputError(f"length {length} s: must be shorter than the window {window} s")
    t = np.arange(n_len) * Ts
    # a window starts where n_len − 1 earlier setpoints exist: its first rows see the whole impulse
    starts = range(n_len - 1, r.size - n_win + 1, n_shift)
    steps = []
    for k in starts:
        rk, yk = r[k - n_len + 1 : k + n_win], y[k : k + n_win]
        if not (np.all(np.isfinite(rk)) and np.all(np.isfinite(yk))) or np.std(rk[n_len - 1 :]) < min_movement:
            continue
        lagged = sliding_window_view(rk, n_len)[:, ::-1]  # row i: r[k+i], r[k+i−1], …, r[k+i−n_len+1]
        lagged = lagged - lagged.mean(axis=0)  # the movement, not the trim
        gram = lagged.T @ lagged
        lam = regularisation * np.trace(gram) / n_len
        h = np.linalg.solve(gram + lam * np.eye(n_len), lagged.T @ (yk - yk.mean()))
        steps.append(np.cumsum(h))
    if not steps:
        nan = np.full(n_len, np.nan)
        return StepEstimate(t, nan, nan, 0, len(starts))
    stack = np.array(steps)
    return StepEstimate(t, stack.mean(axis=0), stack.std(axis=0), len(steps), len(starts))


def step_metrics(t: np.ndarray, step: np.ndarray) -> StepMetrics:
    """Rise time, overshoot and settling time of a step response (final value: the mean of its last fifth).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(200) * 0.004
    >>> m = step_metrics(t, 1 - np.exp(-t / 0.05))
    >>> round(m.rise_time, 3), round(m.overshoot, 3), round(m.settling_time, 3)  # τ·ln 9, none, ≈ τ·ln 20
    (0.11, 0.0, 0.152)
    """
    t, s = np.asarray(t, dtype=float), np.asarray(step, dtype=float)
    final = float(np.mean(s[-max(1, s.size // 5) :]))
    if not np.isfinite(final) or abs(final) < 1e-9:
        return StepMetrics(np.nan, np.nan, np.nan, final)
    u = s / final
    rise = float(_first_crossing(t, u, 0.9) - _first_crossing(t, u, 0.1))
    overshoot = max(0.0, float(u.max() - 1.0))
    outside = np.nonzero(np.abs(u - 1.0) > 0.05)[0]
    settling = float(t[min(outside[-1] + 1, t.size - 1)]) if outside.size else 0.0
    return StepMetrics(rise, overshoot, settling, final)


def check_against_reference(
    estimate: StepEstimate,
    reference: control.TransferFunction,
    *,
    tolerance: float = 0.15,
    min_windows: int = 5,
) -> FieldCheck:
    """Compare a flight's estimated step response with the reference model M the gains were tuned for.

    ``delivered`` when the RMS difference of the two unit-step responses over the estimate's
    length is at most ``tolerance`` (0.15: within 15 % of the step, on average); ``deviates``
    beyond it, saying by how much and how (rise, overshoot); ``not enough excitation`` when fewer
    than ``min_windows`` windows moved the setpoint, saying what would be needed.

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import reference
    >>> M = reference.second_order(30.0, 0.7, 0.004)
    >>> t = np.arange(125) * 0.004
    >>> step = control.step_response(M, T=t).outputs
    >>> est = StepEstimate(t, step, np.zeros_like(t), 12, 20)
    >>> check_against_reference(est, M).verdict
    'delivered'
    """
    Ts = float(estimate.t[1] - estimate.t[0])
    wanted = np.asarray(control.step_response(reference, T=estimate.t).outputs, dtype=float).ravel()
    target = step_metrics(estimate.t, wanted)
    if estimate.windows_used < min_windows:
        why = (
            f"{estimate.windows_used} of {estimate.windows_total} windows moved the setpoint enough; {min_windows} are "
            f"needed: fly ≥ {min_windows * 1.5:.0f} s of brisk stick inputs (rate setpoint changes, both directions) "
            f"on this axis, or log the rate setpoint faster than every {Ts * 1e3:.0f} ms"
        )
        return FieldCheck("not enough excitation", why, None, target, None, estimate.windows_used)
    found = step_metrics(estimate.t, estimate.mean)
    error = float(np.sqrt(np.mean((estimate.mean - wanted) ** 2)))
    if error <= tolerance:
        why = f"the step response matches the reference model within {error:.0%} RMS (tolerance {tolerance:.0%})"
        return FieldCheck("delivered", why, found, target, error, estimate.windows_used)
    how = (
        f"rise {found.rise_time * 1e3:.0f} ms against {target.rise_time * 1e3:.0f} ms, overshoot "
        f"{found.overshoot:.0%} against {target.overshoot:.0%}, final value {found.final:.2f}"
    )
    why = f"the step response differs from the reference model by {error:.0%} RMS (tolerance {tolerance:.0%}): {how}"
    return FieldCheck("deviates", why, found, target, error, estimate.windows_used)


def _first_crossing(t: np.ndarray, u: np.ndarray, level: float) -> float:
    above = np.nonzero(u >= level)[0]
    if not above.size:
        return float("nan")
    k = above[0]
    if k == 0:
        return float(t[0])
    # linear interpolation between the samples either side of the crossing
    return float(t[k - 1] + (level - u[k - 1]) / (u[k] - u[k - 1]) * (t[k] - t[k - 1]))
