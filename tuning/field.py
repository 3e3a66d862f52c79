"""The field check: a loop's step response estimated from an ordinary flight, compared with the response tuned for."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .exceptions import TuningInputError
from .validate import StepMetrics

__all__ = ["FieldCheck", "StepEstimate", "check_against_reference", "estimate_step_response", "response_metrics"]


@dataclass(frozen=True)
class StepEstimate:
    """A closed loop's step response estimated from a flight: the mean over the windows used and their spread."""

    t: np.ndarray  # [s] from the step
    mean: np.ndarray
    spread: np.ndarray  # the windows' standard deviation at each t
    windows_used: int
    windows_total: int


@dataclass(frozen=True)
class FieldCheck:
    """A field check's verdict: ``delivered``, ``deviates`` or ``not enough excitation``, with its figures.

    ``expected`` is what the flight is held to — the tuned closed loop predicted on the tuning's
    own model when given, else the reference model M — and ``matching_error`` the RMS difference
    of the estimated and the expected unit-step responses; ``reference_error`` is the same
    against M (the model-matching error of the gains as flown).
    """

    verdict: str
    reason: str
    estimated: StepMetrics | None
    expected: StepMetrics
    matching_error: float | None
    reference_error: float | None
    windows_used: int
    against: str  # "predicted closed loop" or "reference model"
    expected_step: np.ndarray | None = None  # the expected unit-step response on the estimate's t

    def as_dict(self) -> dict[str, object]:
        """Plain numbers for JSON and the store (step figures prefixed ``estimated_`` and ``expected_``)."""
        out: dict[str, object] = {
            "verdict": self.verdict,
            "reason": self.reason,
            "against": self.against,
            "matching_error": self.matching_error,
            "reference_error": self.reference_error,
            "windows_used": self.windows_used,
        }
        for prefix, m in (("estimated", self.estimated), ("expected", self.expected)):
            for name in ("rise_time", "overshoot", "settling_time", "steady_state_error", "peak"):
                value = None if m is None else float(getattr(m, name))
                out[f"{prefix}_{name}"] = value if value is None or np.isfinite(value) else None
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


def response_metrics(t: np.ndarray, step: np.ndarray) -> StepMetrics:
    """Rise time (10–90 %), overshoot [%], 5 % settling time, 1 − final value and peak of a sampled step response.

    ``control.step_info`` on the samples, the final value being the mean of their last fifth (an
    estimate's last sample is as noisy as any).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(200) * 0.004
    >>> m = response_metrics(t, 1 - np.exp(-t / 0.05))
    >>> round(m.rise_time, 2), round(m.overshoot, 3), round(m.settling_time, 2)  # τ·ln 9, none, ≈ τ·ln 20
    (0.11, 0.0, 0.15)
    """
    t, s = np.asarray(t, dtype=float), np.asarray(step, dtype=float)
    final = float(np.mean(s[-max(1, s.size // 5) :]))
    if not (np.all(np.isfinite(s)) and abs(final) > 1e-9):
        nan = float("nan")
        return StepMetrics(nan, nan, nan, nan, nan)
    info = control.step_info(s, T=t, yfinal=final, SettlingTimeThreshold=0.05, RiseTimeLimits=(0.1, 0.9))
    return StepMetrics(
        rise_time=float(info["RiseTime"]),
        overshoot=float(info["Overshoot"]),
        settling_time=float(info["SettlingTime"]),
        steady_state_error=1.0 - final,
        peak=float(info["Peak"]),
    )


def check_against_reference(
    estimate: StepEstimate,
    reference: control.TransferFunction,
    *,
    predicted: control.TransferFunction | None = None,
    tolerance: float = 0.15,
    min_windows: int = 5,
) -> FieldCheck:
    """Hold a flight's estimated step response to what the tuning promised.

    The promise is ``predicted`` — the tuned closed loop on the tuning's own model, which is
    what gains of a fixed structure (PX4's PID) can deliver — else the reference model M
    itself. ``delivered`` when the RMS difference of the two unit-step
    responses over the estimate's length is at most ``tolerance`` (0.15: within 15 % of the
    step on average); ``deviates`` beyond it, saying by how much and how (rise, overshoot, final
    value); ``not enough excitation`` when fewer than ``min_windows`` windows moved the setpoint,
    saying what to fly.

    Examples
    --------
    >>> import numpy as np
    >>> from tuning import reference
    >>> M = reference.second_order(30.0, 0.7, 0.004)
    >>> t = np.arange(125) * 0.004
    >>> step = control.step_response(M, T=t).outputs
    >>> check = check_against_reference(StepEstimate(t, step, np.zeros_like(t), 12, 20), M)
    >>> check.verdict, check.against, check.matching_error < 1e-12
    ('delivered', 'reference model', True)
    """
    t = estimate.t
    Ts = float(t[1] - t[0])
    model_step = np.asarray(control.step_response(reference, T=t).outputs, dtype=float).ravel()
    if predicted is not None:  # at its own sample time, onto the estimate's
        dt = float(predicted.dt)
        own = dt * np.arange(int(np.ceil(t[-1] / dt)) + 1)
        values = np.asarray(control.step_response(predicted, T=own).outputs, dtype=float).ravel()
        expected, against = np.interp(t, own, values), "predicted closed loop"
    else:
        expected, against = model_step, "reference model"
    target = response_metrics(t, expected)
    if estimate.windows_used < min_windows:
        why = (
            f"{estimate.windows_used} of {estimate.windows_total} windows moved the setpoint enough; {min_windows} are "
            f"needed: fly ≥ {min_windows * 1.5:.0f} s of brisk stick inputs (rate setpoint changes, both directions) "
            f"on this axis, or log the rate setpoint faster than every {Ts * 1e3:.0f} ms"
        )
        return FieldCheck(
            "not enough excitation", why, None, target, None, None, estimate.windows_used, against, expected
        )
    found = response_metrics(t, estimate.mean)
    if found.rise_time < max(2 * Ts, 0.1 * target.rise_time):
        # no autopilot loop answers within a couple of samples, nor ten times faster than its own model says:
        # a setpoint that moved with the measurement followed the aircraft (a heading held where it drifted)
        why = (
            f"the measured response rises in {found.rise_time * 1e3:.0f} ms against {target.rise_time * 1e3:.0f} ms "
            "expected: the setpoint moved with the aircraft (it followed the measurement, as a held heading does), "
            "not before it; fly inputs on this axis to check it"
        )
        return FieldCheck(
            "not enough excitation", why, found, target, None, None, estimate.windows_used, against, expected
        )
    error = float(np.sqrt(np.mean((estimate.mean - expected) ** 2)))
    off_model = float(np.sqrt(np.mean((estimate.mean - model_step) ** 2)))
    if error <= tolerance:
        why = f"the step response matches the {against} within {error:.0%} RMS (tolerance {tolerance:.0%})"
        return FieldCheck("delivered", why, found, target, error, off_model, estimate.windows_used, against, expected)
    how = (
        f"rise {found.rise_time * 1e3:.0f} ms against {target.rise_time * 1e3:.0f} ms, overshoot "
        f"{found.overshoot:.0f}% against {target.overshoot:.0f}%, final value {1 - found.steady_state_error:.2f} "
        f"against {1 - target.steady_state_error:.2f}"
    )
    why = f"the step response differs from the {against} by {error:.0%} RMS (tolerance {tolerance:.0%}): {how}"
    return FieldCheck("deviates", why, found, target, error, off_model, estimate.windows_used, against, expected)
